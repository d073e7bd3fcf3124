"""Issue 8's found cases as regressions: every one a 4xx naming the field, nothing stored.

Both backends (SQLite file, PostgreSQL schema), in process; the real-server cases (load,
slow clients) are in test_load.py, the generic search for the next case in test_fuzz.py.
"""

from __future__ import annotations

import copy
import json
from typing import Any

import numpy as np
import pytest

from gpdmp.service.cli import main as cli_main
from gpdmp.service.config import Settings
from gpdmp.service.fitting import StackCache
from gpdmp.service.prediction import PredictorCache, approx_nbytes
from gpdmp.service.schemas import DEFAULT_MAX_ABS_WEIGHT
from gpdmp.service.skills import bundled_definitions

BIG = 2**63  # beyond every database integer
SKILL = {
    "name": "reach",
    "parameters": [{"name": "distance", "limits": [0.0, 1.0]}],
    "dmp": {"dims": ["x"], "n_kernels": 5, "duration": 1.0, "start": [0.0], "goal": [1.0]},
}


def _post_json(client, path: str, text: str):
    """POST a body written by hand (lone surrogates as JSON escapes, NaN...)."""
    return client.post(path, content=text.encode(), headers={"content-type": "application/json"})


def _refused(response, status: int, loc: list) -> dict:
    assert response.status_code == status, response.text
    detail = response.json()["detail"]
    assert any(d["loc"][:len(loc)] == loc and d["msg"] for d in detail), detail
    return detail


def _skill(**changes) -> dict:
    body = copy.deepcopy(SKILL)
    for path, value in changes.items():
        target: Any = body
        *parents, last = path.split("__")
        for key in parents:
            target = target[int(key) if key.isdigit() else key]
        target[last] = value
    return body


# The skills the service creates from assets/skills/ (ball-in-cup and throw), in name order.
BUILT_IN = sorted(body.name for body in bundled_definitions())


def _skill_names(client) -> list[str]:
    response = client.get("/skills")
    assert response.status_code == 200, response.text
    return [s["name"] for s in response.json()]


# ---- integers beyond the database's range ----------------------------------------------------

@pytest.mark.parametrize("path", [f"/primitives/{BIG}", "/primitives/2147483648",
                                  "/primitives/0", "/primitives/-1"])
def test_an_id_that_cannot_exist_is_404(client, path):
    assert client.get(path).status_code == 404
    assert client.delete(path).status_code == 404


@pytest.mark.parametrize("path", ["/primitives/abc", "/primitives/1.5",
                                  "/primitives/" + "9" * 5000])
def test_a_malformed_id_is_422(client, path):
    _refused(client.get(path), 422, ["path", "primitive_id"])


@pytest.mark.parametrize("path, params, field", [
    ("/primitives", {"after": BIG}, "after"),
    ("/primitives", {"after": -1}, "after"),
    ("/model/history", {"after": BIG}, "after"),
    ("/model", {"version": BIG}, "version"),
    ("/model", {"version": "²"}, "version"),
    ("/predict", {"length": 0.4, "version": "²"}, "version"),
    ("/predict", {"length": 0.4, "version": "9" * 5000}, "version"),
    ("/predict", {"length": 0.4, "version": 2**31}, "version"),
    ("/predict", {"length": "٠.٤"}, "length"),  # Arabic-Indic digits: float() would take them
])
def test_integers_out_of_range_in_queries_are_422(client, path, params, field):
    _refused(client.get(path, params=params), 422, ["query", field])


def test_rollouts_beyond_the_database_range_are_422_and_nothing_stored(client, primitive_body,
                                                                      stored_state):
    _refused(client.post("/primitives", json=primitive_body(0.37, rollouts=2**31)), 422,
             ["body", "rollouts"])
    assert stored_state(client) == (0, 0)
    assert client.post("/primitives", json=primitive_body(0.37, rollouts=2**31 - 1)
                       ).status_code == 201


