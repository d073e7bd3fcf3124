"""Structured log lines (gpdmp.logfmt) and request ids: the service's, the worker's, and both
matched by the X-Request-ID the worker sends."""

from __future__ import annotations

import logging
import re
import subprocess
import sys

import numpy as np
import pytest

from gpdmp.logfmt import LogfmtFormatter, fields, value
from gpdmp.service.request_id import MAX_LENGTH, request_id

HEX_ID = re.compile(r"[0-9a-f]{32}")


def _lines(caplog, event: str) -> list[dict]:
    return [r.gpdmp_fields for r in caplog.records
            if getattr(r, "gpdmp_fields", {}).get("event") == event]


def _parsed(line: str) -> dict[str, str]:
    """A logfmt line's bare values (enough for the fields these tests read)."""
    return dict(pair.split("=", 1) for pair in line.split() if "=" in pair)


def test_insert_and_retract_log_one_line_each_with_the_refit(client, primitive_body, caplog):
    caplog.set_level(logging.INFO, logger="gpdmp.service")
    for length in (0.33, 0.37, 0.40):
        assert client.post("/primitives", json=primitive_body(length)).status_code == 201
    answer = client.post("/primitives", json=primitive_body(0.43),
                         headers={"X-Request-ID": "insert-4"})
    assert answer.status_code == 201 and answer.headers["X-Request-ID"] == "insert-4"
    inserts = _lines(caplog, "insert")
    assert len(inserts) == 4
    line = inserts[-1]
    version = answer.json()["model_version"]
    assert line["skill"] == "ball-in-cup" and line["K"] == 4 == version["n_primitives"]
    assert line["orders"] == version["orders"] and set(line["orders"]) == {"y", "z"}
    assert line["version"] == 4 and line["primitive"] == answer.json()["primitive"]["id"]
    assert 0 < line["fit_ms"] <= line["ms"]
    record = next(r for r in caplog.records if getattr(r, "gpdmp_fields", None) is line)
    text = LogfmtFormatter().format(record)
    assert re.search(r" event=insert skill=ball-in-cup primitive=4 source=learned K=4 "
                     r"orders=y:\d+,z:\d+ version=4 ms=[\d.]+ fit_ms=[\d.]+ "
                     r"request_id=insert-4$", text), text
    assert record.name == "gpdmp.service.repository"

    retracted = client.delete("/primitives/1")
    (line,) = _lines(caplog, "retract")
    assert line["K"] == 3 and line["version"] == 5 and line["primitive"] == 1
    assert HEX_ID.fullmatch(retracted.headers["X-Request-ID"])
    assert f"request_id={retracted.headers['X-Request-ID']}" in LogfmtFormatter().format(
        next(r for r in caplog.records if getattr(r, "gpdmp_fields", None) is line))
    client.delete("/primitives/1")  # a repeat changes nothing, refits nothing: no line
    assert len(_lines(caplog, "retract")) == 1


@pytest.mark.parametrize("hostile", [
    "x" * (MAX_LENGTH + 1),  # too long
    "two words",  # a space would split the log line's field
    'quote"d',
    "back\\slash",
])
def test_a_hostile_request_id_is_replaced_not_refused(client, hostile):
    answer = client.get("/skills", headers={"X-Request-ID": hostile})
    assert answer.status_code == 200
    assert HEX_ID.fullmatch(answer.headers["X-Request-ID"])


def test_request_ids_kept_made_and_refused_by_their_bytes():
    assert request_id([(b"x-request-id", b"a" * MAX_LENGTH)]) == "a" * MAX_LENGTH
    assert request_id([(b"x-request-id", b"worker-7:job=4/claim")]) == "worker-7:job=4/claim"
    for raw in (b"", b"ab\x01cd", b"ab\x7fcd", b"tab\there", "é".encode(), b"a\nb"):
        assert HEX_ID.fullmatch(request_id([(b"x-request-id", raw)])), raw
    assert HEX_ID.fullmatch(request_id([]))
    assert request_id([]) != request_id([])


def test_every_answer_carries_the_request_id(make_client, test_client_class, primitive_body):
    client = make_client(api_token="secret", max_body_bytes=2000)
    sent = {"X-Request-ID": "abc"}
    assert client.get("/skills", headers=sent).status_code == 401
    assert client.get("/skills", headers=sent).headers["X-Request-ID"] == "abc"
    auth = {**sent, "Authorization": "Bearer secret"}
    too_large = client.post("/primitives", json=primitive_body(0.37), headers=auth)
    assert too_large.status_code == 413 and too_large.headers["X-Request-ID"] == "abc"
    invalid = client.post("/primitives", json={"task": {}}, headers=auth)
    assert invalid.status_code == 422 and invalid.headers["X-Request-ID"] == "abc"
    assert client.get("/health").headers["X-Request-ID"]  # open paths too

    @client.app.get("/boom")
    def _boom() -> None:
        raise RuntimeError("boom")

    with test_client_class(client.app, raise_server_exceptions=False) as crashing:
        failed = crashing.get("/boom", headers=auth)
    assert failed.status_code == 500 and failed.headers["X-Request-ID"] == "abc"


def test_a_500_is_logged_with_its_request_id(make_client, test_client_class, caplog):
    app = make_client().app

    @app.get("/boom")
    def _boom() -> None:
        raise RuntimeError("boom")

    caplog.set_level(logging.INFO, logger="gpdmp.service")
    with test_client_class(app, raise_server_exceptions=False) as crashing:
        assert crashing.get("/boom", headers={"X-Request-ID": "r500"}).status_code == 500
    (record,) = [r for r in caplog.records if getattr(r, "gpdmp_fields", {}).get("event")
                 == "error"]
    line = LogfmtFormatter().format(record)
    assert 'status=500 method=GET path=/boom error="RuntimeError: boom" request_id=r500' in line


