"""Skills (bundled default, new skills with vector task parameters), token auth, safe binding."""

from __future__ import annotations

import copy
import sqlite3

import numpy as np
import pytest

from gpdmp.service.app import InsecureBind, check_bind, create_app
from gpdmp.service.cli import main as cli_main
from gpdmp.service.config import Settings, is_loopback
from gpdmp.service.db import LoopConnection, make_engine

PLANAR = {
    "name": "planar-reach",
    "description": "reach a target on a table",
    "parameters": [{"name": "target", "unit": "m", "size": 2, "limits": [-1.0, 1.0]},
                   {"name": "speed", "unit": "m/s", "nominal": [0.2, 0.8], "limits": [0.1, 1.0]}],
    "dmp": {"dims": ["x", "y", "z"], "n_kernels": 10, "duration": 1.0,
            "start": [0.0, 0.0, 0.0], "goal": [0.1, 0.2, 0.0]},
    "selection": {"criterion": "loo", "max_order": 2},
}


def test_default_skill_from_assets(client):
    skills = client.get("/skills").json()
    assert [s["name"] for s in skills] == ["ball-in-cup", "throw"]
    skill = client.get("/skills/ball-in-cup").json()
    (length,) = skill["parameters"]
    assert length["name"] == "length" and length["unit"] == "m"
    assert length["nominal"] == [0.30, 0.45] and length["limits"] == [0.20, 0.60]
    assert skill["dmp"]["dims"] == ["y", "z"] and skill["dmp"]["n_kernels"] == 55
    assert skill["selection"]["criterion"] == "modified_bic"
    assert client.get("/skills/nope").status_code == 404


def test_new_skill_with_vector_task_parameter(client):
    response = client.post("/skills", json=PLANAR)
    assert response.status_code == 201, response.text
    assert response.json()["current_version"] == 0
    assert client.post("/skills", json=PLANAR).status_code == 409
    rng = np.random.default_rng(3)
    for _ in range(6):
        target, speed = rng.uniform(-0.5, 0.5, 2), rng.uniform(0.2, 0.8)
        weights = {d: (rng.normal(size=10) + target[0]).tolist() for d in ("x", "y", "z")}
        body = {"skill": "planar-reach", "task": {"target": target.tolist(), "speed": speed},
                "weights": weights}
        assert client.post("/primitives", json=body).status_code == 201
    answer = client.get("/predict", params={"skill": "planar-reach", "target": "0.1,-0.2",
                                            "speed": 0.5}).json()
    assert answer["task"] == {"target": [0.1, -0.2], "speed": 0.5}
    assert set(answer["weights"]) == {"x", "y", "z"} and len(answer["weights"]["x"]) == 10
    model = client.get("/model", params={"skill": "planar-reach"}).json()
    assert model["criterion"] == "loo" and len(model["task_bounds"]["target"]) == 2
    assert "loo" in model["table"]  # LOO keeps the full path on the primitives
    wrong = client.get("/predict", params={"skill": "planar-reach", "target": 0.1, "speed": 0.5})
    assert wrong.status_code == 422 and wrong.json()["detail"][0]["loc"] == ["query", "target"]
    # The default skill's model is untouched by another skill's primitives.
    assert client.get("/skills/ball-in-cup").json()["current_version"] == 0


@pytest.mark.parametrize("change, loc", [
    (lambda b: b.update(name="Bad Name"), ["body", "name"]),
    (lambda b: b["dmp"].update(dims=[]), ["body", "dmp", "dims"]),
    (lambda b: b["dmp"].update(n_kernels=1), ["body", "dmp", "n_kernels"]),
    (lambda b: b["dmp"].update(n_kernels=True), ["body", "dmp", "n_kernels"]),
    (lambda b: b["dmp"].update(wobble=1), ["body", "dmp"]),
    (lambda b: b["dmp"].update(duration="long"), ["body", "dmp"]),
    (lambda b: b["dmp"].update(duration=1e4, dt=0.001), ["body", "dmp"]),
    (lambda b: b["selection"].update(criterion="vibes"), ["body", "selection"]),
    (lambda b: b["parameters"][1].update(limits=[1.0, 0.1]), ["body", "parameters", 1, "limits"]),
    (lambda b: b["parameters"][1].update(name="method"), ["body", "parameters"]),
])
def test_bad_skill_definitions_are_422(client, change, loc):
    body = copy.deepcopy(PLANAR)
    change(body)
    response = client.post("/skills", json=body)
    assert response.status_code == 422, response.text
    assert response.json()["detail"][0]["loc"][:len(loc)] == loc
    assert [s["name"] for s in client.get("/skills").json()] == ["ball-in-cup", "throw"]