# ---- strings: lone surrogates and NUL ---------------------------------------------------------

def test_a_lone_surrogate_in_dims_is_422_and_skills_stay_readable(client):
    text = json.dumps(_skill()).replace('"dims": ["x"]', '"dims": ["\\ud800"]')
    assert "\\ud800" in text
    detail = _refused(_post_json(client, "/skills", text), 422, ["body", "dmp", "dims", 0])
    assert all("\ud800" not in json.dumps(d, ensure_ascii=False) for d in detail)
    assert _skill_names(client) == BUILT_IN


@pytest.mark.parametrize("field, loc", [
    ("job_id", ["body", "job_id"]),
    ("skill", ["body", "skill"]),
])
@pytest.mark.parametrize("bad", ["\\ud800", "a\\u0000b"], ids=["surrogate", "nul"])
def test_bad_characters_in_primitive_strings_are_422(client, primitive_body, stored_state, field,
                                                     loc, bad):
    text = json.dumps(primitive_body(0.37, **{field: "MARK"})).replace("MARK", bad)
    _refused(_post_json(client, "/primitives", text), 422, loc)
    assert stored_state(client) == (0, 0)


def test_a_surrogate_in_a_key_is_422_and_the_answer_encodable(client, primitive_body,
                                                              stored_state):
    text = json.dumps(primitive_body(0.37)).replace('"length"', '"\\udcff"')
    response = _post_json(client, "/primitives", text)
    assert response.status_code == 422
    response.content.decode("utf-8")  # strictly valid UTF-8: the key was replaced or escaped
    assert response.json()["detail"][0]["loc"][:2] == ["body", "task"]
    assert stored_state(client) == (0, 0)


@pytest.mark.parametrize("path, params, loc", [
    ("/predict", {"length": 0.4, "skill": "a\x00b"}, ["query", "skill"]),
    ("/primitives", {"skill": "a\x00b"}, ["query", "skill"]),
    ("/model", {"skill": "a\x00b"}, ["query", "skill"]),
    ("/model/history", {"skill": "a\x00b"}, ["query", "skill"]),
    ("/skills/a%00b", {}, ["path", "name"]),
])
def test_nul_in_names_is_422_on_both_backends(client, path, params, loc):
    _refused(client.get(path, params=params), 422, loc)


def test_nul_in_a_retraction_reason_is_422(client, primitive_body):
    pid = client.post("/primitives", json=primitive_body(0.37)).json()["primitive"]["id"]
    _refused(client.delete(f"/primitives/{pid}", params={"reason": "bad\x00"}), 422,
             ["query", "reason"])
    assert client.get(f"/primitives/{pid}").json()["retracted"] is False


@pytest.mark.parametrize("where", ["description", "parameters__0__unit",
                                   "parameters__0__description"])
def test_nul_in_skill_text_is_422(client, where):
    _refused(client.post("/skills", json=_skill(**{where: "a\x00b"})), 422,
             ["body", *[int(k) if k.isdigit() else k for k in where.split("__")]])
    assert _skill_names(client) == BUILT_IN


# ---- skill definitions: limits and selection options ------------------------------------------

