"""Validity evaluations: stored against a model version, listed with it, bad input refused."""

from __future__ import annotations

import pytest
import sqlalchemy as sa

from gpdmp.service.db import make_engine

SEED = 2**40 + 2000  # above every learning seed: BIGINT on PostgreSQL


def _store(client, primitive_body, lengths=(0.33, 0.37, 0.40)) -> int:
    for length in lengths:
        assert client.post("/primitives", json=primitive_body(length)).status_code == 201
    return client.get("/model").json()["version"]


def _body(version: int, **extra) -> dict:
    return {"version": version, "method": "model", "seed": SEED, "results": [
        {"task": {"length": 0.36}, "trials": 10, "successes": 10, "mean_return": 0.97},
        {"task": {"length": 0.42}, "trials": 10, "successes": 3},
    ], **extra}


def test_store_list_and_read(client, primitive_body):
    version = _store(client, primitive_body)
    answer = client.post("/model/validity", json=_body(version))
    assert answer.status_code == 201, answer.text
    stored = answer.json()
    assert answer.headers["location"] == f"/model/validity/{stored['id']}"
    assert stored["skill"] == "ball-in-cup" and stored["version"] == version
    assert stored["seed"] == SEED
    assert [(r["task"], r["successes"], r["trials"], r["valid"]) for r in stored["results"]] == [
        ({"length": 0.36}, 10, 10, True), ({"length": 0.42}, 3, 10, False)]
    assert stored["results"][0]["mean_return"] == 0.97
    assert stored["results"][1]["mean_return"] is None

    # A later version gets its own evaluations; the earlier ones stay with their version.
    assert client.post("/primitives", json=primitive_body(0.43)).status_code == 201
    later = client.post("/model/validity", json=_body(version + 1, method="lwr")).json()
    assert client.get(f"/model/validity/{stored['id']}").json() == stored
    page = client.get("/model/validity", params={"version": version}).json()
    assert page == {"items": [stored], "next_after": None}
    everything = client.get("/model/validity").json()["items"]
    assert [e["id"] for e in everything] == [stored["id"], later["id"]]
    assert [e["id"] for e in client.get("/model/validity", params={"method": "lwr"}).json()[
        "items"]] == [later["id"]]
    first = client.get("/model/validity", params={"limit": 1}).json()
    assert first["next_after"] == stored["id"]
    rest = client.get("/model/validity", params={"after": first["next_after"]}).json()
    assert [e["id"] for e in rest["items"]] == [later["id"]] and rest["next_after"] is None


def test_a_task_not_run_is_stored_as_unsafe_and_not_valid(client, primitive_body, migrated_url):
    """A predicted policy outside the robot's limits is not run: trials 0 with the reason; it
    reads back not valid; a run task's stored result keeps its old shape (no "unsafe" key)."""
    from gpdmp.service.tables import ValidityEvaluation

    version = _store(client, primitive_body)
    why = "the predicted policy is outside the robot's limits: peak speed 2.4 > 2 m/s"
    body = _body(version)
    body["results"].append({"task": {"length": 0.45}, "trials": 0, "successes": 0,
                            "unsafe": why})
    answer = client.post("/model/validity", json=body)
    assert answer.status_code == 201, answer.text
    stored = answer.json()
    assert [(r["trials"], r["successes"], r["unsafe"], r["valid"]) for r in stored["results"]] == [
        (10, 10, None, True), (10, 3, None, False), (0, 0, why, False)]
    assert client.get(f"/model/validity/{stored['id']}").json() == stored
    engine = make_engine(migrated_url)
    try:
        with sa.orm.Session(engine) as session:
            row = session.get(ValidityEvaluation, stored["id"])
            assert row is not None
            assert ["unsafe" in r for r in row.results] == [False, False, True]
    finally:
        engine.dispose()


@pytest.mark.parametrize("change, loc", [
    ({"version": 0}, ["body", "version"]),
    ({"method": "magic"}, ["body", "method"]),
    ({"seed": -1}, ["body", "seed"]),
    ({"seed": 2**63}, ["body", "seed"]),
    ({"results": []}, ["body", "results"]),
    ({"results": [{"task": {"length": 0.9}, "trials": 10, "successes": 1}]},
     ["body", "results", 0, "task", "length"]),
    ({"results": [{"task": {"width": 0.3}, "trials": 10, "successes": 1}]},
     ["body", "results", 0, "task", "width"]),
    ({"results": [{"task": {"length": 0.3}, "trials": 10, "successes": 11}]},
     ["body", "results", 0]),
    ({"results": [{"task": {"length": 0.3}, "trials": 0, "successes": 0}]},
     ["body", "results", 0]),  # trials 0 only for a task not run (unsafe, with why)
    ({"results": [{"task": {"length": 0.3}, "trials": 10, "successes": 0, "unsafe": "fast"}]},
     ["body", "results", 0]),
    ({"results": [{"task": {"length": 0.3}, "trials": 0, "successes": 0, "unsafe": ""}]},
     ["body", "results", 0, "unsafe"]),
    ({"results": [{"task": {"length": 0.3}, "trials": 0, "successes": 0, "unsafe": 1}]},
     ["body", "results", 0, "unsafe"]),
    ({"results": [{"task": {"length": 0.3}, "trials": 0, "successes": 0, "unsafe": "fast",
                   "mean_return": 0.5}]}, ["body", "results", 0]),
    ({"results": [{"task": {"length": 0.3}, "trials": -1, "successes": 0}]},
     ["body", "results", 0, "trials"]),
    ({"results": [{"task": {"length": 0.3}, "trials": "10", "successes": 1}]},
     ["body", "results", 0, "trials"]),
    ({"results": [{"task": {"length": 0.3}, "trials": 10, "successes": 1}] * 2},
     ["body", "results", 1, "task"]),
    ({"extra": 1}, ["body", "extra"]),
])
def test_bad_input_is_refused_with_field_and_reason(client, primitive_body, change, loc):
    version = _store(client, primitive_body)
    answer = client.post("/model/validity", json={**_body(version), **change})
    assert answer.status_code == 422, answer.text
    detail = answer.json()["detail"]
    assert detail[0]["loc"] == loc and detail[0]["msg"]
    assert client.get("/model/validity").json()["items"] == []


def test_unknown_version_skill_or_evaluation_is_404(client, primitive_body):
    version = _store(client, primitive_body)
    assert client.post("/model/validity", json=_body(version + 5)).status_code == 404
    assert client.post("/model/validity",
                       json=_body(version, skill="no-such-skill")).status_code == 404
    assert client.get("/model/validity", params={"version": version + 5}).status_code == 404
    assert client.get("/model/validity/999").status_code == 404
    assert client.get("/model/validity").json()["items"] == []


def test_migration_creates_the_table(migrated_url):
    engine = make_engine(migrated_url)
    try:
        assert "validity_evaluations" in sa.inspect(engine).get_table_names()
    finally:
        engine.dispose()
