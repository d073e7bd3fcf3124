"""Campaigns through the API, in process (no worker): bad input is a 422 naming the field; the
loop driven by hand through the workers' own endpoints (claim, complete, validity with the job)
queues the planner's steps, counts rollouts by kind, ends done / exhausted / cancelled, and a
validation's evaluation must be held out and the one the job asked for. Both backends."""

from __future__ import annotations

import pytest

from gpdmp import streams
from tests.service.conftest import weights_for

NARROW = {"length": [0.36, 0.38]}


def start(client, **body) -> dict:
    response = client.post("/campaigns", json={"range": NARROW, "budget": 5000, **body})
    assert response.status_code == 202, response.text
    assert response.headers["Location"] == f"/campaigns/{response.json()['id']}"
    return response.json()


def claim(client, kinds=("learn", "validate")) -> dict:
    response = client.post("/jobs/claim", json={"worker": "hand", "kinds": list(kinds)})
    assert response.status_code == 200, response.text
    return response.json()


def complete_learn(client, lease: dict, rollouts: int = 30, checks: int = 11) -> dict:
    job = lease["job"]
    response = client.post(f"/jobs/{job['id']}/complete", json={
        "lease_token": lease["lease_token"], "weights": weights_for(job["task"]["length"]),
        "reward": 0.95, "progress": {"rollouts": rollouts, "check_rollouts": checks}})
    assert response.status_code == 200, response.text
    return response.json()


def validation_body(lease: dict, successes, seed=None) -> dict:
    job = lease["job"]
    params = job["params"]
    return {"skill": job["skill"], "version": params["version"], "method": params["method"],
            "seed": streams.stream(streams.Purpose.HELDOUT, 0) if seed is None else seed,
            "job_id": job["id"], "lease_token": lease["lease_token"],
            "results": [{"task": t, "trials": params["trials"], "successes": successes(t)}
                        for t in params["tasks"]]}


@pytest.mark.parametrize(("body", "loc", "reason"), [
    ({"range": {"length": [0.1, 0.45]}}, ["body", "range", "length"], "outside the skill's limits"),
    ({"range": {"length": [0.40, 0.40]}}, ["body", "range", "length"], "empty range"),
    ({"range": {"length": [0.45, 0.30]}}, ["body", "range", "length"], "empty range"),
    ({"range": {"width": [0.3, 0.4]}}, ["body", "range", "width"], "unknown task parameter"),
    ({"range": {}}, ["body", "range"], "at least 1"),
    ({"range": NARROW, "plan": "fixed"}, ["body"], "a fixed plan needs its tasks"),
    ({"range": NARROW, "plan": "fixed", "tasks": []}, ["body"], "a fixed plan needs its tasks"),
    ({"range": NARROW, "tasks": [{"length": 0.37}]}, ["body"], "fixed plan only"),
    ({"range": NARROW, "plan": "fixed", "tasks": [{"length": 0.40}]},
     ["body", "tasks", 0, "length"], "outside the campaign's range"),
    ({"range": NARROW, "plan": "fixed", "tasks": [{"lenght": 0.37}]},
     ["body", "tasks", 0, "lenght"], "unknown task parameter"),
    ({"range": NARROW, "plan": "best"}, ["body", "plan"], "Input should be"),
    ({"range": NARROW, "budget": 0}, ["body", "budget"], "greater than or equal to 1"),
    ({"range": NARROW, "workers": 0}, ["body", "workers"], "greater than or equal to 1"),
    ({"range": {"length": [0.3, "0.4"]}}, ["body", "range", "length", 1], "valid number"),
])
def test_bad_campaigns_are_422_naming_the_field_and_store_nothing(client, body, loc, reason):
    response = client.post("/campaigns", json=body)
    assert response.status_code == 422, response.text
    detail = response.json()["detail"]
    assert any(d["loc"] == loc and reason in d["msg"] for d in detail), detail
    assert client.get("/campaigns").json()["items"] == []
    assert client.get("/jobs").json()["items"] == []


def test_unknown_skill_and_campaign_are_404(client):
    assert client.post("/campaigns", json={"skill": "juggling", "range": NARROW}
                       ).status_code == 404
    assert client.get("/campaigns/7").status_code == 404
    assert client.post("/campaigns/7/cancel").status_code == 404
    assert client.post(f"/campaigns/{2**36}/cancel").status_code == 404  # no row's id
    assert client.get(f"/campaigns/{2**36}").status_code == 404


