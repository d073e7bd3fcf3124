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


def _held_app(events: list[str], gates: dict[str, asyncio.Event]):
    """An ASGI app whose request ``/<name>`` records when it enters and waits for its gate."""

    async def app(scope, receive, send) -> None:
        await receive()
        name = scope["path"].strip("/")
        events.append(name)
        await gates[name].wait()
        await send({"type": "http.response.start", "status": 200, "headers": []})
        await send({"type": "http.response.body", "body": b"ok"})

    return app


@contextlib.asynccontextmanager
async def _client(app, gates: dict[str, asyncio.Event]):
    """A client of ``app``; every gate opens on the way out, so a failed assertion never leaves
    requests waiting (and the test hanging)."""
    try:
        async with httpx.AsyncClient(transport=httpx.ASGITransport(app=app),
                                     base_url="http://x") as http:
            try:
                yield http
            finally:
                for gate in gates.values():
                    gate.set()
    finally:
        for gate in gates.values():
            gate.set()


async def _until(condition, timeout: float = 2.0) -> None:
    with anyio.fail_after(timeout):
        while not condition():
            await asyncio.sleep(0.005)


@pytest.mark.anyio
async def test_a_write_is_admitted_before_reads_that_waited_longer():
    events: list[str] = []
    gates = {n: asyncio.Event() for n in ("r1", "r2", "r3", "w")}
    admission = Admission(_held_app(events, gates), capacity=1, wait_s=5.0,
                          reads_beside_writes=1)
    async with _client(admission, gates) as http:
        first = asyncio.create_task(http.get("/r1"))  # takes the one place
        await _until(lambda: events == ["r1"])
        waiting = [asyncio.create_task(http.get("/r2")), asyncio.create_task(http.get("/r3"))]
        await asyncio.sleep(0.05)
        write = asyncio.create_task(http.post("/w", content=b"{}"))  # arrives last
        await _until(lambda: len(admission.places._waiting[True]) == 1)
        gates["r1"].set()
        await _until(lambda: len(events) == 2)
        assert events == ["r1", "w"]  # the write went first
        for gate in gates.values():
            gate.set()
        answers = await asyncio.gather(first, write, *waiting)
    assert [a.status_code for a in answers] == [200] * 4
    assert events == ["r1", "w", "r2", "r3"]  # the reads in their order
    assert admission.places.reads == admission.places.writes == 0


@pytest.mark.anyio
async def test_while_a_write_runs_only_reads_beside_writes_reads_start():
    events: list[str] = []
    names = ("w", "r1", "r2", "r3", "r4")
    gates = {n: asyncio.Event() for n in names}
    admission = Admission(_held_app(events, gates), capacity=10, wait_s=5.0,
                          reads_beside_writes=2)
    async with _client(admission, gates) as http:
        write = asyncio.create_task(http.post("/w", content=b"{}"))
        await _until(lambda: events == ["w"])
        reads = [asyncio.create_task(http.get(f"/r{i}")) for i in range(1, 5)]
        await _until(lambda: len(events) == 3)
        await asyncio.sleep(0.05)
        assert sorted(events[1:]) == ["r1", "r2"]  # two beside the write, two wait
        assert admission.places.reads == 2 and len(admission.places._waiting[False]) == 2
        gates["w"].set()  # the write ends: the waiting reads start although r1, r2 go on
        await _until(lambda: len(events) == 5)
        for gate in gates.values():
            gate.set()
        answers = await asyncio.gather(write, *reads)
    assert [a.status_code for a in answers] == [200] * 5
    assert admission.places.reads == admission.places.writes == 0


@pytest.mark.anyio
async def test_a_read_held_back_by_writes_sheds_at_its_bound_and_gives_no_place_away():
    events: list[str] = []
    gates = {n: asyncio.Event() for n in ("w", "r1", "r2")}
    admission = Admission(_held_app(events, gates), capacity=10, wait_s=0.2,
                          reads_beside_writes=1)
    async with _client(admission, gates) as http:
        write = asyncio.create_task(http.post("/w", content=b"{}"))
        await _until(lambda: events == ["w"])
        beside = asyncio.create_task(http.get("/r1"))
        await _until(lambda: len(events) == 2)
        # r1 is the one read beside the write (bounded: admitted, r2 would wait for its gate)
        shed = await asyncio.wait_for(http.get("/r2"), 3)
        assert shed.status_code == 503 and shed.headers["retry-after"] == "1"
        assert not admission.places._waiting[False]  # the timed-out waiter left the queue
        for gate in gates.values():
            gate.set()
        assert [a.status_code for a in await asyncio.gather(write, beside)] == [200, 200]
    assert events == ["w", "r1"]
    assert admission.places.reads == admission.places.writes == 0
