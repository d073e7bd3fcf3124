"""The job queue over HTTP (in-process app, real SQLite file and PostgreSQL): submit, claim,
heartbeat, complete, fail, cancel; fencing of stale leases; nothing stored twice or half."""

from __future__ import annotations

import time

import pytest

DEMO = {"task": {"length": 0.40}, "init": "demonstration"}


def submit(client, body=None, **headers):
    response = client.post("/jobs", json=body or DEMO, headers=headers)
    assert response.status_code == 202, response.text
    return response.json()


def claim(client, worker="w1", **extra):
    response = client.post("/jobs/claim", json={"worker": worker, **extra})
    assert response.status_code in (200, 204), response.text
    return response.json() if response.status_code == 200 else None


def complete_body(lease, weights, rollouts=12):
    curve = [{"rollout": i + 1, "return": 0.5, "best": 0.5} for i in range(rollouts)]
    return {"lease_token": lease["lease_token"], "weights": weights, "reward": 0.95,
            "progress": {"rollouts": rollouts, "check_rollouts": 22, "return": 0.5,
                         "best": 0.5, "curve": curve}}


def primitives(client):
    return client.get("/primitives", params={"include_retracted": True}).json()["items"]


def test_submit_claim_heartbeat_complete(client, weights_for):
    job = submit(client)
    assert (job["status"], job["attempts"], job["task"]) == ("queued", 0, {"length": 0.4})
    assert client.get(f"/jobs/{job['id']}").json() == job

    lease = claim(client, "w1")
    assert lease["job"]["id"] == job["id"]
    assert (lease["job"]["status"], lease["job"]["attempts"], lease["job"]["worker"]) == (
        "running", 1, "w1")
    assert claim(client, "w2") is None  # one job, one holder

    progress = {"rollouts": 5, "check_rollouts": 0, "skipped": 2, "return": 0.3, "best": 0.4,
                "curve": [{"rollout": 1, "return": 0.4, "best": 0.4, "skipped": 2}]}
    answer = client.post(f"/jobs/{job['id']}/heartbeat", json={
        "lease_token": lease["lease_token"], "progress": progress, "start_version": 0})
    assert answer.status_code == 200 and answer.json()["cancelled"] is False
    assert answer.json()["lease_expires_at"] >= lease["lease_expires_at"]
    seen = client.get(f"/jobs/{job['id']}").json()
    assert seen["progress"] == progress and seen["start_version"] == 0

    done = client.post(f"/jobs/{job['id']}/complete",
                       json=complete_body(lease, weights_for(0.40)))
    assert done.status_code == 200, done.text
    body = done.json()
    assert body["job"]["status"] == "done" and body["job"]["finished_at"]
    assert body["primitive"]["job_id"] == job["id"]
    assert body["primitive"]["task"] == {"length": 0.4}
    assert (body["primitive"]["rollouts"], body["primitive"]["reward"]) == (12, 0.95)
    assert body["model_version"]["version"] == 1
    assert body["job"]["primitive_id"] == body["primitive"]["id"]
    assert body["job"]["version"] == 1
    assert len(body["job"]["progress"]["curve"]) == 12

    stored = client.get(f"/primitives/{body['primitive']['id']}").json()
    assert stored["job_id"] == job["id"]
    assert [p["job_id"] for p in primitives(client)] == [job["id"]]


def test_repeated_complete_returns_the_same_primitive(client, weights_for):
    submit(client)
    lease = claim(client)
    body = complete_body(lease, weights_for(0.40))
    first = client.post(f"/jobs/{lease['job']['id']}/complete", json=body)
    again = client.post(f"/jobs/{lease['job']['id']}/complete", json=body)
    assert first.status_code == again.status_code == 200
    assert again.json()["primitive"] == first.json()["primitive"]
    assert len(primitives(client)) == 1
    assert client.get("/skills/ball-in-cup").json()["current_version"] == 1


def test_stale_and_wrong_tokens_are_refused_and_change_nothing(make_client, weights_for):
    client = make_client(job_lease_seconds=1.0)
    job = submit(client)
    first = claim(client, "w1")
    time.sleep(1.2)  # the lease expires
    second = claim(client, "w2")  # the claim requeues it first, then hands it out again
    assert second["job"]["id"] == job["id"] and second["job"]["attempts"] == 2
    before = client.get(f"/jobs/{job['id']}").json()
    for token in (first["lease_token"], "not-a-token"):
        for path, body in (("heartbeat", {}), ("complete", complete_body(
                {"lease_token": token}, weights_for(0.40))),
                ("fail", {"error": "x", "retryable": False})):
            response = client.post(f"/jobs/{job['id']}/{path}",
                                   json={**body, "lease_token": token})
            assert response.status_code == 409, (path, response.text)
            assert "lease" in response.json()["detail"]
    assert client.get(f"/jobs/{job['id']}").json() == before
    assert primitives(client) == []


