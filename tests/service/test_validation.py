"""Bad input: 422 (or 404) naming the field and the reason; nothing stored, version unchanged."""

from __future__ import annotations

import json
import math

import pytest


def _mutate(body: dict, change: str) -> dict:
    body = json.loads(json.dumps(body))
    if change == "short":
        body["weights"]["y"] = body["weights"]["y"][:54]
    elif change == "long":
        body["weights"]["z"] = body["weights"]["z"] + [1.0]
    elif change == "missing_dim":
        del body["weights"]["z"]
    elif change == "extra_dim":
        body["weights"]["x"] = body["weights"]["y"]
    elif change == "length_high":
        body["task"]["length"] = 0.61
    elif change == "length_low":
        body["task"]["length"] = 0.19
    elif change == "length_text":
        body["task"]["length"] = "long"
    elif change == "length_string_number":
        body["task"]["length"] = "0.37"
    elif change == "length_bool":
        body["task"]["length"] = True
    elif change == "weights_integers":  # integers are numbers: accepted (see the test below)
        body["weights"]["y"] = [1] * 55
    elif change == "length_missing":
        body["task"] = {}
    elif change == "extra_task":
        body["task"]["mass"] = 0.1
    elif change == "extra_field":
        body["colour"] = "red"
    elif change == "bad_source":
        body["source"] = "dreamed"
    elif change == "negative_rollouts":
        body["rollouts"] = -1
    elif change == "weights_text":
        body["weights"]["y"][3] = "a"
    return body


CASES = [
    ("short", ["body", "weights", "y"], "expected 55 weights, got 54"),
    ("long", ["body", "weights", "z"], "expected 55 weights, got 56"),
    ("missing_dim", ["body", "weights", "z"], "dimension is missing"),
    ("extra_dim", ["body", "weights", "x"], "unknown dimension"),
    ("length_high", ["body", "task", "length"], "outside the admissible range"),
    ("length_low", ["body", "task", "length"], "outside the admissible range"),
    ("length_text", ["body", "task", "length"], "valid number"),
    ("length_string_number", ["body", "task", "length"], "valid number"),
    ("length_bool", ["body", "task", "length"], "valid number"),
    ("length_missing", ["body", "task", "length"], "required"),
    ("extra_task", ["body", "task", "mass"], "unknown task parameter"),
    ("extra_field", ["body", "colour"], "Extra inputs"),
    ("bad_source", ["body", "source"], "'demonstration', 'learned' or 'manual'"),
    ("negative_rollouts", ["body", "rollouts"], "greater than or equal to 0"),
    ("weights_text", ["body", "weights", "y", 3], "valid number"),
]


@pytest.mark.parametrize("change, loc, reason", CASES, ids=[c[0] for c in CASES])
def test_bad_primitive_is_422_and_nothing_is_stored(client, primitive_body, stored_state, change,
                                                    loc, reason):
    assert reason, "every case names the reason it expects"
    assert client.post("/primitives", json=primitive_body(0.37)).status_code == 201
    before = stored_state(client)
    response = client.post("/primitives", json=_mutate(primitive_body(0.35), change))
    assert response.status_code == 422, response.text
    details = response.json()["detail"]
    assert any(d["loc"][:len(loc)] == loc and reason in d["msg"] for d in details), details
    assert stored_state(client) == before


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize("where, loc", [
    (("reward",), ["body", "reward"]),
    (("weights", "y", 0), ["body", "weights", "y", 0]),
    (("task", "length"), ["body", "task", "length"]),
], ids=["reward", "weight", "length"])
def test_non_finite_numbers_are_refused(client, primitive_body, stored_state, value, where, loc):
    body = primitive_body(0.37)
    *path, last = where
    target = body
    for key in path:
        target = target[key]
    target[last] = value
    text = json.dumps(body)  # NaN, Infinity, -Infinity: JSON extensions Python's parser accepts
    assert sum(token in text for token in ("NaN", "Infinity")) == 1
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


def test_oversized_body_is_422(make_client, primitive_body, stored_state):
    client = make_client(max_body_bytes=5000)
    response = client.post("/primitives", json=primitive_body(0.37))  # ~2.5 kB: fine
    assert response.status_code == 201
    big = primitive_body(0.37, job_id="x" * 100)
    big["weights"]["y"] = [1.0 / 3.0] * 400
    response = client.post("/primitives", json=big)
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"] == ["body"]
    assert "larger than 5000 bytes" in response.json()["detail"][0]["msg"]

    def chunks():  # no Content-Length: the limit must hold for a streamed body too
        data = json.dumps(big).encode()
        for i in range(0, len(data), 1000):
            yield data[i:i + 1000]

    response = client.post("/primitives", content=chunks(),
                           headers={"content-type": "application/json"})
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"] == ["body"]
    assert stored_state(client) == (1, 1)


def test_integer_weights_and_task_are_numbers(client, primitive_body):
    body = _mutate(primitive_body(0.37), "weights_integers")
    body["task"]["length"] = 0  # an int, but outside the range: refused for the range only
    response = client.post("/primitives", json=body)
    assert response.status_code == 422
    assert "admissible range" in response.json()["detail"][0]["msg"]
    body["task"]["length"] = 0.4
    assert client.post("/primitives", json=body).status_code == 201


def test_malformed_json_is_422(client, stored_state):
    response = client.post("/primitives", content=b"{not json",
                           headers={"content-type": "application/json"})
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"][0] == "body"
    assert stored_state(client) == (0, 0)
