"""End to end: a real uvicorn server on a temporary SQLite file, spoken to over HTTP."""

from __future__ import annotations

import httpx
import numpy as np
import pytest

from gpdmp.worker.local import LocalService, free_port, wait_healthy


def test_restart_keeps_data_and_serves_the_same_version(start_server, tmp_path, primitive_body):
    env = {"GPDMP_DATA_DIR": str(tmp_path / "data"), "GPDMP_DATABASE_URL": ""}
    server = start_server(env)  # serve migrates the embedded SQLite database itself
    rng = np.random.default_rng(4)
    with httpx.Client(base_url=server.url, timeout=30) as http:
        assert http.get("/health").json() == {"status": "ok", "database": "ok"}
        assert http.get("/predict", params={"length": 0.39}).status_code == 409
        for length in (0.37, 0.34, 0.33, 0.40):
            assert http.post("/primitives", json=primitive_body(length, rng)).status_code == 201
        retracted = http.post("/primitives", json=primitive_body(0.35, rng)).json()
        assert http.delete(f"/primitives/{retracted['primitive']['id']}").status_code == 200
        before_model = http.get("/model").json()
        before_pred = http.get("/predict", params={"length": 0.39}).json()
        before_list = http.get("/primitives", params={"include_retracted": True}).json()
        assert http.get("/docs").status_code == 200
        assert "/predict" in http.get("/openapi.json").json()["paths"]
    server.stop()
    assert (tmp_path / "data" / "gpdmp.sqlite3").exists()

    server = start_server(env)
    with httpx.Client(base_url=server.url, timeout=30) as http:
        assert http.get("/model").json() == before_model
        after_pred = http.get("/predict", params={"length": 0.39}).json()
        assert after_pred == before_pred
        assert after_pred["version"] == 6
        assert http.get("/primitives", params={"include_retracted": True}).json() == before_list


def test_token_protected_server(start_server, tmp_path, primitive_body):
    server = start_server({"GPDMP_DATA_DIR": str(tmp_path / "d"), "GPDMP_DATABASE_URL": "",
                           "GPDMP_API_TOKEN": "tok"})
    with httpx.Client(base_url=server.url, timeout=30) as http:
        assert http.get("/health").status_code == 200
        assert http.post("/primitives", json=primitive_body(0.37)).status_code == 401
        auth = {"Authorization": "Bearer tok"}
        assert http.post("/primitives", json=primitive_body(0.37), headers=auth).status_code == 201


def test_a_server_that_exits_at_start_says_why(tmp_path):
    service = LocalService({"GPDMP_DATA_DIR": str(tmp_path), "GPDMP_API_TOKEN": " "})
    with pytest.raises(RuntimeError, match=r"(?s)ended before it answered \(exit code 2\).*"
                                           r"GPDMP_API_TOKEN"), service:
        pass
    assert not service.running and not service.log_path.exists()  # closed: its log removed


def test_waiting_for_a_server_that_never_answers_has_a_deadline():
    with pytest.raises(RuntimeError, match="did not answer /health with 200 within 0.3 s"):
        wait_healthy(f"http://127.0.0.1:{free_port()}", 0.3, output=lambda: "")