@pytest.mark.parametrize("changes, loc", [
    ({"selection": {"variance_floor": "x"}}, ["body", "selection", "variance_floor"]),
    ({"selection": {"variance_floor": -1}}, ["body", "selection", "variance_floor"]),
    ({"selection": {"noise_scale": 0}}, ["body", "selection", "noise_scale"]),
    ({"selection": {"noise_scale": "huge"}}, ["body", "selection", "noise_scale"]),
    ({"selection": {"max_order": 2.5}}, ["body", "selection", "max_order"]),
    ({"selection": {"max_order": 11}}, ["body", "selection", "max_order"]),
    ({"selection": {"admissible": "any"}}, ["body", "selection", "admissible"]),
    ({"selection": {"noise_scale": "replicates"}}, ["body", "selection"]),
    ({"selection": {"replicate_scale": [1.0]}}, ["body", "selection"]),
    ({"selection": {"noise_scale": "replicates", "replicate_scale": [0.0]}},
     ["body", "selection", "replicate_scale", 0]),
    ({"selection": {"noise_scale": "replicates", "replicate_scale": [1.0, 2.0]}}, ["body"]),
    ({"selection": {"colour": 1}}, ["body", "selection", "colour"]),
    ({"dmp__n_kernels": 1000, "dmp__duration": 99.99, "dmp__dt": 0.001}, ["body", "dmp"]),
    ({"dmp__dims": [f"d{i}" for i in range(10_000)], "dmp__start": [0.0] * 10_000,
      "dmp__goal": [1.0] * 10_000}, ["body", "dmp", "dims"]),
    ({"dmp__dims": ["x y"]}, ["body", "dmp", "dims", 0]),
    ({"dmp__dims": ["x" * 33]}, ["body", "dmp", "dims", 0]),
    ({"dmp__dt": 2.0}, ["body", "dmp"]),
    ({"dmp__start": [1e300]}, ["body", "dmp", "start", 0]),
    ({"max_abs_weight": 1e300}, ["body", "max_abs_weight"]),
    ({"parameters": [{"name": "v", "size": 16}, {"name": "w", "size": 2}]}, ["body", "parameters"]),
    ({"parameters": [{"name": "v", "size": 16}], "selection": {"max_order": 4}}, ["body"]),
])
def test_skill_limits_are_422_and_nothing_stored(client, changes, loc):
    body = _skill(**{k: v for k, v in changes.items() if k != "selection"})
    if "selection" in changes:
        body["selection"] = changes["selection"]
    _refused(client.post("/skills", json=body), 422, loc)
    assert _skill_names(client) == BUILT_IN


def test_a_skill_with_replicate_noise_scales_fits(client, primitive_body):
    """s fixed beforehand, one per DMP dimension (the experiments' second arm)."""
    body = _skill(selection={"noise_scale": "replicates", "replicate_scale": [0.5]})
    assert client.post("/skills", json=body).status_code == 201
    rng = np.random.default_rng(1)
    for distance in (0.2, 0.5, 0.8):
        primitive = {"skill": "reach", "task": {"distance": distance},
                     "weights": {"x": rng.normal(size=5).tolist()}}
        assert client.post("/primitives", json=primitive).status_code == 201
    model = client.get("/model", params={"skill": "reach"}).json()
    assert model["noise_scale"] == {"x": 0.5}


def test_a_skill_at_the_limits_is_accepted_and_predicts(client):
    # 16 task components at order 2 (153 basis functions): enumerating the monomials used to
    # visit 3^16 tuples.
    body = _skill(parameters=[{"name": "v", "size": 16, "limits": [-1.0, 1.0]}],
                  selection={"max_order": 2})
    assert client.post("/skills", json=body).status_code == 201
    rng = np.random.default_rng(0)
    for _ in range(3):
        primitive = {"skill": "reach", "task": {"v": rng.uniform(-1, 1, 16).tolist()},
                     "weights": {"x": rng.normal(size=5).tolist()}}
        assert client.post("/primitives", json=primitive).status_code == 201
    answer = client.get("/predict", params={"skill": "reach", "v": ",".join(["0.1"] * 16),
                                            "include": "trajectory"})
    assert answer.status_code == 200, answer.text
    assert len(answer.json()["trajectory"]["t"]) == 501  # 1 s at 2 ms


# ---- weights: bounded per skill; the fit cannot raise on what was accepted --------------------

def test_weights_above_the_skills_limit_are_422(client, primitive_body, stored_state):
    assert client.get("/skills/ball-in-cup").json()["max_abs_weight"] == DEFAULT_MAX_ABS_WEIGHT
    body = primitive_body(0.37)
    body["weights"]["y"][3] = 1e154
    _refused(client.post("/primitives", json=body), 422, ["body", "weights", "y", 3])
    assert stored_state(client) == (0, 0)


