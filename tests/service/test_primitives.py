"""Primitives and model versions through the API: insert, list, retract, idempotency, history."""

from __future__ import annotations

import numpy as np


def test_insert_refits_and_versions_increment(client, primitive_body):
    rng = np.random.default_rng(0)
    versions = []
    for length in (0.37, 0.34, 0.33, 0.40):
        response = client.post("/primitives", json=primitive_body(length, rng))
        assert response.status_code == 201, response.text
        answer = response.json()
        assert answer["primitive"]["task"] == {"length": length}
        assert answer["primitive"]["skill"] == "ball-in-cup"
        assert len(answer["primitive"]["weights"]["y"]) == 55
        versions.append(answer["model_version"])
    assert [v["version"] for v in versions] == [1, 2, 3, 4]
    assert [v["n_primitives"] for v in versions] == [1, 2, 3, 4]
    assert versions[0]["orders"] == {"y": 0, "z": 0}  # one primitive: only order 0
    assert set(versions[-1]["orders"]) == {"y", "z"}

    assert response.headers["location"] == f"/primitives/{answer['primitive']['id']}"
    stored = client.get(f"/primitives/{versions[0]['primitive_id']}").json()
    assert stored["source"] == "learned" and stored["reward"] == 0.9 and stored["rollouts"] == 20
    assert stored["created_at"].endswith("Z")


def test_list_filters_and_keyset_pagination(client, primitive_body):
    lengths = [0.31, 0.33, 0.35, 0.37, 0.39, 0.41]
    for length in lengths:
        assert client.post("/primitives", json=primitive_body(length)).status_code == 201
    seen, after = [], None
    while True:
        params = {"limit": 4, "skill": "ball-in-cup"} | ({"after": after} if after else {})
        page = client.get("/primitives", params=params).json()
        seen += [p["task"]["length"] for p in page["items"]]
        after = page["next_after"]
        if after is None:
            break
    assert seen == lengths
    # The page is built without validation: every item must be what the validated read of
    # the same primitive answers (retracted ones included).
    retracted = page["items"][-1]["id"]  # 0.41, outside the window below
    client.delete(f"/primitives/{retracted}", params={"reason": "a test"})
    listed = client.get("/primitives", params={"include_retracted": True}).json()["items"]
    assert listed == [client.get(f"/primitives/{p['id']}").json() for p in listed]
    (gone,) = [p for p in listed if p["retracted"]]
    assert gone["id"] == retracted and gone["retracted_at"].endswith("Z")
    window = client.get("/primitives", params={"length_min": 0.34, "length_max": 0.40}).json()
    assert [p["task"]["length"] for p in window["items"]] == [0.35, 0.37, 0.39]
    for bad, field, reason in [({"lenght_min": 0.3}, "lenght_min", "unknown parameter"),
                               ({"length_min": "x"}, "length_min", "finite number"),
                               ({"length_max": "nan"}, "length_max", "finite number"),
                               ({"length_min": "-inf"}, "length_min", "finite number")]:
        response = client.get("/primitives", params=bad)
        assert response.status_code == 422, bad
        detail = response.json()["detail"][0]
        assert detail["loc"] == ["query", field] and reason in detail["msg"], detail
    assert client.get("/primitives", params={"skill": "nope"}).status_code == 404


