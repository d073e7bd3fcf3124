"""Model aliases (PUT/GET/DELETE /skills/{name}/aliases/{alias}, GET /predict?alias=) and the
safety gate's verdict on every prediction (within_limits, peaks), on both backends."""

from __future__ import annotations

from typing import Any

import pytest

from gpdmp.constants import METHODS
from tests.service.conftest import UNSAFE_AT, UNSAFE_DATABASE, steep_weights


def _insert(client, length: float) -> dict:
    body = {"task": {"length": length}, "weights": steep_weights(length), "source": "learned"}
    answer = client.post("/primitives", json=body)
    assert answer.status_code == 201, answer.text
    return answer.json()


@pytest.fixture
def unsafe(client):
    """The deliberately unsafe database: versions 1-4, one per primitive of UNSAFE_DATABASE."""
    for length in UNSAFE_DATABASE:
        _insert(client, length)
    return client


def test_every_method_reports_the_gate_and_an_extrapolation_outside_the_limits(unsafe):
    for method in METHODS:
        inside = unsafe.get("/predict", params={"length": 0.37, "method": method}).json()
        assert inside["within_limits"] is True and inside["violations"] == [], method
        assert set(inside["peaks"]) == {"velocity", "acceleration", "jerk", "workspace"}
        assert set(inside["peaks"]["velocity"]) == {"y", "z"}
        low, high = inside["peaks"]["workspace"]["y"]
        assert low < high
    model = unsafe.get("/predict", params={"length": UNSAFE_AT}).json()
    assert model["within_limits"] is False
    assert max(model["peaks"]["velocity"].values()) > 2.0
    assert any("velocity" in line and "above its limit 2" in line for line in model["violations"])
    # The nearest primitive (0.40 m) is a stored, safe policy: only the extrapolation is not.
    nearest = unsafe.get("/predict", params={"length": UNSAFE_AT, "method": "nearest"}).json()
    assert nearest["within_limits"] is True


def test_skills_declare_their_limits(client):
    for name in ("ball-in-cup", "throw"):
        safety = client.get(f"/skills/{name}").json()["safety"]
        assert set(safety) >= {"velocity", "acceleration", "jerk", "workspace"}
    assert client.get("/skills/ball-in-cup").json()["safety"]["velocity"] == {"y": 2.0, "z": 2.0}
    body: dict[str, Any] = {"name": "no-limits", "parameters": [{"name": "x"}],
            "dmp": {"dims": ["a"], "duration": 1.0, "start": [0.0], "goal": [1.0],
                    "n_kernels": 5}}
    assert client.post("/skills", json=body).json()["safety"] is None
    wrong = {**body, "name": "wrong-axes", "safety": {
        "velocity": {"b": 1.0}, "acceleration": {"a": 1.0}, "jerk": {"a": 1.0},
        "workspace": {"a": [0.0, 1.0]}}}
    answer = client.post("/skills", json=wrong)
    assert answer.status_code == 422 and "safety.velocity" in answer.text
    box = {**wrong, "safety": {**wrong["safety"], "velocity": {"a": 1.0},
                               "workspace": {"a": [1.0, 0.0]}}}
    assert client.post("/skills", json=box).status_code == 422


def test_an_alias_pins_its_version_while_learning_goes_on(unsafe):
    assert unsafe.get("/skills/ball-in-cup/aliases").json() == []
    put = unsafe.put("/skills/ball-in-cup/aliases/production", json={"version": 2})
    assert put.status_code == 201 and put.json()["version"] == 2
    assert put.json()["retracted"] == []
    pinned = unsafe.get("/predict", params={"length": 0.35, "alias": "production"}).json()
    assert pinned["version"] == 2 and pinned["alias"] == "production"
    same = unsafe.get("/predict", params={"length": 0.35, "version": 2}).json()
    assert pinned["weights"] == same["weights"]
    _insert(unsafe, 0.35)  # a new version: the alias does not follow it
    again = unsafe.get("/predict", params={"length": 0.35, "alias": "production"}).json()
    assert again["version"] == 2 and again["weights"] == pinned["weights"]
    assert unsafe.get("/predict", params={"length": 0.35}).json()["version"] == 5
    moved = unsafe.put("/skills/ball-in-cup/aliases/production", json={"version": 5})
    assert moved.status_code == 200 and moved.json()["version"] == 5
    assert unsafe.get("/skills/ball-in-cup/aliases/production").json()["version"] == 5
    unsafe.put("/skills/ball-in-cup/aliases/lab-2", json={"version": 1})
    listed = unsafe.get("/skills/ball-in-cup/aliases").json()
    assert [(a["alias"], a["version"]) for a in listed] == [("lab-2", 1), ("production", 5)]
    assert unsafe.get("/skills/throw/aliases").json() == []  # per skill
    assert unsafe.delete("/skills/ball-in-cup/aliases/lab-2").status_code == 204
    assert unsafe.get("/skills/ball-in-cup/aliases/lab-2").status_code == 404
    assert unsafe.delete("/skills/ball-in-cup/aliases/lab-2").status_code == 404