def test_weights_at_the_largest_limit_fit(client):
    # 1e154 everywhere with three primitives raised LinAlgError in the fit; the largest limit a
    # skill may declare (1e12) must fit whatever the signs.
    body = _skill(max_abs_weight=1e12)
    assert client.post("/skills", json=body).status_code == 201
    for i, distance in enumerate((0.1, 0.5, 0.9, 0.2, 0.7)):
        weights = [1e12 * (-1) ** (i + j) for j in range(5)]
        answer = client.post("/primitives", json={"skill": "reach", "task": {"distance": distance},
                                                  "weights": {"x": weights}})
        assert answer.status_code == 201, answer.text
    assert client.get("/predict", params={"skill": "reach", "distance": 0.4}).status_code == 200


def test_a_prediction_that_overflows_is_422(client):
    # Primitives 1e-300 apart: the task normalisation maps a query at 1e9 to infinity, and the
    # linear model's answer with it; JSON has no infinity.
    body = _skill(parameters=[{"name": "distance"}])
    assert client.post("/skills", json=body).status_code == 201
    for i, distance in enumerate((0.0, 1e-300, 2e-300)):
        assert client.post("/primitives", json={"skill": "reach", "task": {"distance": distance},
                                                "weights": {"x": [1e5 * i] * 5}}).status_code == 201
    assert client.get("/model", params={"skill": "reach"}).json()["orders"] == {"x": 1}
    detail = _refused(client.get("/predict", params={"skill": "reach", "distance": 1e9}), 422,
                      ["query", "distance"])
    assert "not finite" in detail[0]["msg"]


# ---- deleting a skill created by mistake ---------------------------------------------------------

def test_a_skill_without_primitives_can_be_deleted_and_recreated(client, primitive_body):
    assert client.post("/skills", json=_skill()).status_code == 201
    assert client.get("/predict", params={"skill": "reach", "distance": 0.5}).status_code == 409
    assert client.delete("/skills/reach").status_code == 204
    assert client.get("/skills/reach").status_code == 404
    assert client.delete("/skills/reach").status_code == 404
    # The same name with another definition: no cached spec of the old one may answer.
    assert client.post("/skills", json=_skill(dmp__dims=["q"], dmp__n_kernels=3)).status_code == 201
    answer = client.post("/primitives", json={"skill": "reach", "task": {"distance": 0.5},
                                              "weights": {"q": [1.0, 2.0, 3.0]}})
    assert answer.status_code == 201, answer.text
    assert client.delete("/skills/reach").status_code == 409
    pid = answer.json()["primitive"]["id"]
    assert client.delete(f"/primitives/{pid}").status_code == 200
    assert client.delete("/skills/reach").status_code == 409  # retracted ones are kept
    for name in BUILT_IN:  # they held none either
        assert client.delete(f"/skills/{name}").status_code == 204
    assert _skill_names(client) == ["reach"]


def test_a_skill_with_learning_jobs_is_not_deleted(client):
    assert client.post("/skills", json=_skill()).status_code == 201
    job = client.post("/jobs", json={"skill": "reach", "task": {"distance": 0.5},
                                     "init": "demonstration"}).json()
    client.post(f"/jobs/{job['id']}/cancel")
    response = client.delete("/skills/reach")
    assert response.status_code == 409 and "learning jobs" in response.json()["detail"]
    assert client.get(f"/jobs/{job['id']}").json()["status"] == "cancelled"
    assert "reach" in _skill_names(client)


# ---- HTTP hygiene ------------------------------------------------------------------------------

def test_range_filters_in_the_wrong_order_are_422(client):
    _refused(client.get("/primitives", params={"length_min": 0.5, "length_max": 0.3}), 422,
             ["query", "length_min"])