def test_retract_keeps_for_audit_and_refits_without_it(client, primitive_body):
    ids = [client.post("/primitives", json=primitive_body(x)).json()["primitive"]["id"]
           for x in (0.33, 0.37, 0.40)]
    response = client.delete(f"/primitives/{ids[1]}", params={"reason": "bad rollout"})
    assert response.status_code == 200, response.text
    answer = response.json()
    assert answer["primitive"]["retracted"] is True
    assert answer["primitive"]["retracted_reason"] == "bad rollout"
    assert answer["model_version"]["version"] == 4
    assert answer["model_version"]["cause"] == "retract"
    assert answer["model_version"]["n_primitives"] == 2
    assert client.get("/model").json()["primitive_ids"] == [ids[0], ids[2]]

    again = client.delete(f"/primitives/{ids[1]}").json()  # idempotent: no new version
    assert again["model_version"]["version"] == 4
    assert client.get(f"/primitives/{ids[1]}").json()["retracted"] is True
    active = client.get("/primitives").json()["items"]
    assert [p["id"] for p in active] == [ids[0], ids[2]]
    audit = client.get("/primitives", params={"include_retracted": True}).json()["items"]
    assert len(audit) == 3
    assert client.delete("/primitives/999").status_code == 404
    assert client.get("/primitives/999").status_code == 404


def test_retracting_everything_leaves_an_empty_version(client, primitive_body):
    pid = client.post("/primitives", json=primitive_body(0.37)).json()["primitive"]["id"]
    answer = client.delete(f"/primitives/{pid}").json()
    assert answer["model_version"] == {**answer["model_version"], "version": 2,
                                       "n_primitives": 0, "orders": None}
    response = client.get("/predict", params={"length": 0.37})
    assert response.status_code == 409
    assert "no primitives" in response.json()["detail"]
    assert client.get("/predict", params={"length": 0.37, "version": 1}).status_code == 200


def test_idempotency_key_replays_and_stores_nothing_new(client, primitive_body, stored_state):
    body = primitive_body(0.37)
    headers = {"Idempotency-Key": "job-17-attempt-1"}
    first = client.post("/primitives", json=body, headers=headers)
    second = client.post("/primitives", json=body, headers=headers)
    assert first.status_code == second.status_code == 201
    assert first.json() == second.json()
    assert second.headers.get("idempotent-replayed") == "true"
    assert stored_state(client) == (1, 1)
    changed = client.post("/primitives", json=primitive_body(0.38), headers=headers)
    assert changed.status_code == 422
    assert changed.json()["detail"][0]["loc"] == ["header", "Idempotency-Key"]
    assert stored_state(client) == (1, 1)


def test_model_reports_every_criterion_and_history(client, primitive_body):
    rng = np.random.default_rng(1)
    for length in (0.31, 0.33, 0.35, 0.37, 0.40):
        client.post("/primitives", json=primitive_body(length, rng))
    model = client.get("/model").json()
    assert model["version"] == 5 and model["n_primitives"] == 5
    assert model["criterion"] == "modified_bic"
    # Refitted from the sufficient statistics: every criterion but LOO, which needs the
    # primitives (a skill selecting by LOO keeps the full path: test_skills_auth).
    assert set(model["table"]) == {"modified_bic", "aic", "bic", "aicc"}
    # K = 5: admissible orders have J <= K - 1, i.e. orders 0..3, for every dimension.
    assert set(model["table"]["modified_bic"]["y"]) == {"0", "1", "2", "3"}
    chosen = model["orders"]["y"]
    costs = model["table"]["modified_bic"]["y"]
    assert costs[str(chosen)] == min(v for v in costs.values() if v is not None)
    assert set(model["noise_scale"]) == {"y", "z"}
    assert model["task_bounds"] == {"length": [0.31, 0.40]}
    assert model["model"]["orders"] == [model["orders"]["y"], model["orders"]["z"]]

    old = client.get("/model", params={"version": 2}).json()
    assert old["n_primitives"] == 2 and old["orders"] == {"y": 0, "z": 0}
    assert client.get("/model", params={"version": 9}).status_code == 404
    history = client.get("/model/history", params={"limit": 3}).json()
    assert [v["version"] for v in history["items"]] == [1, 2, 3]
    rest = client.get("/model/history", params={"after": history["next_after"]}).json()
    assert [v["version"] for v in rest["items"]] == [4, 5] and rest["next_after"] is None


def test_model_before_any_primitive_is_409(client):
    response = client.get("/model")
    assert response.status_code == 409
    assert "POST /primitives" in response.json()["detail"]
