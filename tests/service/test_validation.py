"""Bad input: 422 (or 404) naming the field and the reason; nothing stored, version unchanged."""

from __future__ import annotations

import json

import pytest


def _set(*path: str | int, value):
    """A change of a request body: the item at ``path`` becomes ``value`` (or ``value(item)``)."""
    def change(body: dict) -> None:
        *parents, last = path
        target = body
        for key in parents:
            target = target[key]
        target[last] = value(target[last]) if callable(value) else value
    return change


LENGTH = ["body", "task", "length"]
CASES = [
    ("short", _set("weights", "y", value=lambda y: y[:54]), ["body", "weights", "y"],
     "expected 55 weights, got 54"),
    ("long", _set("weights", "z", value=lambda z: [*z, 1.0]), ["body", "weights", "z"],
     "expected 55 weights, got 56"),
    ("missing_dim", lambda b: b["weights"].pop("z"), ["body", "weights", "z"],
     "dimension is missing"),
    ("extra_dim", lambda b: b["weights"].update(x=b["weights"]["y"]), ["body", "weights", "x"],
     "unknown dimension"),
    ("length_high", _set("task", "length", value=0.61), LENGTH, "outside the limits"),
    ("length_low", _set("task", "length", value=0.19), LENGTH, "outside the limits"),
    ("length_text", _set("task", "length", value="long"), LENGTH, "valid number"),
    ("length_string_number", _set("task", "length", value="0.37"), LENGTH, "valid number"),
    ("length_bool", _set("task", "length", value=True), LENGTH, "valid number"),
    ("length_missing", _set("task", value={}), LENGTH, "required"),
    ("extra_task", _set("task", "mass", value=0.1), ["body", "task", "mass"],
     "unknown task parameter"),
    ("extra_field", _set("colour", value="red"), ["body", "colour"], "Extra inputs"),
    ("bad_source", _set("source", value="dreamed"), ["body", "source"],
     "'demonstration', 'learned' or 'manual'"),
    ("negative_rollouts", _set("rollouts", value=-1), ["body", "rollouts"],
     "greater than or equal to 0"),
    ("weights_text", _set("weights", "y", 3, value="a"), ["body", "weights", "y", 3],
     "valid number"),
]


@pytest.mark.parametrize("change, loc, reason", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_primitive_is_422_and_nothing_is_stored(client, primitive_body, stored_state, change,
                                                    loc, reason):
    assert reason, "every case names the reason it expects"
    assert client.post("/primitives", json=primitive_body(0.37)).status_code == 201
    before = stored_state(client)
    body = primitive_body(0.35)
    change(body)
    response = client.post("/primitives", json=body)
    assert response.status_code == 422, response.text
    details = response.json()["detail"]
    assert any(d["loc"][:len(loc)] == loc and reason in d["msg"] for d in details), details
    assert stored_state(client) == before


# NaN, Infinity, -Infinity: JSON extensions Python's parser accepts; 1e400 overflows to infinity.
@pytest.mark.parametrize("token", ["NaN", "Infinity", "-Infinity", "1e400"])
@pytest.mark.parametrize("where, loc", [
    (("reward",), ["body", "reward"]),
    (("weights", "y", 0), ["body", "weights", "y", 0]),
    (("task", "length"), ["body", "task", "length"]),
], ids=["reward", "weight", "length"])
def test_non_finite_numbers_are_refused(client, primitive_body, stored_state, token, where, loc):
    body = primitive_body(0.37)
    _set(*where, value=12345.678)(body)
    text = json.dumps(body)
    assert text.count("12345.678") == 1
    text = text.replace("12345.678", token)
    response = client.post("/primitives", content=text,
                           headers={"content-type": "application/json"})
    assert response.status_code == 422, response.text
    details = response.json()["detail"]
    assert any(d["loc"][:len(loc)] == loc and "finite number" in d["msg"] for d in details), details
    assert stored_state(client) == (0, 0)


def test_unknown_skill_is_404_and_nothing_stored(client, primitive_body, stored_state):
    response = client.post("/primitives", json=primitive_body(0.37, skill="juggling"))
    assert response.status_code == 404
    assert "juggling" in response.json()["detail"]
    assert stored_state(client) == (0, 0)


def test_oversized_body_is_413(make_client, primitive_body, stored_state):
    client = make_client(max_body_bytes=5000)
    response = client.post("/primitives", json=primitive_body(0.37))  # ~2.5 kB: fine
    assert response.status_code == 201
    big = primitive_body(0.37, client_ref="x" * 100)
    big["weights"]["y"] = [1.0 / 3.0] * 400
    response = client.post("/primitives", json=big)
    assert response.status_code == 413
    assert response.json()["detail"][0]["loc"] == ["body"]
    assert "larger than 5000 bytes" in response.json()["detail"][0]["msg"]

    def chunks():  # no Content-Length: the limit must hold for a streamed body too
        data = json.dumps(big).encode()
        for i in range(0, len(data), 1000):
            yield data[i:i + 1000]

    response = client.post("/primitives", content=chunks(),
                           headers={"content-type": "application/json"})
    assert response.status_code == 413
    assert response.json()["detail"][0]["loc"] == ["body"]
    assert stored_state(client) == (1, 1)


def test_integer_weights_and_task_are_numbers(client, primitive_body):
    body = primitive_body(0.37)
    body["weights"]["y"] = [1] * 55
    body["task"]["length"] = 0  # an int, but outside the range: refused for the range only
    response = client.post("/primitives", json=body)
    assert response.status_code == 422
    assert "outside the limits" in response.json()["detail"][0]["msg"]
    body["task"]["length"] = 0.4
    assert client.post("/primitives", json=body).status_code == 201


def test_malformed_json_is_422(client, stored_state):
    response = client.post("/primitives", content=b"{not json",
                           headers={"content-type": "application/json"})
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"][0] == "body"
    assert stored_state(client) == (0, 0)


def test_error_answers_are_bounded(client, primitive_body):
    # Many unknown keys (issue 19: 100,000 of them made a 9.8 MB answer): one error.
    body = {"task": {"length": 0.4}, **{f"k{i}": 1 for i in range(5000)}}
    response = client.post("/jobs", json=body)
    assert response.status_code == 422 and len(response.content) < 1000
    (error,) = response.json()["detail"]
    assert error["loc"] == ["body"] and "5000 unknown fields" in error["msg"]
    # Many errors of another kind: the first 20 and how many more; no input echoed in full.
    bad = primitive_body(0.4)
    bad["weights"]["y"] = ["x" * 5000] * 50
    response = client.post("/primitives", json=bad)
    assert response.status_code == 422 and len(response.content) < 10_000
    detail = response.json()["detail"]
    assert len(detail) == 21 and detail[-1]["type"] == "too_many_errors"
    assert detail[-1]["msg"] == "30 more errors not listed"
    assert all("input" not in e for e in detail)
