"""Campaigns end to end: a real uvicorn (SQLite file, or PostgreSQL), two real worker
processes learning and validating in real MuJoCo, talking HTTP. One test per concern that
needs processes, each checking several things, on a small range with quick learning."""

from __future__ import annotations

import signal
import time

import httpx

from gpdmp import streams
from tests.service.test_jobs_e2e import SLOW, Workers, serve  # noqa: F401 (the fixture)

# Real MuJoCo, each rollout 0.01 s longer: jobs last long enough to restart or kill around.
DELAY = "0.01"
RANGE = {"length": [0.36, 0.39]}


def until(http: httpx.Client, campaign_id: int, predicate, timeout: float = 400.0) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        campaign = http.get(f"/campaigns/{campaign_id}").json()
        if predicate(campaign):
            return campaign
        assert time.monotonic() < deadline, f"campaign {campaign_id} stuck: {campaign}"
        time.sleep(0.3)


def learning_job(http: httpx.Client, campaign: dict) -> dict | None:
    """A learn job of the campaign that is running and has rolled out a few times."""
    for step in campaign["steps"]:
        if step["kind"] == "learn" and step["job_status"] == "running":
            job = http.get(f"/jobs/{step['job_id']}").json()
            if job["status"] == "running" and (job["progress"] or {}).get("rollouts", 0) >= 3:
                return job
    return None


def test_campaign_with_two_workers_survives_a_killed_worker_and_a_restart(
        serve, database_url, tmp_path):  # noqa: F811 (the fixture imported above)
    """A campaign on two workers ends done or exhausted although a worker dies mid-job (its
    job is reclaimed) and the service restarts (planning resumes from the database); its tasks
    lie in the range, its rollouts add up to its jobs' own counts, its validations ran on
    held-out draws. Then a second campaign is cancelled mid-job: its jobs end, nothing more is
    queued. Both backends: PostgreSQL is the scale-out path (its row locks order the loop's
    writes where SQLite has one writer)."""
    server = serve(job_lease_seconds=3)
    pool = Workers(tmp_path)
    slow = ("--environment", SLOW)
    delay = {"GPDMP_TEST_ROLLOUT_DELAY": DELAY}
    try:
        for name in ("w1", "w2"):
            pool.start(server.url, name, *slow, env=delay)
        with httpx.Client(base_url=server.url, timeout=30) as http:
            response = http.post("/campaigns", json={
                "range": RANGE, "plan": "active", "budget": 800, "workers": 2, "seed": 3,
                "max_rollouts": 150, "trials": 5})
            assert response.status_code == 202, response.text
            cid = response.json()["id"]
            job = learning_job(http, until(http, cid, lambda c: learning_job(http, c)
                                           is not None))
            assert job is not None
            victim, killed = job["id"], job["worker"]
            pool.procs[killed].send_signal(signal.SIGKILL)
            pool.procs[killed].wait()
            pool.start(server.url, "rescuer", *slow, env=delay)
        # The service restarts while the dead worker's lease runs out.
        server.stop()
        time.sleep(1.0)
        server.start()
        with httpx.Client(base_url=server.url, timeout=30) as http:
            final = until(http, cid, lambda c: c["status"] != "running")
            assert final["status"] in ("done", "exhausted"), final
            steps = final["steps"]
            jobs = {s["job_id"]: http.get(f"/jobs/{s['job_id']}").json() for s in steps}
            evaluations = http.get("/model/validity", params={"limit": 500}).json()["items"]
            cancelled, stopped = _cancel_mid_campaign(http)

        assert jobs[victim]["attempts"] == 2 and jobs[victim]["worker"] != killed
        assert jobs[victim]["status"] == "done"
        assert jobs[victim]["earlier_rollouts"] >= 3  # reported before the kill, counted
        assert [s["position"] for s in steps] == list(range(1, len(steps) + 1))
        learned = [s for s in steps if s["kind"] == "learn"]
        assert learned and all(0.36 <= s["task"]["length"] <= 0.39 for s in learned)
        assert all(s["reason"].startswith("active:") for s in learned)
        assert len({j["worker"] for j in jobs.values()}) >= 2  # more than one worker took steps
        # Rollouts add up to the jobs' own counts and the evaluations' trials.
        # (a reclaimed job's earlier attempt too: the killed worker's robot ran its rollouts)
        exploration = sum((j["progress"] or {}).get("rollouts", 0) + j["earlier_rollouts"]
                          for j in jobs.values() if j["kind"] == "learn")
        stop_test = sum((j["progress"] or {}).get("check_rollouts", 0)
                        + j["earlier_check_rollouts"]
                        for j in jobs.values() if j["kind"] == "learn")
        mine = [e for e in evaluations if e["job_id"] in jobs]
        validation = sum(r["trials"] for e in mine for r in e["results"])
        assert final["rollouts"] == {"exploration": exploration, "stop_test": stop_test,
                                     "validation": validation,
                                     "total": exploration + stop_test + validation}
        # Validation draws are held out (never the learner's), one evaluation per validation.
        validations = [s for s in steps if s["kind"] == "validate" and s["job_status"] == "done"]
        assert validations and len(mine) == len(validations)
        assert {streams.split(e["seed"])[0] for e in mine} == {streams.Purpose.HELDOUT}
        assert all(e["version"] == jobs[e["job_id"]]["params"]["version"] for e in mine)
        if final["status"] == "done":
            assert final["covered"]
            assert final["coverage_version"] == max(e["version"] for e in mine)
        else:  # the budget spent, or nothing left that the plan would learn
            assert (final["rollouts"]["total"] >= final["budget"]
                    or final["error"] == "the plan has nothing more to try"), final
        assert cancelled
        # The worker hears of it: stopped at a heartbeat, or (learning already over) its
        # complete refused; bounded, it beats every few seconds.
        heard = (f"event=job_stopped job={stopped} why=cancelled",
                 f"event=job_refused job={stopped} status=409")
        deadline = time.monotonic() + 30
        while not any(h in pool.log(name) for h in heard for name in pool.procs):
            assert time.monotonic() < deadline, "no worker heard of the cancellation"
            time.sleep(0.5)
    finally:
        pool.stop()


def _cancel_mid_campaign(http: httpx.Client) -> tuple[bool, int]:
    """A wide campaign cancelled while one of its jobs learns: every job of it ends
    cancelled, nothing more is queued. -> (checked, the job that was learning)."""
    cid = http.post("/campaigns", json={"range": {"length": [0.30, 0.45]}, "plan": "grid",
                                        "budget": 3000, "workers": 2}).json()["id"]
    job = learning_job(http, until(http, cid, lambda c: learning_job(http, c) is not None))
    assert job is not None
    answer = http.post(f"/campaigns/{cid}/cancel").json()
    assert answer["status"] == "cancelled"
    time.sleep(2.0)  # the workers hear of it at their next heartbeat
    after = http.get(f"/campaigns/{cid}").json()
    assert after["status"] == "cancelled"
    # Its jobs still in flight end cancelled; a step that had ended (the validation of the
    # skill's current version, which a campaign judges before it learns) keeps its end.
    ended = {s["job_id"] for s in answer["steps"] if s["job_status"] in ("done", "failed")}
    assert {s["job_status"] for s in after["steps"] if s["job_id"] not in ended} == {"cancelled"}
    assert job["id"] not in ended
    assert len(after["steps"]) == len(answer["steps"])  # nothing more queued
    assert http.get(f"/jobs/{job['id']}").json()["primitive_id"] is None
    assert http.get("/jobs", params={"status": "queued"}).json()["items"] == []
    return True, job["id"]