def test_expired_lease_is_refused_even_before_anyone_reclaims(make_client, weights_for):
    client = make_client(job_lease_seconds=1.0)
    job = submit(client)
    lease = claim(client)
    time.sleep(1.2)
    response = client.post(f"/jobs/{job['id']}/complete",
                           json=complete_body(lease, weights_for(0.40)))
    assert response.status_code == 409 and "expired" in response.json()["detail"]
    seen = client.get(f"/jobs/{job['id']}").json()
    assert (seen["status"], seen["error"]) == ("queued", "lease expired: the worker stopped "
                                                         "heartbeating")
    assert primitives(client) == []


def test_retryable_failures_until_dead(client):
    job = submit(client)
    for attempt in (1, 2, 3):
        lease = claim(client)
        assert lease["job"]["attempts"] == attempt
        answer = client.post(f"/jobs/{job['id']}/fail", json={
            "lease_token": lease["lease_token"], "error": f"boom {attempt}", "retryable": True})
        assert answer.status_code == 200
    seen = client.get(f"/jobs/{job['id']}").json()
    assert (seen["status"], seen["attempts"], seen["error"]) == ("dead", 3, "boom 3")
    assert seen["finished_at"] and seen["lease_expires_at"] is None
    assert claim(client) is None


def test_failure_that_is_not_retryable_ends_the_job(client):
    job = submit(client)
    lease = claim(client)
    client.post(f"/jobs/{job['id']}/fail", json={
        "lease_token": lease["lease_token"], "error": "no primitives to predict from",
        "retryable": False})
    seen = client.get(f"/jobs/{job['id']}").json()
    assert (seen["status"], seen["attempts"]) == ("failed", 1)
    assert claim(client) is None


def test_release_requeues_without_spending_an_attempt(client):
    job = submit(client)
    for _ in range(5):  # more hand-backs than max_attempts: none counts
        lease = claim(client)
        answer = client.post(f"/jobs/{job['id']}/fail", json={
            "lease_token": lease["lease_token"], "error": "worker stopping", "release": True})
        assert answer.json()["status"] == "queued" and answer.json()["attempts"] == 0
    assert claim(client)["job"]["attempts"] == 1


def test_cancel_while_running_refuses_the_late_complete(client, weights_for):
    job = submit(client)
    lease = claim(client)
    cancelled = client.post(f"/jobs/{job['id']}/cancel")
    assert cancelled.status_code == 200 and cancelled.json()["status"] == "cancelled"
    beat = client.post(f"/jobs/{job['id']}/heartbeat", json={"lease_token": lease["lease_token"]})
    assert beat.status_code == 200 and beat.json()["cancelled"] is True
    late = client.post(f"/jobs/{job['id']}/complete",
                       json=complete_body(lease, weights_for(0.40)))
    assert late.status_code == 409 and "cancelled" in late.json()["detail"]
    assert primitives(client) == []
    assert client.get("/skills/ball-in-cup").json()["current_version"] == 0
    assert client.post(f"/jobs/{job['id']}/cancel").json()["status"] == "cancelled"


def test_cancel_queued_and_ended_jobs(client, weights_for):
    queued = submit(client)
    assert client.post(f"/jobs/{queued['id']}/cancel").json()["status"] == "cancelled"
    assert claim(client) is None
    job = submit(client)
    lease = claim(client)
    client.post(f"/jobs/{job['id']}/complete", json=complete_body(lease, weights_for(0.4)))
    response = client.post(f"/jobs/{job['id']}/cancel")
    assert response.status_code == 409 and "done" in response.json()["detail"]
    assert client.post("/jobs/999/cancel").status_code == 404


def test_submit_idempotency_key(client):
    first = client.post("/jobs", json=DEMO, headers={"Idempotency-Key": "q-1"})
    again = client.post("/jobs", json=DEMO, headers={"Idempotency-Key": "q-1"})
    assert first.status_code == again.status_code == 202
    assert again.json() == first.json() and again.headers["Idempotent-Replayed"] == "true"
    other = client.post("/jobs", json={**DEMO, "seed": 3}, headers={"Idempotency-Key": "q-1"})
    assert other.status_code == 422
    assert other.json()["detail"][0]["loc"] == ["header", "Idempotency-Key"]
    assert len(client.get("/jobs").json()["items"]) == 1


@pytest.mark.parametrize("change, loc, reason", [
    ({"task": {"length": 0.9}}, ["body", "task", "length"], "outside the limits"),
    ({"task": {"width": 0.3}}, ["body", "task", "width"], "unknown task parameter"),
    ({"task": {}}, ["body", "task", "length"], "required"),
    ({"init": "guess"}, ["body", "init"], "Input should be"),
    ({"method": "knn"}, ["body", "method"], "Input should be"),
    ({"init": "nearest", "method": "lwr"}, ["body"], "method applies to init='model' only"),
    ({"seed": -1}, ["body", "seed"], "greater than or equal to 0"),
    ({"seed": 2**32}, ["body", "seed"], "less than 4294967296"),
    ({"max_rollouts": 0}, ["body", "max_rollouts"], "greater than or equal to 1"),
    ({"max_rollouts": "10"}, ["body", "max_rollouts"], "valid integer"),
    ({"priority": 1}, ["body", "priority"], "Extra inputs"),
])
def test_bad_submissions_are_422_and_queue_nothing(client, change, loc, reason):
    response = client.post("/jobs", json={**DEMO, **change})
    assert response.status_code == 422, response.text
    detail = response.json()["detail"][0]
    assert detail["loc"] == loc and reason in detail["msg"], detail
    assert client.get("/jobs").json()["items"] == []


