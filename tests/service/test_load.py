"""A real server under many concurrent clients and under idle or slow ones: it never freezes.

Functional, not timed: every request must get a non-5xx answer before a generous deadline
(a freeze showed up as 30-60 s of timeouts, then 503s and 500s), and idle or trickling
connections must be closed by the server. Speed is measured in benchmarks/bench_service.py.
"""

from __future__ import annotations

import asyncio
import socket
import time

import httpx
import numpy as np

from gpdmp.service.migrate import upgrade

N_CLIENTS = 100
PER_CLIENT = 6
DEADLINE_S = 60.0  # per request; the freeze of issue 8 held requests 30-60 s and then failed


def _server(database_url: str, start_server, **env: str):
    if not database_url.startswith("sqlite"):
        upgrade(database_url)  # PostgreSQL: migrating is a separate step before serving
    return start_server({"GPDMP_DATABASE_URL": database_url, **env})


def _mix(index: int, i: int, primitive_body) -> tuple[str, str, dict]:
    """The request of client ``index`` at step ``i``: mostly reads, some inserts."""
    rng = np.random.default_rng(1000 * index + i)
    kind = (index + i) % 6
    if kind == 0:
        return "GET", "/model/history", {"params": {"limit": 1000}}
    if kind == 1:
        return "GET", "/health", {}
    if kind == 2:
        return "GET", "/predict", {"params": {"length": float(rng.uniform(0.3, 0.45))}}
    if kind == 3:
        return "GET", "/primitives", {"params": {"limit": 50}}
    if kind == 4 and index % 5 == 0:
        return "POST", "/primitives", {"json": primitive_body(float(rng.uniform(0.3, 0.45)), rng)}
    return "GET", "/model", {}


def test_many_concurrent_clients_get_answers_and_no_5xx(database_url, start_server,
                                                        primitive_body):
    server = _server(database_url, start_server)
    with httpx.Client(base_url=server.url, timeout=DEADLINE_S) as http:
        for length in (0.31, 0.35, 0.40):
            assert http.post("/primitives", json=primitive_body(length)).status_code == 201

    async def run() -> tuple[list[int], list[str]]:
        statuses: list[int] = []
        failures: list[str] = []
        # The client drops idle connections before the server's keep-alive timeout (5 s) does:
        # otherwise, on a loaded machine, a request can go out on a connection the server is
        # closing at that moment (a ReadError that no server could prevent).
        limits = httpx.Limits(max_connections=N_CLIENTS, keepalive_expiry=2.0)
        async with httpx.AsyncClient(base_url=server.url, timeout=DEADLINE_S,
                                     limits=limits) as http:
            start = asyncio.Event()

            async def client(index: int) -> None:
                await start.wait()
                for i in range(PER_CLIENT):
                    method, path, kwargs = _mix(index, i, primitive_body)
                    try:
                        response = await http.request(method, path, **kwargs)
                        statuses.append(response.status_code)
                    except httpx.HTTPError as exc:  # a timeout here is the freeze
                        failures.append(f"{method} {path}: {type(exc).__name__}")

            tasks = [asyncio.create_task(client(i)) for i in range(N_CLIENTS)]
            start.set()
            await asyncio.gather(*tasks)
        return statuses, failures

    statuses, failures = asyncio.run(run())
    assert not failures, failures[:10]
    assert len(statuses) == N_CLIENTS * PER_CLIENT
    assert all(s < 500 for s in statuses), sorted(set(statuses))
    assert set(statuses) == {200, 201}, sorted(set(statuses))
    with httpx.Client(base_url=server.url, timeout=DEADLINE_S) as http:
        assert http.get("/health").json() == {"status": "ok", "database": "ok"}
        inserts = sum(s == 201 for s in statuses)
        assert len(http.get("/model/history").json()["items"]) == 3 + inserts


def _closed_by_server(sock: socket.socket, within_s: float) -> bool:
    """True if the server closes the connection (EOF) within ``within_s`` seconds."""
    sock.settimeout(within_s)
    try:
        while sock.recv(4096):
            pass  # e.g. a 400 for a head that never ended; then EOF
        return True
    except TimeoutError:
        return False
    except ConnectionResetError:
        return True