def test_job_transitions_log_a_line_each(client, primitive_body, weights_for, caplog):
    caplog.set_level(logging.INFO, logger="gpdmp.service")
    assert client.post("/primitives", json=primitive_body(0.37)).status_code == 201
    job = client.post("/jobs", json={"task": {"length": 0.40}}).json()
    lease = client.post("/jobs/claim", json={"worker": "w1"}).json()
    done = client.post(f"/jobs/{job['id']}/complete", json={
        "lease_token": lease["lease_token"], "weights": weights_for(0.40), "reward": 0.9,
        "progress": {"rollouts": 20}}, headers={"X-Request-ID": "complete-1"})
    assert done.status_code == 200
    (submit,), (claim,), (complete,) = (_lines(caplog, f"job_{e}")
                                        for e in ("submit", "claim", "complete"))
    assert submit["job"] == claim["job"] == complete["job"] == job["id"]
    assert claim["status"] == "running" and claim["worker"] == "w1" and claim["attempts"] == 1
    assert complete["status"] == "done" and complete["rollouts"] == 20
    assert complete["version"] == 2
    insert = _lines(caplog, "insert")[-1]
    assert insert["job"] == job["id"] and insert["K"] == 2 and insert["source"] == "learned"

    other = client.post("/jobs", json={"task": {"length": 0.33}}).json()
    lease = client.post("/jobs/claim", json={"worker": "w2"}).json()
    assert client.post(f"/jobs/{other['id']}/fail", json={
        "lease_token": lease["lease_token"], "error": "simulator crashed\ntraceback ...",
        "retryable": True}).status_code == 200
    (failed,) = _lines(caplog, "job_fail")
    assert failed["status"] == "queued" and failed["error"] == "simulator crashed"


def test_logfmt_values_are_one_line_and_quoted_when_needed():
    assert fields(a=1, b=None, c=True, d=1.5, e={"y": 2, "z": 0}, f=[1, 2]) == \
        "a=1 c=true d=1.5 e=y:2,z:0 f=1,2"
    assert value("two words") == '"two words"'
    assert value('say "hi"\nnext') == '"say \\"hi\\"\\nnext"'
    assert value("a=b") == '"a=b"' and value("") == '""'
    assert "\n" not in value("\ud800 lone surrogate\n")


def test_the_worker_client_sends_a_request_id_the_service_logs(client, primitive_body,
                                                               caplog):
    from gpdmp.dmp import DMP
    from gpdmp.worker.client import ServiceClient

    caplog.set_level(logging.INFO, logger="gpdmp.service")
    worker_client = ServiceClient("http://testserver")
    worker_client._http = client  # the in-process app (TestClient is an httpx.Client)
    config = worker_client.dmp_config("ball-in-cup")
    first = worker_client.request_id
    body = primitive_body(0.37)
    worker_client.post_primitive("ball-in-cup", body["task"],
                                 DMP(config, np.array([body["weights"][d] for d in config.dims])))
    assert first is not None and HEX_ID.fullmatch(first) and worker_client.request_id != first
    record = next(r for r in caplog.records
                  if getattr(r, "gpdmp_fields", {}).get("event") == "insert")
    assert f"request_id={worker_client.request_id}" in LogfmtFormatter().format(record)


@pytest.mark.parametrize("level, shown", [("info", True), ("warning", False)])
def test_the_worker_cli_logs_at_its_level_on_stderr(start_server, database_url, level, shown):
    if not database_url.startswith("sqlite"):
        pytest.skip("the worker's logging does not depend on the database")
    server = start_server({"GPDMP_DATABASE_URL": database_url})
    result = subprocess.run(
        [sys.executable, "-m", "gpdmp.worker", "run", "--service", server.url, "--once",
         "--name", "w-log", "--log-level", level],
        capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout == ""  # lines go to stderr
    lines = [_parsed(line) for line in result.stderr.splitlines() if "logger=gpdmp" in line]
    events = [(line["level"], line.get("event")) for line in lines]
    if shown:
        assert ("info", "worker_start") in events and ("info", "worker_stop") in events
        (stop,) = [line for line in lines if line.get("event") == "worker_stop"]
        assert stop["worker"] == "w-log" and stop["jobs"] == "0"
        assert all(re.fullmatch(r"\S+=\S+( \S+=\S+)*", line)
                   for line in result.stderr.splitlines() if "logger=gpdmp" in line)
    else:
        assert events == []


def test_serve_writes_the_service_lines_at_its_log_level(start_server, database_url,
                                                         primitive_body):
    if not database_url.startswith("sqlite"):
        pytest.skip("the CLI's logging does not depend on the database")
    import httpx

    server = start_server({"GPDMP_DATABASE_URL": database_url}, log_level="info")
    answer = httpx.post(server.url + "/primitives", json=primitive_body(0.37),
                        headers={"X-Request-ID": "served-1"}, timeout=30)
    assert answer.status_code == 201 and answer.headers["X-Request-ID"] == "served-1"
    server.stop()
    output = server.output()
    (insert,) = [_parsed(line) for line in output.splitlines() if "event=insert" in line]
    assert insert["level"] == "info" and insert["logger"] == "gpdmp.service.repository"
    assert insert["request_id"] == "served-1" and insert["K"] == "1"
    assert "level=info logger=uvicorn.error" in output  # uvicorn's lines: the same format