def test_fixed_campaign_runs_the_loop_to_done_and_counts_every_rollout(client):
    campaign = start(client, plan="fixed", tasks=[{"length": 0.37}, {"length": 0.36}],
                     workers=1, trials=5)
    assert campaign["status"] == "running" and campaign["rollouts"]["total"] == 0
    (step,) = campaign["steps"]
    assert (step["position"], step["kind"], step["task"]) == (1, "learn", {"length": 0.37})
    assert "fixed plan task 1 of 2" in step["reason"]
    # A worker from before validation jobs claims learn jobs only (default kinds).
    lease = client.post("/jobs/claim", json={"worker": "old"}).json()
    assert lease["job"]["id"] == step["job_id"] and lease["job"]["kind"] == "learn"
    assert lease["job"]["init"] == "demonstration"  # no model yet
    complete_learn(client, lease, rollouts=30, checks=11)

    campaign = client.get(f"/campaigns/{campaign['id']}").json()
    assert [s["kind"] for s in campaign["steps"]] == ["learn", "validate"]
    assert campaign["steps"][0]["rollouts"]["total"] == 41
    assert client.post("/jobs/claim", json={"worker": "old"}).status_code == 204
    lease = claim(client)
    params = lease["job"]["params"]
    assert (lease["job"]["kind"], params["version"], params["trials"]) == ("validate", 1, 5)
    assert params["heldout"] == 0 and len(params["tasks"]) == 16
    assert all(0.36 <= t["length"] <= 0.38 for t in params["tasks"])

    # The evaluation the job asked for, on a held-out stream; anything else is refused.
    bad = validation_body(lease, lambda t: 5, seed=streams.stream(streams.Purpose.STOP_TEST, 0))
    response = client.post("/model/validity", json=bad)
    assert response.status_code == 422 and response.json()["detail"][0]["loc"] == ["body", "seed"]
    short = validation_body(lease, lambda t: 5)
    short["results"] = short["results"][:-1]
    assert client.post("/model/validity", json=short).status_code == 422
    # Valid below 0.37 only: not covered, so the plan learns its next task.
    response = client.post("/model/validity",
                           json=validation_body(lease, lambda t: 5 if t["length"] <= 0.37 else 2))
    assert response.status_code == 201, response.text
    assert response.json()["job_id"] == lease["job"]["id"]
    assert client.get(f"/jobs/{lease['job']['id']}").json()["status"] == "done"
    campaign = client.get(f"/campaigns/{campaign['id']}").json()
    below = max(t["length"] for t in params["tasks"] if t["length"] <= 0.37)
    assert campaign["coverage"] == {"length": [0.36, below]} and not campaign["covered"]
    assert campaign["steps"][1]["coverage"] == campaign["coverage"]
    assert campaign["steps"][2]["task"] == {"length": 0.36}

    lease = claim(client)
    assert lease["job"]["init"] == "model"  # from the model's prediction now
    complete_learn(client, lease, rollouts=12, checks=22)
    lease = claim(client)
    assert lease["job"]["params"]["version"] == 2
    client.post("/model/validity", json=validation_body(lease, lambda t: 5))
    campaign = client.get(f"/campaigns/{campaign['id']}").json()
    assert campaign["status"] == "done" and campaign["covered"], campaign
    assert campaign["coverage"] == {"length": [0.36, 0.38]} and campaign["coverage_version"] == 2
    assert campaign["rollouts"] == {"exploration": 42, "stop_test": 33,
                                    "validation": 2 * 16 * 5, "total": 42 + 33 + 160}
    assert sum(s["rollouts"]["total"] for s in campaign["steps"]) == 235
    assert client.post("/jobs/claim", json={"worker": "w", "kinds": ["learn", "validate"]}
                       ).status_code == 204  # nothing more queued
    assert client.post(f"/campaigns/{campaign['id']}/cancel").status_code == 409