def test_bad_worker_calls_are_422(client, weights_for):
    job = submit(client)
    assert client.post("/jobs/claim", json={"worker": ""}).status_code == 422
    assert client.post("/jobs/claim", json={"worker": "a b"}).status_code == 422
    unknown = client.post("/jobs/claim", json={"worker": "w", "skills": ["juggling"]})
    assert unknown.status_code == 422 and unknown.json()["detail"][0]["loc"] == [
        "body", "skills", 0]
    lease = claim(client, skills=["ball-in-cup"])
    short = complete_body(lease, {"y": [0.0] * 3, "z": [0.0] * 55})
    response = client.post(f"/jobs/{job['id']}/complete", json=short)
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"] == ["body", "weights", "y"]
    assert client.get(f"/jobs/{job['id']}").json()["status"] == "running"  # nothing changed
    assert primitives(client) == []
    assert client.post("/jobs/7/heartbeat", json={"lease_token": "x"}).status_code == 404


def test_list_filters_and_keyset_pages(client):
    ids = [submit(client, {**DEMO, "seed": i})["id"] for i in range(5)]
    lease = claim(client)
    client.post(f"/jobs/{ids[1]}/cancel")
    page = client.get("/jobs", params={"limit": 2}).json()
    assert [j["id"] for j in page["items"]] == ids[:2] and page["next_after"] == ids[1]
    rest = client.get("/jobs", params={"limit": 10, "after": page["next_after"]}).json()
    assert [j["id"] for j in rest["items"]] == ids[2:] and rest["next_after"] is None
    by_status = {s: [j["id"] for j in client.get("/jobs", params={"status": s}).json()["items"]]
                 for s in ("queued", "running", "cancelled")}
    assert by_status == {"queued": ids[2:], "running": [lease["job"]["id"]],
                         "cancelled": [ids[1]]}
    assert client.get("/jobs", params={"status": "lost"}).status_code == 422
    assert client.get("/jobs", params={"skill": "juggling"}).status_code == 404
    assert len(client.get("/jobs", params={"skill": "ball-in-cup"}).json()["items"]) == 5


def test_reaper_requeues_an_abandoned_job_without_any_claim(make_client):
    client = make_client(job_lease_seconds=1.0, job_reap_seconds=0.2)
    job = submit(client)
    claim(client)
    deadline = time.monotonic() + 10
    while client.get(f"/jobs/{job['id']}").json()["status"] != "queued":
        assert time.monotonic() < deadline, "the reaper never requeued the job"
        time.sleep(0.2)
    assert client.get(f"/jobs/{job['id']}").json()["error"].startswith("lease expired")


def test_list_thins_long_curves_and_a_new_attempt_starts_clean(client):
    job = submit(client)
    lease = claim(client)
    curve = [{"rollout": i, "return": i / 1000, "best": i / 1000} for i in range(1, 1001)]
    client.post(f"/jobs/{job['id']}/heartbeat", json={
        "lease_token": lease["lease_token"], "start_version": 0,
        "progress": {"rollouts": 1000, "curve": curve}})
    assert client.get(f"/jobs/{job['id']}").json()["progress"]["curve"] == curve
    listed = client.get("/jobs").json()["items"][0]["progress"]["curve"]
    assert len(listed) <= 101 and listed[0] == curve[0] and listed[-1] == curve[-1]
    assert [p["rollout"] for p in listed] == sorted({p["rollout"] for p in listed})
    client.post(f"/jobs/{job['id']}/fail", json={"lease_token": lease["lease_token"],
                                                  "error": "robot stopped"})
    lease = claim(client)
    again = lease["job"]
    assert (again["attempts"], again["progress"], again["start_version"]) == (2, None, None)
    # ... and the rollouts the first attempt reported still count, with every later one's
    assert (again["earlier_rollouts"], again["earlier_check_rollouts"]) == (1000, 0)
    client.post(f"/jobs/{job['id']}/heartbeat", json={
        "lease_token": lease["lease_token"], "start_version": 0,
        "progress": {"rollouts": 20, "check_rollouts": 11}})
    released = client.post(f"/jobs/{job['id']}/fail", json={
        "lease_token": lease["lease_token"], "error": "worker stopping", "release": True})
    assert released.json()["status"] == "queued"
    third = claim(client)["job"]
    assert (third["earlier_rollouts"], third["earlier_check_rollouts"]) == (1020, 11)
