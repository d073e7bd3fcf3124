"""GET /predict: methods, versions, extrapolation flag, trajectory, caching by version."""

from __future__ import annotations

import numpy as np
import pytest

from service.prediction import PREDICTORS


@pytest.fixture
def filled(client, primitive_body):
    rng = np.random.default_rng(2)
    for length in (0.31, 0.33, 0.35, 0.37, 0.40):
        assert client.post("/primitives", json=primitive_body(length, rng)).status_code == 201
    return client


def test_no_primitives_is_409_with_a_clear_message(client):
    response = client.get("/predict", params={"length": 0.40})
    assert response.status_code == 409
    assert "ball-in-cup" in response.json()["detail"]
    assert "no primitives" in response.json()["detail"]


def test_model_prediction_shape_and_flags(filled, weights_for):
    inside = filled.get("/predict", params={"length": 0.36}).json()
    assert set(inside) == {"skill", "task", "weights", "orders", "model_version",
                           "extrapolation", "in_valid_range", "method"}
    assert inside["skill"] == "ball-in-cup" and inside["method"] == "model"
    assert inside["task"] == {"length": 0.36} and inside["model_version"] == 5
    assert [len(inside["weights"][d]) for d in ("y", "z")] == [55, 55]
    assert inside["extrapolation"] is False and inside["in_valid_range"] is True
    # The synthetic truth is quadratic in y and constant in z: the fit must be close to it.
    truth = weights_for(0.36)
    assert np.allclose(inside["weights"]["y"], truth["y"], atol=0.05)
    assert np.allclose(inside["weights"]["z"], truth["z"], atol=0.05)

    outside = filled.get("/predict", params={"length": 0.50}).json()
    assert outside["extrapolation"] is True and outside["in_valid_range"] is False
    edge = filled.get("/predict", params={"length": 0.40}).json()
    assert edge["extrapolation"] is False


@pytest.mark.parametrize("method", ["lwr", "gpr", "nearest"])
def test_baselines_on_the_same_primitives(filled, method, weights_for):
    answer = filled.get("/predict", params={"length": 0.37, "method": method}).json()
    assert answer["method"] == method and answer["orders"] is None
    assert answer["model_version"] == 5
    assert [len(answer["weights"][d]) for d in ("y", "z")] == [55, 55]
    if method == "nearest":  # 0.37 is a stored primitive: its weights come back
        stored = filled.get("/primitives", params={"length_min": 0.37, "length_max": 0.37})
        assert np.allclose(answer["weights"]["y"], stored.json()["items"][0]["weights"]["y"])


def test_gpr_baseline_is_capped(make_client, primitive_body):
    client = make_client(max_gpr_primitives=2)
    for length in (0.33, 0.37, 0.40):
        client.post("/primitives", json=primitive_body(length))
    response = client.get("/predict", params={"length": 0.35, "method": "gpr"})
    assert response.status_code == 409 and "GPDMP_MAX_GPR_PRIMITIVES" in response.json()["detail"]
    ok = client.get("/predict", params={"length": 0.35, "method": "gpr", "version": 2})
    assert ok.status_code == 200


def test_old_versions_stay_readable(filled):
    v2 = filled.get("/predict", params={"length": 0.36, "version": 2}).json()
    assert v2["model_version"] == 2 and v2["orders"] == {"y": 0, "z": 0}
    assert v2["extrapolation"] is True  # version 2 was fitted on 0.31 and 0.33 only
    assert filled.get("/predict", params={"length": 0.36, "version": 6}).status_code == 404
    assert filled.get("/predict", params={"length": 0.36, "version": 0}).status_code == 422


def test_trajectory_included_on_request(filled):
    answer = filled.get("/predict", params={"length": 0.36, "include": "trajectory"}).json()
    trajectory = answer["trajectory"]
    assert set(trajectory) == {"t", "y", "z"}
    assert len(trajectory["t"]) == len(trajectory["y"]) == len(trajectory["z"]) == 1201
    assert trajectory["t"][0] == 0.0 and trajectory["t"][-1] == pytest.approx(2.4)
    assert np.all(np.isfinite(trajectory["y"]))


def test_cache_is_invalidated_by_a_new_version(filled, primitive_body):
    before = filled.get("/predict", params={"length": 0.36}).json()
    assert any(key[1] == 5 for key in PREDICTORS._entries)
    filled.post("/primitives", json=primitive_body(0.43))
    after = filled.get("/predict", params={"length": 0.36}).json()
    assert (before["model_version"], after["model_version"]) == (5, 6)


@pytest.mark.parametrize("params, field", [
    ({}, "length"),
    ({"length": "long"}, "length"),
    ({"length": "nan"}, "length"),
    ({"length": "inf"}, "length"),
    ({"length": 0.9}, "length"),
    ({"length": 0.1}, "length"),
    ({"length": "0.3,0.4"}, "length"),
    ({"length": 0.4, "lenght": 0.4}, "lenght"),
])
def test_bad_task_is_422_naming_the_field(filled, params, field):
    response = filled.get("/predict", params=params)
    assert response.status_code == 422, response.text
    detail = response.json()["detail"][0]
    assert detail["loc"] == ["query", field] and detail["msg"]


def test_unknown_skill_and_method(filled):
    assert filled.get("/predict", params={"length": 0.4, "skill": "nope"}).status_code == 404
    assert filled.get("/predict", params={"length": 0.4, "method": "svm"}).status_code == 422