def test_a_validation_with_unsafe_and_curtailed_tasks_goes_on_learning(client):
    """A task whose prediction is outside the robot's limits is posted not run (trials 0,
    unsafe): not valid, no rollout, the campaign goes on. The job's trials are curtailed at
    the coverage threshold: a task may stop where its decision is fixed, nowhere else."""
    campaign = start(client, plan="fixed", tasks=[{"length": 0.37}, {"length": 0.36}],
                     workers=1, trials=10)
    complete_learn(client, claim(client), rollouts=30, checks=11)
    lease = claim(client)
    params = lease["job"]["params"]
    assert params["curtail"] == [0.9] and params["trials"] == 10
    top = max(t["length"] for t in params["tasks"])
    why = "the predicted policy is outside the robot's limits: peak speed 2.4 > 2 m/s"

    def body(results) -> dict:
        out = validation_body(lease, lambda t: 0)
        out["results"] = [{"task": t, **results(t)} for t in params["tasks"]]
        return out

    def result(t) -> dict:
        if t["length"] == top:
            return {"trials": 0, "successes": 0, "unsafe": why}
        # 9 successes in 9 trials: valid at 0.9 whatever follows; 2 failures: not valid
        return ({"trials": 9, "successes": 9} if t["length"] <= 0.37
                else {"trials": 2, "successes": 0})

    # Malformed: fewer trials where the decision is not yet fixed (or was fixed earlier), or
    # trials 0 without the reason.
    for bad in ({"trials": 4, "successes": 4}, {"trials": 3, "successes": 0},
                {"trials": 10, "successes": 9, "unsafe": why}):
        response = client.post("/model/validity",
                               json=body(lambda t, bad=bad: bad if t == params["tasks"][0]
                                         else result(t)))
        assert response.status_code == 422, (bad, response.text)
        assert response.json()["detail"][0]["loc"][:2] == ["body", "results"]
    response = client.post("/model/validity", json=body(result))
    assert response.status_code == 201, response.text
    assert response.json()["results"][-1]["unsafe"] == why
    campaign = client.get(f"/campaigns/{campaign['id']}").json()
    assert campaign["status"] == "running", campaign
    below = max(t["length"] for t in params["tasks"] if t["length"] <= 0.37)
    assert campaign["coverage"] == {"length": [0.36, below]}
    n_valid = sum(t["length"] <= 0.37 for t in params["tasks"])
    n_invalid = len(params["tasks"]) - n_valid - 1
    assert campaign["steps"][1]["rollouts"]["validation"] == 9 * n_valid + 2 * n_invalid
    assert campaign["rollouts"]["total"] == 41 + 9 * n_valid + 2 * n_invalid
    assert [s["kind"] for s in campaign["steps"]] == ["learn", "validate", "learn"]
    assert campaign["steps"][2]["task"] == {"length": 0.36}


def test_budget_spent_ends_exhausted_with_the_coverage_reached(client):
    campaign = start(client, plan="grid", budget=50, trials=2)
    lease = claim(client)
    assert lease["job"]["max_rollouts"] <= 50
    complete_learn(client, lease, rollouts=40, checks=11)  # 51 >= 50
    campaign = client.get(f"/campaigns/{campaign['id']}").json()
    assert campaign["status"] == "exhausted", campaign
    assert "budget spent: 51 of 50" in campaign["error"]
    assert campaign["finished_at"] is not None


def test_cancel_ends_its_jobs_and_queues_nothing_more(client):
    campaign = start(client, plan="grid", workers=2)
    ids = [s["job_id"] for s in campaign["steps"]]
    assert len(ids) == 2  # two workers' worth at once, in distinct neighbourhoods
    tasks = [s["task"]["length"] for s in campaign["steps"]]
    assert abs(tasks[0] - tasks[1]) >= 0.1 * 0.02
    running = claim(client)
    answer = client.post(f"/campaigns/{campaign['id']}/cancel").json()
    assert answer["status"] == "cancelled"
    assert {client.get(f"/jobs/{i}").json()["status"] for i in ids} == {"cancelled"}
    beat = client.post(f"/jobs/{running['job']['id']}/heartbeat",
                       json={"lease_token": running["lease_token"]}).json()
    assert beat["cancelled"] is True
    assert client.post("/jobs/claim", json={"worker": "w"}).status_code == 204
    again = client.post(f"/campaigns/{campaign['id']}/cancel")
    assert again.status_code == 200 and again.json()["status"] == "cancelled"


def test_idempotent_start_and_keyset_pages(client):
    key = {"Idempotency-Key": "campaign-1"}
    first = client.post("/campaigns", json={"range": NARROW}, headers=key)
    again = client.post("/campaigns", json={"range": NARROW}, headers=key)
    assert again.json() == first.json() and again.headers["Idempotent-Replayed"] == "true"
    assert client.post("/campaigns", json={"range": {"length": [0.3, 0.4]}},
                       headers=key).status_code == 422
    start(client)
    page = client.get("/campaigns", params={"limit": 1}).json()
    assert [c["id"] for c in page["items"]] == [first.json()["id"]]
    assert page["items"][0]["steps"] is None
    rest = client.get("/campaigns", params={"after": page["next_after"]}).json()
    assert len(rest["items"]) == 1 and rest["next_after"] is None
    assert len(client.get("/jobs").json()["items"]) == 2  # one first step each, none replayed