def test_unknown_and_retracted_versions_and_bad_input_are_refused(unsafe):
    unknown = unsafe.put("/skills/ball-in-cup/aliases/production", json={"version": 9})
    assert unknown.status_code == 404 and "1..4" in unknown.json()["detail"]
    empty = unsafe.put("/skills/throw/aliases/production", json={"version": 1})
    assert empty.status_code == 404 and "POST /primitives first" in empty.json()["detail"]
    assert unsafe.put("/skills/nope/aliases/production", json={"version": 1}).status_code == 404
    unsafe.put("/skills/ball-in-cup/aliases/old", json={"version": 3})
    first = unsafe.get("/primitives", params={"limit": 1}).json()["items"][0]["id"]
    assert unsafe.delete(f"/primitives/{first}",
                         params={"reason": "a bad trial"}).status_code == 200
    # Versions 1-4 were fitted on the retracted primitive; version 5 (the retraction) is not.
    retracted = unsafe.put("/skills/ball-in-cup/aliases/production", json={"version": 4})
    assert retracted.status_code == 409 and "retracted" in retracted.json()["detail"]
    assert unsafe.put("/skills/ball-in-cup/aliases/production",
                      json={"version": 5}).status_code == 201
    # An alias set before the retraction keeps its pin and says what happened.
    assert unsafe.get("/skills/ball-in-cup/aliases/old").json()["retracted"] == [first]
    for body in ({"version": 0}, {"version": "2"}, {}, {"version": 2, "x": 1}):
        assert unsafe.put("/skills/ball-in-cup/aliases/a", json=body).status_code == 422
    assert unsafe.put("/skills/ball-in-cup/aliases/Bad Name",
                      json={"version": 5}).status_code == 422
    assert unsafe.get("/predict", params={"length": 0.3, "alias": "none"}).status_code == 404
    both = unsafe.get("/predict", params={"length": 0.3, "alias": "production", "version": 5})
    assert both.status_code == 422 and both.json()["detail"][0]["loc"] == ["query", "alias"]


def test_a_jobs_start_is_resolved_and_checked_at_submit(client):
    """``auto`` (the default): the demonstration while the skill has no primitives, the model
    after; a start needing primitives on an empty skill, or an unknown alias, is a 422 with the
    fix rather than a job failing at claim."""
    empty = client.post("/jobs", json={"task": {"length": 0.37}})
    assert empty.status_code == 202 and empty.json()["init"] == "demonstration"
    for body, field, fix in (
            ({"init": "model"}, "init", "POST /primitives first"),
            ({"init": "nearest"}, "init", "POST /primitives first"),
            ({"method": "lwr"}, "init", "use init 'demonstration'"),
            ({"alias": "production"}, "init", "POST /primitives first")):
        answer = client.post("/jobs", json={"task": {"length": 0.37}, **body})
        assert answer.status_code == 422, body
        (detail,) = answer.json()["detail"]
        assert detail["loc"] == ["body", field] and fix in detail["msg"], detail
    _insert(client, 0.37)
    assert client.post("/jobs", json={"task": {"length": 0.37}}).json()["init"] == "model"
    unknown = client.post("/jobs", json={"task": {"length": 0.37}, "alias": "production"})
    assert unknown.status_code == 422
    assert unknown.json()["detail"][0]["loc"] == ["body", "alias"]
    assert "PUT /skills/ball-in-cup/aliases/production first" in unknown.text
    client.put("/skills/ball-in-cup/aliases/production", json={"version": 1})
    pinned = client.post("/jobs", json={"task": {"length": 0.37}, "alias": "production"})
    assert pinned.status_code == 202
    assert (pinned.json()["init"], pinned.json()["alias"]) == ("model", "production")
    wrong = client.post("/jobs", json={"task": {"length": 0.37}, "init": "demonstration",
                                       "alias": "production"})
    assert wrong.status_code == 422 and "alias applies to init='model' only" in wrong.text