def test_idle_and_slow_connections_are_closed(tmp_path, start_server):
    server = start_server({"GPDMP_DATA_DIR": str(tmp_path / "data"),
                           "GPDMP_TIMEOUT_REQUEST_HEAD_S": "1",
                           "GPDMP_TIMEOUT_KEEP_ALIVE_S": "1"})
    idle = [socket.create_connection(("127.0.0.1", server.port)) for _ in range(50)]
    slow = socket.create_connection(("127.0.0.1", server.port))
    slow.sendall(b"GET /health HTTP/1.1\r\nHost: x\r\n")
    began = time.monotonic()
    # A slowloris client: one header byte every 0.2 s never completes its head.
    slow.settimeout(0.2)
    closed = False
    while time.monotonic() - began < 10 and not closed:
        try:
            slow.sendall(b"X")
            closed = slow.recv(1) == b""
        except TimeoutError:
            continue
        except (BrokenPipeError, ConnectionResetError):
            closed = True
    assert closed, "a trickled request head kept its connection open"
    with httpx.Client(base_url=server.url, timeout=10) as http:
        assert http.get("/health").status_code == 200  # served meanwhile
    assert all(_closed_by_server(sock, within_s=10) for sock in idle)
    # A keep-alive connection idle after its answer is closed too.
    kept = socket.create_connection(("127.0.0.1", server.port))
    kept.sendall(b"GET /health HTTP/1.1\r\nHost: x\r\n\r\n")
    kept.settimeout(10)
    assert kept.recv(4096).startswith(b"HTTP/1.1 200")
    assert _closed_by_server(kept, within_s=10)
    for sock in (*idle, slow, kept):
        sock.close()


def _answer_within(sock: socket.socket, within_s: float) -> bytes:
    """What the server sends until it closes the connection (b"" if it never does)."""
    sock.settimeout(within_s)
    data = b""
    try:
        while chunk := sock.recv(4096):
            data += chunk
    except TimeoutError:
        return b""
    except ConnectionResetError:
        pass
    return data or b"closed"


def test_slow_and_ambiguous_bodies_are_answered_and_health_keeps_answering(tmp_path,
                                                                            start_server):
    server = start_server({"GPDMP_DATA_DIR": str(tmp_path / "data"),
                           "GPDMP_TIMEOUT_REQUEST_BODY_S": "2",
                           "GPDMP_LIMIT_CONCURRENCY": "40"})
    head = (b"POST /primitives HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
            b"Content-Length: 100000\r\n\r\n")
    began = time.monotonic()
    trickling = [socket.create_connection(("127.0.0.1", server.port)) for _ in range(30)]
    for sock in trickling:
        sock.sendall(head + b"{")
    # A Content-Length longer than what is sent, and both Content-Length and chunked.
    short = socket.create_connection(("127.0.0.1", server.port))
    short.sendall(head + b'{"task": {}}')
    both = socket.create_connection(("127.0.0.1", server.port))
    both.sendall(b"POST /primitives HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                 b"Content-Length: 12\r\nTransfer-Encoding: chunked\r\n\r\n" + b'{"task": {}}')
    assert _answer_within(both, 5).startswith(b"HTTP/1.1 400")
    # More open connections than the limit of 40: other requests are turned away, /health not.
    idle = [socket.create_connection(("127.0.0.1", server.port)) for _ in range(20)]
    with httpx.Client(base_url=server.url, timeout=5) as http:
        assert http.get("/skills").status_code == 503
        assert http.get("/health").status_code == 200
    for sock in idle:
        sock.close()
    # Every trickling body gets 408 and its connection closed, its bytes notwithstanding.
    for sock in trickling:
        sock.sendall(b" ")
    answers = [_answer_within(sock, 10) for sock in trickling]
    assert all(a.startswith(b"HTTP/1.1 408") for a in answers), {a[:12] for a in answers}
    assert b"GPDMP_TIMEOUT_REQUEST_BODY_S" in answers[0]
    assert _answer_within(short, 10).startswith(b"HTTP/1.1 408")
    assert time.monotonic() - began < 15
    with httpx.Client(base_url=server.url, timeout=5) as http:
        assert http.get("/health").status_code == 200
        assert http.get("/skills").status_code == 200
    assert "Traceback" not in server.output()
    for sock in (*trickling, short, both):
        sock.close()