def test_suggest_gives_the_active_plans_next_task(client):
    answer = client.get("/skills/ball-in-cup/suggest",
                        params={"length_min": 0.30, "length_max": 0.45})
    assert answer.status_code == 200, answer.text
    body = answer.json()
    assert body["kind"] == "learn" and 0.30 <= body["task"]["length"] <= 0.45
    assert body["reason"].startswith("active:") and body["version"] == 0
    for params, loc in [({"length_min": 0.3}, "length_max"),
                        ({"length_min": 0.3, "length_max": "x"}, "length_max"),
                        ({"length_min": 0.5, "length_max": 0.4}, "length"),
                        ({"length_min": 0.3, "length_max": 0.4, "width_min": 1}, "width_min")]:
        response = client.get("/skills/ball-in-cup/suggest", params=params)
        assert response.status_code == 422, (params, response.text)
        assert response.json()["detail"][0]["loc"][-1] == loc


def test_a_learn_step_whose_predicted_start_is_unsafe_starts_from_the_nearest_primitive(client):
    """The model fitted on the steep database extrapolates to a policy outside ball-in-cup's
    robot limits at 0.45 m (the paper's Fig. 7); a worker would refuse that start and the
    campaign would end failed, so the step starts from the nearest stored primitive and says
    why. Inside the range the model's prediction is the start as usual."""
    from tests.service.conftest import UNSAFE_AT, UNSAFE_DATABASE, steep_weights

    for length in UNSAFE_DATABASE:
        body = {"task": {"length": length}, "weights": steep_weights(length), "source": "learned"}
        assert client.post("/primitives", json=body).status_code == 201
    assert client.get("/predict", params={"length": UNSAFE_AT}).json()["within_limits"] is False
    campaign = start(client, range={"length": [0.30, UNSAFE_AT]}, plan="fixed", workers=3,
                     tasks=[{"length": UNSAFE_AT}, {"length": 0.35}])
    lease = claim(client)  # the stored model version is judged first, then the round learns
    assert lease["job"]["kind"] == "validate"
    response = client.post("/model/validity", json=validation_body(lease, lambda t: 0))
    assert response.status_code == 201, response.text
    campaign = client.get(f"/campaigns/{campaign['id']}").json()
    learn = {s["task"]["length"]: s for s in campaign["steps"] if s["kind"] == "learn"}
    assert set(learn) == {UNSAFE_AT, 0.35}
    init = {length: client.get(f"/jobs/{s['job_id']}").json()["init"]
            for length, s in learn.items()}
    assert init == {UNSAFE_AT: "nearest", 0.35: "model"}
    assert "outside the robot's limits" in learn[UNSAFE_AT]["reason"]
    assert "outside" not in learn[0.35]["reason"]


def test_a_campaign_over_two_task_parameters_covers_a_box(client):
    """throw's task has two parameters (distance, height): the range is a box, the learn
    steps lie in it and keep apart, a validation tries the candidate grid (16 x 16), and the
    coverage is the largest all-valid box of it (gpdmp.campaign.coverage)."""
    box = {"distance": [1.0, 1.4], "height": [0.0, 0.3]}
    campaign = start(client, skill="throw", range=box, workers=2, trials=3)
    learn = [s for s in campaign["steps"] if s["kind"] == "learn"]
    assert len(learn) == 2
    for s in learn:
        assert set(s["task"]) == {"distance", "height"}
        assert all(box[p][0] <= s["task"][p] <= box[p][1] for p in box)
    a, b = (s["task"] for s in learn)
    assert (a["distance"], a["height"]) != (b["distance"], b["height"])
    for _ in learn:
        lease = claim(client)
        d = lease["job"]["task"]["distance"]
        response = client.post(f"/jobs/{lease['job']['id']}/complete", json={
            "lease_token": lease["lease_token"], "reward": 0.9,
            "weights": {"x": [5.0 * d] * 30, "z": [1.0] * 30},
            "progress": {"rollouts": 20, "check_rollouts": 11}})
        assert response.status_code == 200, response.text
    lease = claim(client)
    params = lease["job"]["params"]
    assert lease["job"]["kind"] == "validate" and len(params["tasks"]) == 16 * 16
    # valid where height <= 0.2: the largest valid box is the whole distance range, 0-0.2 m
    response = client.post("/model/validity", json=validation_body(
        lease, lambda t: params["trials"] if t["height"] <= 0.2 + 1e-9 else 0))
    assert response.status_code == 201, response.text
    campaign = client.get(f"/campaigns/{campaign['id']}").json()
    assert campaign["coverage"] == {"distance": [1.0, 1.4], "height": [0.0, 0.2]}
    assert not campaign["covered"] and campaign["status"] == "running"
    assert [s["kind"] for s in campaign["steps"][3:]] == ["learn", "learn"]  # the next round