def test_bearer_token_everywhere_but_health(make_client, primitive_body, stored_state):
    client = make_client(api_token="s3cret")
    assert client.get("/health").status_code == 200
    # Every endpoint of the OpenAPI document, so that a new router without the dependency
    # fails here.
    endpoints = sorted((method, path) for path, methods in client.app.openapi()["paths"].items()
                       if path != "/health" for method in methods)
    # 19 + validity evaluations (3) + /auth/me + aliases (4) + campaigns (4) + suggest
    assert len(endpoints) == 32, endpoints
    for method, path in endpoints:
        url = (path.replace("{primitive_id}", "1").replace("{name}", "ball-in-cup")
               .replace("{job_id}", "1"))
        response = client.request(method, url, params={"length": 0.4})
        assert response.status_code == 401, (method, path)
        assert response.headers["www-authenticate"] == "Bearer"
    assert client.post("/primitives", json=primitive_body(0.37)).status_code == 401
    wrong = {"Authorization": "Bearer nope"}
    assert client.get("/skills", headers=wrong).status_code == 401
    good = {"Authorization": "Bearer s3cret"}
    assert client.get("/skills", headers=good).status_code == 200
    assert client.post("/primitives", json=primitive_body(0.37), headers=good).status_code == 201
    # Checked before the body is read: a malformed or oversized body is refused as unauthorised.
    for content in (b"{not json", b"[" + b"1.0," * 400_000 + b"1.0]"):
        response = client.post("/primitives", content=content,
                               headers={"content-type": "application/json"})
        assert response.status_code == 401, response.text
    assert client.get("/nowhere").status_code == 401
    assert client.get("/openapi.json").status_code == 200  # the docs hold no data
    basic = {"Authorization": "Basic s3cret"}
    assert client.post("/primitives", json=primitive_body(0.38), headers=basic).status_code == 401
    assert client.get("/skills/ball-in-cup", headers=good).json()["current_version"] == 1
    assert len(client.get("/primitives", headers=good).json()["items"]) == 1


def test_refuses_non_loopback_without_token(monkeypatch, capsys):
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.5")
    with pytest.raises(InsecureBind):
        check_bind(Settings(host="0.0.0.0", api_token=None))
    check_bind(Settings(host="0.0.0.0", api_token="t"))
    check_bind(Settings(host="127.0.0.1"))
    monkeypatch.delenv("GPDMP_API_TOKEN", raising=False)
    assert cli_main(["serve", "--host", "0.0.0.0", "--port", "8999"]) == 2
    assert "GPDMP_API_TOKEN" in capsys.readouterr().err


def test_app_refuses_non_loopback_without_token(migrated_url, test_client_class):
    # The application checks it too, for `uvicorn --factory service.app:create_app` without serve.
    app = create_app(Settings(database_url=migrated_url, host="0.0.0.0"))
    with pytest.raises(InsecureBind), test_client_class(app):
        pass


def test_health_reports_an_unreachable_database(make_client):
    client = make_client()
    client.app.state.engine.dispose()
    client.app.state.engine = make_engine("postgresql+psycopg://nobody@127.0.0.1:1/none")
    response = client.get("/health")
    assert response.status_code == 503 and response.json()["status"] == "error"


def test_health_on_sqlite_reads_the_file_on_the_event_loop(make_client, monkeypatch):
    from gpdmp.service.routes import health

    client = make_client()
    if not client.app.state.engine.url.get_backend_name() == "sqlite":
        pytest.skip("SQLite's path (PostgreSQL's check runs in a thread)")

    def no_thread(engine):
        raise AssertionError("the thread path ran")

    monkeypatch.setattr(health, "_check", no_thread)
    response = client.get("/health")
    assert response.status_code == 200 and response.json() == {"status": "ok", "database": "ok"}
    probe = client.app.state.health_probe[1]
    assert isinstance(probe, LoopConnection) and probe._connection is not None
    # Its connection is read-only: the check cannot write to the database.
    with pytest.raises(sqlite3.OperationalError, match="readonly"):
        probe._connection.execute("CREATE TABLE scratch (x)")


def test_health_goes_to_the_thread_path_when_the_file_cannot_be_read_at_once(make_client,
                                                                             monkeypatch):
    from gpdmp.service.routes import health

    client = make_client()
    calls = []
    real = health._check

    def counted(engine):
        calls.append(engine)
        return real(engine)

    monkeypatch.setattr(LoopConnection, "read", lambda self, sql: None)  # busy, unreadable
    monkeypatch.setattr(health, "_check", counted)
    assert client.get("/health").status_code == 200
    assert calls == [client.app.state.engine]
