"""Learning jobs end to end: real uvicorn servers (SQLite file or PostgreSQL), real worker
processes (`python -m gpdmp.worker run`) learning in real MuJoCo, talking HTTP. Each failure case
checks that nothing is lost or stored twice: exactly one primitive per done job, none for the
others, one model version per stored primitive."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from gpdmp.service import tokens
from gpdmp.service.db import make_engine, write_session
from gpdmp.service.migrate import upgrade
from gpdmp.worker.local import start_worker

PLUGINS = Path(__file__).resolve().parent / "plugins"
QUICK = {"task": {"length": 0.37}, "init": "demonstration", "max_rollouts": 150}
# A job that needs real learning: at the default level, 0.45 m from the demonstration with seed
# 1 takes 60 exploration and 42 stop-test rollouts (seed 0 at 0.37 m: the 11 initial ones).
LONG = {"task": {"length": 0.45}, "init": "demonstration", "seed": 1, "max_rollouts": 400}
SLOW = "ball-in-cup=robots:slow"        # real MuJoCo, + 0.05 s per rollout
BROKEN = "ball-in-cup=robots:broken"    # every rollout raises
GUARDED = "ball-in-cup=robots:guarded"  # refuses (and records) any unsafe trajectory


class Workers:
    """Worker processes of one test, each logging to its own file; all stopped at the end."""

    def __init__(self, tmp_path: Path) -> None:
        self.tmp_path = tmp_path
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, url: str, name: str, *extra: str, token: str | None = None,
              env: dict[str, str] | None = None) -> subprocess.Popen:
        env = {"PYTHONPATH": os.pathsep.join([str(PLUGINS), *sys.path]),
               **({"GPDMP_API_TOKEN": token} if token else {}), **(env or {})}
        proc = start_worker(url, name, self.tmp_path / f"worker-{name}.log", "--poll", "0.2",
                            "--heartbeat", "0.5", "--retry-for", "60", *extra, env=env)
        self.procs[name] = proc
        return proc

    def log(self, name: str) -> str:
        return (self.tmp_path / f"worker-{name}.log").read_text(errors="replace")

    def stop(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()


@pytest.fixture
def workers(tmp_path):
    pool = Workers(tmp_path)
    yield pool
    pool.stop()


@pytest.fixture
def serve(database_url, start_server):
    """Start one or more servers on the test database (PostgreSQL: migrated first)."""
    if not database_url.startswith("sqlite"):
        upgrade(database_url)

    def start(n: int = 1, **settings):
        env = {"GPDMP_DATABASE_URL": database_url, "GPDMP_JOB_REAP_SECONDS": "0.5",
               **{f"GPDMP_{k.upper()}": str(v) for k, v in settings.items()}}
        servers = [start_server(env) for _ in range(n)]
        return servers if n > 1 else servers[0]

    return start


def wait_for(http: httpx.Client, job_id: int, predicate, timeout: float = 120.0) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        job = http.get(f"/jobs/{job_id}").json()
        if predicate(job):
            return job
        assert time.monotonic() < deadline, f"job {job_id} stuck: {job}"
        time.sleep(0.2)


def ended(job: dict) -> bool:
    return job["status"] in ("done", "failed", "dead", "cancelled")


def learning(job: dict) -> bool:
    return job["status"] == "running" and (job["progress"] or {}).get("rollouts", 0) >= 3


def submit(http: httpx.Client, **body) -> dict:
    response = http.post("/jobs", json={**QUICK, **body})
    assert response.status_code == 202, response.text
    return response.json()


def assert_one_primitive_per_done_job(http: httpx.Client) -> list[dict]:
    stored = http.get("/primitives", params={"include_retracted": True, "limit": 500}
                      ).json()["items"]
    jobs = http.get("/jobs", params={"limit": 500}).json()["items"]
    done = {j["id"]: j for j in jobs if j["status"] == "done"}
    assert sorted(p["job_id"] for p in stored) == sorted(done)  # one each, none for others
    for p in stored:
        assert done[p["job_id"]]["primitive_id"] == p["id"]
    history = http.get("/model/history", params={"limit": 1000}).json()["items"]
    assert [v["version"] for v in history] == list(range(1, len(stored) + 1))
    return stored


def test_jobs_learn_store_and_feed_the_next_start(serve, workers):
    server = serve()
    workers.start(server.url, "w1")
    with httpx.Client(base_url=server.url, timeout=30) as http:
        first = wait_for(http, submit(http)["id"], ended)
        assert first["status"] == "done", first
        assert first["start_version"] is None and first["version"] == 1
        progress = first["progress"]
        assert progress["rollouts"] >= 11 and progress["check_rollouts"] >= 1
        assert len(progress["curve"]) == progress["rollouts"]
        primitive = http.get(f"/primitives/{first['primitive_id']}").json()
        assert (primitive["job_id"], primitive["source"]) == (first["id"], "learned")
        assert primitive["rollouts"] == progress["rollouts"]

        second = wait_for(http, submit(http, task={"length": 0.34}, init="model")["id"], ended)
        assert second["status"] == "done", second
        assert (second["start_version"], second["version"]) == (1, 2)
        assert_one_primitive_per_done_job(http)
    assert "event=job_done job=2 " in workers.log("w1")


def test_killed_worker_job_is_reclaimed_and_stored_once(serve, workers):
    server = serve(job_lease_seconds=3)
    victim = workers.start(server.url, "victim", "--environment", SLOW)
    with httpx.Client(base_url=server.url, timeout=30) as http:
        job = submit(http, **LONG)
        wait_for(http, job["id"], learning)
        victim.send_signal(signal.SIGKILL)
        victim.wait()
        workers.start(server.url, "rescuer")
        done = wait_for(http, job["id"], ended)
        assert (done["status"], done["worker"], done["attempts"]) == ("done", "rescuer", 2)
        assert len(assert_one_primitive_per_done_job(http)) == 1


def test_two_workers_share_the_queue_without_doing_a_job_twice(serve, workers):
    server = serve()
    for name in ("a", "b"):
        workers.start(server.url, name)
    with httpx.Client(base_url=server.url, timeout=30) as http:
        ids = [submit(http, seed=s)["id"] for s in range(4)]
        finished = [wait_for(http, i, ended) for i in ids]
        assert [j["status"] for j in finished] == ["done"] * 4
        assert all(j["attempts"] == 1 for j in finished)
        assert len(assert_one_primitive_per_done_job(http)) == 4


def test_cancel_while_running_stores_nothing_and_the_worker_goes_on(serve, workers):
    server = serve()
    workers.start(server.url, "w1", "--environment", SLOW)
    with httpx.Client(base_url=server.url, timeout=30) as http:
        job = submit(http, **LONG)
        wait_for(http, job["id"], learning)
        assert http.post(f"/jobs/{job['id']}/cancel").json()["status"] == "cancelled"
        after = submit(http, seed=1)
        assert wait_for(http, after["id"], ended)["status"] == "done"
        cancelled = http.get(f"/jobs/{job['id']}").json()
        assert cancelled["status"] == "cancelled" and cancelled["primitive_id"] is None
        assert [p["job_id"] for p in assert_one_primitive_per_done_job(http)] == [after["id"]]
    assert f"event=job_stopped job={job['id']} why=cancelled" in workers.log("w1")


def test_service_restart_while_a_worker_holds_a_job(serve, workers):
    server = serve(job_lease_seconds=30)
    workers.start(server.url, "w1", "--environment", SLOW)
    with httpx.Client(base_url=server.url, timeout=30) as http:
        job = submit(http, **LONG)
        wait_for(http, job["id"], learning)
    server.stop()
    time.sleep(2.0)  # the worker's heartbeats fail meanwhile; it retries with backoff
    server.start()
    with httpx.Client(base_url=server.url, timeout=30) as http:
        done = wait_for(http, job["id"], ended)
        assert (done["status"], done["attempts"], done["worker"]) == ("done", 1, "w1")
        assert len(assert_one_primitive_per_done_job(http)) == 1
    assert "event=retry " in workers.log("w1")  # the worker rode it out


def test_sigterm_hands_the_job_back_and_exits_0(serve, workers):
    server = serve()
    leaving = workers.start(server.url, "leaving", "--environment", SLOW)
    with httpx.Client(base_url=server.url, timeout=30) as http:
        job = submit(http, **LONG)
        wait_for(http, job["id"], learning)
        leaving.send_signal(signal.SIGTERM)
        assert leaving.wait(timeout=30) == 0
        back = http.get(f"/jobs/{job['id']}").json()
        assert (back["status"], back["attempts"]) == ("queued", 0)  # the attempt not counted
        assert back["error"] == "handed back: the worker stopped"
        workers.start(server.url, "next")
        done = wait_for(http, job["id"], ended)
        assert (done["status"], done["attempts"], done["worker"]) == ("done", 1, "next")
        assert len(assert_one_primitive_per_done_job(http)) == 1


def test_the_safety_gate_and_an_alias_end_to_end(serve, workers, tmp_path, monkeypatch):
    """A deliberately unsafe database (its primitives safe, the trend they follow not at
    0.45 m): a job whose predicted start is unsafe ends failed before any rollout; a job started
    from an alias (``gpdmp-worker submit --alias``) learns from the pinned version; the worker's
    robot (a plugin that records, and refuses, any unsafe trajectory) is never asked to execute
    one."""
    from tests.service.conftest import UNSAFE_AT, UNSAFE_DATABASE, steep_weights

    guard_log = tmp_path / "guard.log"
    monkeypatch.setenv("GPDMP_TEST_GUARD_LOG", str(guard_log))
    server = serve()
    workers.start(server.url, "guarded", "--environment", GUARDED)
    with httpx.Client(base_url=server.url, timeout=30) as http:
        for length in UNSAFE_DATABASE:
            body = {"task": {"length": length}, "weights": steep_weights(length)}
            assert http.post("/primitives", json=body).status_code == 201
        assert http.put("/skills/ball-in-cup/aliases/production",
                        json={"version": 3}).status_code == 201
        predicted = http.get("/predict", params={"length": UNSAFE_AT}).json()
        assert predicted["within_limits"] is False
        unsafe = wait_for(http, submit(http, task={"length": UNSAFE_AT}, init="auto")["id"],
                          ended)
        assert (unsafe["status"], unsafe["attempts"], unsafe["init"]) == ("failed", 1, "model")
        assert "outside the robot's limits: peak velocity of y" in unsafe["error"]
        assert not (unsafe["progress"] or {}).get("rollouts")
        queued = subprocess.run(
            [sys.executable, "-m", "gpdmp.worker", "submit", "--service", server.url,
             "--length", "0.37", "--alias", "production", "--max-rollouts", "30"],
            capture_output=True, text=True, timeout=60, check=True).stdout
        assert "from model (alias production)" in queued
        job_id = int(queued.split()[2].rstrip(":"))
        pinned = wait_for(http, job_id, ended)
        assert pinned["alias"] == "production" and pinned["start_version"] == 3, pinned
        assert pinned["progress"]["rollouts"] >= 11 and "skipped" in pinned["progress"]
        assert all("skipped" in point for point in pinned["progress"]["curve"])
    lines = guard_log.read_text().splitlines()
    assert not [line for line in lines if line.startswith("UNSAFE")], lines
    assert sum(int(line.split()[1]) for line in lines) >= pinned["progress"]["rollouts"]


def test_a_job_failing_on_every_attempt_ends_dead(serve, workers):
    server = serve(job_max_attempts=3)
    workers.start(server.url, "w1", "--environment", BROKEN)
    with httpx.Client(base_url=server.url, timeout=30) as http:
        job = wait_for(http, submit(http)["id"], ended)
        assert (job["status"], job["attempts"]) == ("dead", 3)
        assert "arm controller is not responding" in job["error"]
        # A job that cannot start at all is refused at submit (test_jobs_safety_e2e: one whose
        # start is unsafe fails at claim).
        no_model = http.post("/jobs", json={**QUICK, "init": "model"})
        assert no_model.status_code == 422 and "POST /primitives first" in no_model.text
        assert assert_one_primitive_per_done_job(http) == []


@pytest.mark.parametrize("database_url", [pytest.param("postgres",
                                                       marks=pytest.mark.postgres)],
                         indirect=True)
def test_two_services_two_workers_each_on_postgres(serve, workers):
    """The docker-compose topology without Docker: N API processes over one PostgreSQL."""
    servers = serve(2)
    for i, server in enumerate(servers):
        for j in range(2):
            workers.start(server.url, f"s{i}w{j}")
    with httpx.Client(timeout=30) as http:
        ids = [http.post(f"{servers[s % 2].url}/jobs", json={**QUICK, "seed": s}).json()["id"]
               for s in range(4)]
        http.base_url = servers[0].url
        finished = [wait_for(http, i, ended) for i in ids]
        assert [j["status"] for j in finished] == ["done"] * 4
        assert len({j["worker"] for j in finished}) >= 2  # the queue was shared
        assert len(assert_one_primitive_per_done_job(http)) == 4


def cli(*args: str, env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gpdmp.worker", *args], capture_output=True,
                          text=True, timeout=300, env={**os.environ, **env})


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_cli_submit_wait_status_cancel_with_a_token(serve, workers, database_url):
    """Scoped tokens end to end: the worker process runs its job with a `worker` token, the
    user's CLI submits and cancels with a `write` token; the robot's token cannot submit."""
    server = serve(api_token="s3cret")
    engine = make_engine(database_url)
    try:
        with write_session(engine) as session:
            robot = tokens.create(session, "robot-1", "worker")
            user = tokens.create(session, "lab-user", "write")
    finally:
        engine.dispose()
    env = {"GPDMP_SERVICE_URL": server.url, "GPDMP_API_TOKEN": user}
    refused = cli("status", env={**env, "GPDMP_API_TOKEN": "wrong"})
    assert refused.returncode == 1 and "401" in refused.stderr
    not_allowed = cli("submit", "--length", "0.37", env={**env, "GPDMP_API_TOKEN": robot})
    assert not_allowed.returncode == 1 and "403" in not_allowed.stderr
    assert "needs scope 'write'" in not_allowed.stderr
    workers.start(server.url, "w1", token=robot)
    done = cli("submit", "--length", "0.37", "--init", "demonstration", "--max-rollouts", "150",
               "--wait", env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "queued job 1" in done.stdout and "job 1 done" in done.stdout
    assert "stored primitive 1 {'length': 0.37} -> model v1 on 1 primitives" in done.stdout
    assert "rollout" in done.stderr  # the progress bar
    status = cli("status", env=env)
    assert status.returncode == 0 and "primitive 1 (v1)" in status.stdout
    one = cli("status", "1", env=env)
    assert one.returncode == 0 and "primitive_id: 1" in one.stdout
    ended = cli("cancel", "1", env=env)
    assert ended.returncode == 1 and "already ended (done)" in ended.stderr
    queued = cli("submit", "--length", "0.38", "--init", "nearest", env=env)
    assert queued.returncode == 0
    bad = cli("submit", "--length", "0.9", env=env)
    assert bad.returncode == 2 and "outside the limits" in bad.stderr