def test_unparseable_bodies_say_why(client, stored_state):
    detail = _refused(_post_json(client, "/primitives", "{not json"), 422, ["body"])
    assert "Expecting property name" in detail[0]["msg"]
    response = client.post("/primitives", content=b'{"task": "\xff"}',
                           headers={"content-type": "application/json"})
    detail = _refused(response, 400, ["body"])
    assert "utf-8" in detail[0]["msg"] and "could not be parsed" in detail[0]["msg"]
    assert stored_state(client) == (0, 0)


@pytest.mark.parametrize("token", [" ", "   ", "\t", " s3cret", "s3cret\n", "s3\x01cret"])
def test_an_unsendable_token_is_refused_at_start(monkeypatch, capsys, token):
    with pytest.raises(ValueError, match="printable ASCII"):
        Settings(api_token=token)
    with pytest.raises(ValueError, match="printable ASCII"):
        Settings(api_token="s3\x00cret")  # an environment variable cannot hold NUL
    monkeypatch.setenv("GPDMP_API_TOKEN", token)
    assert cli_main(["serve", "--port", "8999"]) == 2
    assert "GPDMP_API_TOKEN" in capsys.readouterr().err


def test_empty_token_means_no_token():
    assert Settings(api_token="").token is None


# ---- memory: caches sized in bytes -------------------------------------------------------------

def test_predictor_cache_is_bounded_in_bytes():
    from gpdmp.service.prediction import Predictor

    cache = PredictorCache(StackCache(), max_bytes=3 * 8000)
    for version in range(1, 10):
        # A stand-in for an estimator: only the bytes it holds count here.
        predictor = Predictor(estimator={"coef": [np.zeros(1000)]},  # type: ignore[arg-type]
                              orders=None,
                              bounds=np.zeros((1, 2)))
        assert approx_nbytes(predictor) == 8016
        cache._put((1, version, "model"), predictor)
        assert cache.nbytes <= cache.max_bytes
    assert list(cache._entries) == [(1, v, "model") for v in (8, 9)]  # least recently used out
    cache._put((1, 99, "model"), Predictor(estimator=np.zeros(10_000),  # type: ignore[arg-type]
                                           orders=None, bounds=np.zeros((1, 2))))
    assert (1, 99, "model") not in cache._entries  # larger than the budget: not kept


def test_stack_cache_is_bounded_in_bytes():
    from gpdmp.service.fitting import Stack

    spec = type("Spec", (), {"id": 1})()  # remember() needs nothing of a SkillSpec but its id
    cache = StackCache(max_bytes=10 * 8 * 6)  # ten rows of 1 task value + 5 weights
    rows = {i: (np.zeros(1), np.zeros((1, 5))) for i in range(1, 30)}
    cache._add_rows(rows)
    assert cache.nbytes <= cache.max_bytes and list(cache._rows) == list(range(20, 30))
    stack = Stack(ids=(1, 2), tasks=np.zeros((2, 1)), weights=np.zeros((2, 1, 5)))
    cache.remember(spec, stack)
    assert cache.nbytes <= cache.max_bytes and cache._last[1] is stack


def test_a_skill_stored_with_a_lone_surrogate_before_the_fix_can_be_listed_and_deleted(
        make_client, database_url):
    if not database_url.startswith("sqlite"):
        pytest.skip("only SQLite stored such rows (PostgreSQL refused them with a 500)")
    from gpdmp.service.db import write_session
    from gpdmp.service.tables import Skill

    client = make_client()
    with write_session(client.app.state.engine) as session:
        session.add(Skill(name="legacy", description="", parameters=[{"name": "d", "size": 1}],
                          dmp={**_skill()["dmp"], "dims": ["\ud800"]}, selection={},
                          current_version=0))
        session.commit()
    response = client.get("/skills")
    assert response.status_code == 200
    assert [s["dmp"]["dims"] for s in response.json() if s["name"] == "legacy"] == [["\\ud800"]]
    assert client.delete("/skills/legacy").status_code == 204
    assert _skill_names(client) == BUILT_IN
