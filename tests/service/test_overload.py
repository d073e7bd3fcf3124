"""Overload sheds: a request waits at most GPDMP_OVERLOAD_WAIT_S for capacity, then 503 with
Retry-After; /health never waits (gpdmp.service.limits.Admission, gpdmp.service.db)."""

from __future__ import annotations

import asyncio
import contextlib
import time

import anyio
import httpx
import pytest

from gpdmp.service.limits import Admission


async def _slow_app(scope, receive, send) -> None:
    await receive()
    await asyncio.sleep(0.8)
    await send({"type": "http.response.start", "status": 200, "headers": []})
    await send({"type": "http.response.body", "body": b"ok"})


@pytest.mark.anyio
async def test_admission_sheds_beyond_its_capacity_after_the_wait_and_never_holds_health():
    app = Admission(_slow_app, capacity=2, wait_s=0.2)
    transport = httpx.ASGITransport(app=app)
    async with httpx.AsyncClient(transport=transport, base_url="http://x") as http:
        began = time.monotonic()
        answers = await asyncio.gather(*(http.post("/primitives", content=b"{}")
                                         for _ in range(3)),
                                       http.get("/health"))
        statuses = sorted(a.status_code for a in answers[:3])
        assert statuses == [200, 200, 503]
        shed = next(a for a in answers if a.status_code == 503)
        assert shed.headers["retry-after"] == "1" and "overloaded" in shed.json()["detail"]
        assert answers[3].status_code == 200  # /health passed beside the full places
        assert time.monotonic() - began < 1.5


@pytest.fixture
def anyio_backend():
    return "asyncio"


def test_a_read_waits_at_most_the_bound_for_a_session_then_503(make_client):
    client = make_client(overload_wait_s=0.3)
    app = client.app
    # Every read session taken (as by 16 slow reads): the next read sheds, /health answers.
    app.state.read_sessions = anyio.Semaphore(0)
    began = time.monotonic()
    response = client.get("/skills")
    assert response.status_code == 503 and response.headers["Retry-After"] == "1"
    assert "read session" in response.json()["detail"]
    assert 0.25 < time.monotonic() - began < 2.0
    assert client.get("/health").status_code == 200


def test_a_writer_waits_for_the_sqlite_lock_at_most_until_its_deadline(tmp_path):
    from gpdmp.service.db import Writer, _sqlite_writer_lock, make_engine
    from gpdmp.service.errors import Overloaded

    engine = make_engine(f"sqlite:///{tmp_path}/w.sqlite3")
    try:
        lock = _sqlite_writer_lock(engine)
        assert not isinstance(lock, contextlib.nullcontext)
        with lock:  # another writer of this process holds it
            began = time.monotonic()
            with pytest.raises(Overloaded, match="write lock"):
                Writer(engine, deadline=began + 0.3)(lambda session: None)
            assert 0.25 < time.monotonic() - began < 2.0
        assert Writer(engine, deadline=time.monotonic() + 0.3)(lambda session: 7) == 7
    finally:
        engine.dispose()
