"""GET /predict: methods, versions, extrapolation flag, trajectory, caching by version."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from gpdmp.service.prediction import PredictorCache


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
    assert set(inside) == {"skill", "task", "weights", "orders", "version",
                           "extrapolation", "in_nominal_range", "method", "alias",
                           "within_limits", "peaks", "violations"}
    assert inside["skill"] == "ball-in-cup" and inside["method"] == "model"
    assert inside["task"] == {"length": 0.36} and inside["version"] == 5
    assert [len(inside["weights"][d]) for d in ("y", "z")] == [55, 55]
    assert inside["extrapolation"] is False and inside["in_nominal_range"] is True
    # The synthetic truth is quadratic in y and constant in z: the fit must be close to it.
    truth = weights_for(0.36)
    assert np.allclose(inside["weights"]["y"], truth["y"], atol=0.05)
    assert np.allclose(inside["weights"]["z"], truth["z"], atol=0.05)

    outside = filled.get("/predict", params={"length": 0.50}).json()
    assert outside["extrapolation"] is True and outside["in_nominal_range"] is False
    edge = filled.get("/predict", params={"length": 0.40}).json()
    assert edge["extrapolation"] is False


@pytest.mark.parametrize("method", ["lwr", "gpr", "nearest"])
def test_baselines_on_the_same_primitives(filled, method, weights_for):
    answer = filled.get("/predict", params={"length": 0.37, "method": method}).json()
    assert answer["method"] == method and answer["orders"] is None
    assert answer["version"] == 5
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
    assert v2["version"] == 2 and v2["orders"] == {"y": 0, "z": 0}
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


def test_predictors_are_built_once_per_version(filled, primitive_body, monkeypatch):
    builds = []
    build = PredictorCache._build

    def counting(self, session, skill, version, method, max_gpr):
        builds.append((version, method))
        return build(self, session, skill, version, method, max_gpr)

    monkeypatch.setattr(PredictorCache, "_build", counting)
    before = [filled.get("/predict", params={"length": x}).json() for x in (0.36, 0.38, 0.36)]
    assert builds == [(5, "model")]  # not recomputed per request
    assert before[0] == before[2] and before[0]["version"] == 5
    assert filled.post("/primitives", json=primitive_body(0.43)).status_code == 201
    after = filled.get("/predict", params={"length": 0.36}).json()
    assert builds == [(5, "model"), (6, "model")]  # a new version is a new entry
    assert after["version"] == 6 and after["weights"] != before[0]["weights"]
    old = filled.get("/predict", params={"length": 0.36, "version": 5}).json()
    assert old == before[0] and len(builds) == 2  # the old version's entry still serves


@pytest.mark.parametrize("params, field, reason", [
    ({}, "length", "required"),
    ({"length": "long"}, "length", "must be a finite number"),
    ({"length": "nan"}, "length", "finite"),
    ({"length": "inf"}, "length", "finite"),
    ({"length": 0.9}, "length", "outside the limits [0.2, 0.6] m"),
    ({"length": 0.1}, "length", "outside the limits [0.2, 0.6] m"),
    ({"length": "0.3,0.4"}, "length", "expected a number"),
    ({"length": 0.4, "lenght": 0.4}, "lenght", "unknown task parameter"),
    ({"length": 0.4, "version": "two"}, "version", "valid integer"),
    ({"length": 0.4, "version": "0"}, "version", "greater than or equal to 1"),
    ({"length": 0.4, "include": "video"}, "include", "trajectory"),
])
def test_bad_query_is_422_naming_the_field_and_reason(filled, params, field, reason):
    response = filled.get("/predict", params=params)
    assert response.status_code == 422, response.text
    detail = response.json()["detail"][0]
    assert detail["loc"] == ["query", field] and reason in detail["msg"], detail


def test_unknown_skill_and_method(filled):
    assert filled.get("/predict", params={"length": 0.4, "skill": "nope"}).status_code == 404
    assert filled.get("/predict", params={"length": 0.4, "method": "svm"}).status_code == 422


def test_two_apps_in_one_process_keep_their_own_caches(tmp_path, test_client_class,
                                                       weights_for):
    """Two databases whose skill, primitive and version ids collide: each app answers from its
    own rows (a cache shared by the process would serve the first app's predictor, or its
    stacked weights for a baseline, to the second)."""
    from gpdmp.service.app import create_app
    from gpdmp.service.config import Settings
    from gpdmp.service.migrate import upgrade

    urls = [f"sqlite:///{tmp_path / name}.sqlite3" for name in ("a", "b")]
    for url in urls:
        upgrade(url)
    apps = [create_app(Settings(database_url=url)) for url in urls]
    assert apps[0].state.caches is not apps[1].state.caches
    with test_client_class(apps[0]) as a, test_client_class(apps[1]) as b:
        for client, scale in ((a, 1.0), (b, 3.0)):
            for length in (0.31, 0.35, 0.40):
                weights = {d: [scale * w for w in ws] for d, ws in weights_for(length).items()}
                answer = client.post("/primitives", json={
                    "task": {"length": length}, "weights": weights, "source": "learned"})
                assert answer.status_code == 201
        ids = [[p["id"] for p in c.get("/primitives").json()["items"]] for c in (a, b)]
        assert ids[0] == ids[1]  # the ids collide
        for method in ("model", "nearest"):
            predictions = []
            for client in (a, b, a):  # a first fills its caches; b must not see them
                answer = client.get("/predict", params={"length": 0.35, "method": method})
                assert answer.status_code == 200 and answer.json()["version"] == 3
                predictions.append(np.asarray(answer.json()["weights"]["y"]))
            np.testing.assert_allclose(predictions[1], 3.0 * predictions[0], rtol=1e-6,
                                       atol=1e-6)
            np.testing.assert_array_equal(predictions[2], predictions[0])


def _slow_baselines(make_client, primitive_body, monkeypatch, seed: int, fitting,
                    fit_share: float = 1.0):
    """A client (overload bound 0.3 s) over 3 primitives whose every predictor build takes
    1.5 s more; ``fitting(version)`` is called in the building thread as it starts. Its
    baseline threads rest ``fit_share`` (default: never; the rest has its own test)."""
    client = make_client(overload_wait_s=0.3, baseline_fit_share=fit_share)
    rng = np.random.default_rng(seed)
    for length in (0.31, 0.35, 0.40):
        assert client.post("/primitives", json=primitive_body(length, rng)).status_code == 201
    build = PredictorCache._build

    def slow(self, session, skill, version, method, max_gpr):
        fitting(version)
        time.sleep(1.5)
        return build(self, session, skill, version, method, max_gpr)

    monkeypatch.setattr(PredictorCache, "_build", slow)
    return client


def test_a_baseline_being_fitted_answers_503_promptly_and_serves_once_fitted(
        make_client, primitive_body, monkeypatch):
    # A GPR fit taking 1.5 s (7.8 s at K = 218 in issue 19) never holds the request longer than
    # the overload bound: 503 with Retry-After, the fit going on in its own thread.
    fitting_threads: list[str] = []
    client = _slow_baselines(make_client, primitive_body, monkeypatch, 3,
                             lambda version: fitting_threads.append(
                                 threading.current_thread().name))
    began = time.monotonic()
    first = client.get("/predict", params={"length": 0.36, "method": "gpr"})
    assert time.monotonic() - began < 1.2
    assert first.status_code == 503 and first.headers["Retry-After"] == "1"
    assert "being fitted" in first.json()["detail"]
    assert fitting_threads[0].startswith("baseline-fit")
    deadline = time.monotonic() + 30
    while (second := client.get("/predict", params={"length": 0.36, "method": "gpr"})
           ).status_code == 503 and time.monotonic() < deadline:
        time.sleep(0.2)
    assert second.status_code == 200 and second.json()["version"] == 3, second.text
    assert len(fitting_threads) == 1  # fitted once, for every request that asked meanwhile
    # The global model is not a baseline: it is built in the request, never a 503.
    assert client.get("/predict", params={"length": 0.36}).status_code == 200


def test_a_request_does_not_wait_for_a_fit_that_cannot_end_within_its_bound(
        make_client, primitive_body, monkeypatch):
    # Once a fit of a skill's baseline took longer than the overload bound, the next version's
    # request for it is answered at once (Retry-After: that duration) instead of holding a
    # worker thread and an admission place for the whole bound; the fit still runs.
    fitted: list[int] = []
    client = _slow_baselines(make_client, primitive_body, monkeypatch, 4, fitted.append)
    rng = np.random.default_rng(4)
    params = {"length": 0.36, "method": "lwr"}
    began = time.monotonic()
    assert client.get("/predict", params=params).status_code == 503  # no fit measured yet
    assert time.monotonic() - began >= 0.3  # so it waited its bound
    deadline = time.monotonic() + 30
    while client.get("/predict", params=params).status_code == 503:
        assert time.monotonic() < deadline
        time.sleep(0.2)
    assert client.post("/primitives", json=primitive_body(0.42, rng)).status_code == 201
    answer = client.get("/predict", params=params)  # the message says it did not wait
    assert answer.status_code == 503 and answer.headers["Retry-After"] == "2", answer.text
    assert "by the last fit" in answer.json()["detail"]
    while (answer := client.get("/predict", params=params)).status_code == 503:
        assert time.monotonic() < deadline
        time.sleep(0.2)
    assert answer.json()["version"] == 4 and fitted == [3, 4]


def test_a_baseline_thread_rests_after_each_fit(make_client, primitive_body, monkeypatch):
    """With fit_share 0.5 the next fit starts no sooner than the last one's duration (1.5 s)
    after it ended, and a request meanwhile is answered 503 at once (the wait it is told, the
    rest and the fit: test_the_rest_is_in_the_expected_wait)."""
    starts: list[tuple[int, float]] = []
    client = _slow_baselines(make_client, primitive_body, monkeypatch, 5,
                             lambda version: starts.append((version, time.monotonic())),
                             fit_share=0.5)
    params = {"length": 0.36, "method": "lwr"}
    deadline = time.monotonic() + 30
    while (answer := client.get("/predict", params=params)).status_code == 503:
        assert time.monotonic() < deadline
        time.sleep(0.1)
    ended = time.monotonic()  # the fit of version 3 ended before this
    assert client.post("/primitives", json=primitive_body(0.42)).status_code == 201
    resting = client.get("/predict", params=params)
    assert resting.status_code == 503 and int(resting.headers["Retry-After"]) >= 2
    while (answer := client.get("/predict", params=params)).status_code == 503:
        assert time.monotonic() < deadline
        time.sleep(0.1)
    assert answer.json()["version"] == 4
    (first, began), (second, rested) = starts
    assert (first, second) == (3, 4)
    assert rested - began >= 2 * 1.5  # the fit, then as long again at rest
    assert rested - ended < 3.0  # and no longer than that


def test_the_rest_is_in_the_expected_wait():
    cache = PredictorCache(None, fit_share=0.25)  # type: ignore[arg-type]
    cache._durations[(1, "lwr")] = 1.0

    def left() -> float:
        expected = cache._expected_left((1, 7, "lwr"))
        assert expected is not None
        return expected

    assert left() == 1.0  # no rest pending: the fit alone
    cache._rest_until["lwr"] = time.monotonic() + 3.0
    assert 3.9 < left() <= 4.0  # queued: the rest, then the fit
    cache._started[(1, 7, "lwr")] = time.monotonic()
    assert 0.9 < left() <= 1.0  # started: what is left of it
    with pytest.raises(ValueError, match="fit_share"):
        PredictorCache(None, fit_share=0.0)  # type: ignore[arg-type]
