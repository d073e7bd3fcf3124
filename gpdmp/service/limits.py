"""HTTP limits: oversized and ambiguous request bodies (ASGI middleware), slow request heads
and bodies, and /health beside uvicorn's concurrency limit (uvicorn's h11 protocol)."""

from __future__ import annotations

import asyncio
import collections
import contextlib
import json
import logging
import time
from functools import cache

import h11
from fastapi import HTTPException
from starlette.requests import ClientDisconnect
from uvicorn.protocols.http.h11_impl import H11Protocol

from gpdmp.logfmt import event

log = logging.getLogger("gpdmp.service")
HEALTH_PATH = "/health"  # gpdmp.service.routes.health.PATH (not imported: no app at this level)


def _detail(max_bytes: int) -> list[dict[str, object]]:
    return [{"loc": ["body"], "type": "value_error",
             "msg": f"request body larger than {max_bytes} bytes"}]


class BodyTooLarge(HTTPException):
    """Raised while a streamed (chunked) body is read; rendered as 413 like a declared one."""

    def __init__(self, max_bytes: int) -> None:
        super().__init__(status_code=413, detail=_detail(max_bytes))


def _answer(status: int, detail: object) -> tuple[dict, dict]:
    """The two ASGI messages of an error answer that closes the connection."""
    body = json.dumps({"detail": detail}).encode()
    return ({"type": "http.response.start", "status": status, "headers": [
        (b"content-type", b"application/json"),
        (b"content-length", str(len(body)).encode()),
        (b"connection", b"close"),
    ]}, {"type": "http.response.body", "body": body})


AMBIGUOUS_LENGTH = [{"loc": ["header", "transfer-encoding"], "type": "value_error",
                     "msg": "Content-Length and Transfer-Encoding together are refused: the "
                     "body's length is ambiguous (RFC 9112 6.1)"}]


class BodySizeLimit:
    """413 for bodies above ``max_bytes``, declared (Content-Length) or streamed (chunked);
    400 for a request with both Content-Length and Transfer-Encoding.

    h11 lets Transfer-Encoding win, so such a request whose body was sent as Content-Length
    bytes waited for chunks that never came (issue 19: no answer in 12-30 s); a proxy in front
    could also read it the other way (request smuggling). A client that leaves before its body
    is read (or whose body timed out, `BodyTimeoutH11Protocol`) ends the request quietly.
    """

    def __init__(self, app, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = dict(scope.get("headers", ()))  # lower-case names (ASGI)
        refusal = None
        if b"content-length" in headers and b"transfer-encoding" in headers:
            refusal = _answer(400, AMBIGUOUS_LENGTH)
        else:
            length = headers.get(b"content-length", b"")
            if length.isdigit() and int(length) > self.max_bytes:
                refusal = _answer(413, _detail(self.max_bytes))
        if refusal is not None:
            for message in refusal:
                await send(message)
            return
        seen = 0

        async def limited_receive():
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.max_bytes:
                    raise BodyTooLarge(self.max_bytes)
            return message

        started = False

        async def tracked_send(message) -> None:
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, limited_receive, tracked_send)
        except BodyTooLarge:  # the streamed body, read before the routes (`Admission`)
            if started:
                raise
            for message in _answer(413, _detail(self.max_bytes)):
                await send(message)
        except ClientDisconnect:  # nobody is left to answer; not an error of the service
            pass


@cache
def _timeouts() -> tuple[float, float]:
    from gpdmp.service.config import Settings

    settings = Settings()
    return settings.timeout_request_head_s, settings.timeout_request_body_s


class HeadTimeoutH11Protocol(H11Protocol):
    """uvicorn's h11 protocol, closing connections that do not send a request head or body in
    time, and never turning /health away for the concurrency limit.

    uvicorn's keep-alive timeout is cancelled by any received byte, so a client trickling a
    header one byte at a time (slowloris), or one that connects and sends nothing, held its
    connection forever. Here a timer of ``GPDMP_TIMEOUT_REQUEST_HEAD_S`` seconds runs from the
    opening of the connection and from each response until the next request head is complete.

    uvicorn never times out a body either: 300 clients sending one body byte every 3 s, or
    declaring a longer Content-Length than they send, held their connections (and requests)
    forever (issue 19). From the end of a head, a second timer of
    ``GPDMP_TIMEOUT_REQUEST_BODY_S`` seconds runs until the body is complete; when it fires the
    client gets 408 (unless the application has answered already) and the connection is
    closed. The endpoint reading the body sees a disconnect. So a whole request is received
    within head + body timeout.

    uvicorn answers 503 to any request while ``limit_concurrency`` connections are open, so
    enough idle sockets made /health fail too (999 of them, 54 of 54 probes); /health is
    exempt: it costs one of its own threads (gpdmp.service.routes.health) and no body.

    (The settings are read from the environment, as uvicorn's worker processes do, because
    uvicorn hands a protocol class nothing but its own config.)
    """

    _head_timer: asyncio.TimerHandle | None = None
    _body_timer: asyncio.TimerHandle | None = None
    _limit: int | None = None

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.head_timeout, self.body_timeout = _timeouts()

    # uvicorn reads this attribute once per request head, after setting self.scope.
    @property
    def limit_concurrency(self) -> int | None:
        scope = self.scope
        if scope is not None and scope.get("path") == HEALTH_PATH:
            return None
        return self._limit

    @limit_concurrency.setter
    def limit_concurrency(self, value: int | None) -> None:
        self._limit = value

    def _arm(self) -> None:
        self._disarm()
        self._head_timer = self.loop.call_later(self.head_timeout, self._head_timed_out)

    def _disarm(self) -> None:
        if self._head_timer is not None:
            self._head_timer.cancel()
            self._head_timer = None

    def _disarm_body(self) -> None:
        if self._body_timer is not None:
            self._body_timer.cancel()
            self._body_timer = None

    def _head_timed_out(self) -> None:
        self._head_timer = None
        if self.cycle is None or self.cycle.response_complete:  # no request in progress
            self.timeout_keep_alive_handler()

    def _body_timed_out(self) -> None:
        self._body_timer = None
        cycle = self.cycle
        if cycle is None or not cycle.more_body or self.transport.is_closing():
            return
        event(log, "request_body_timeout", logging.WARNING, method=cycle.scope["method"],
              path=cycle.scope["path"], timeout_s=self.body_timeout,
              answered=cycle.response_started)
        if not cycle.response_started:
            body = json.dumps({"detail": [{
                "loc": ["body"], "type": "timeout",
                "msg": f"request body not received within {self.body_timeout:g} s "
                       "(GPDMP_TIMEOUT_REQUEST_BODY_S)"}]}).encode()
            try:
                for part in (h11.Response(status_code=408, reason=b"Request Timeout", headers=[
                        (b"content-type", b"application/json"),
                        (b"content-length", str(len(body)).encode()),
                        (b"connection", b"close")]),
                        h11.Data(data=body), h11.EndOfMessage()):
                    self.transport.write(self.conn.send(part))
            except h11.LocalProtocolError:  # h11 refuses: just close
                pass
            # The application's own answer, if it ever comes, is dropped (uvicorn's cycle
            # sends nothing once disconnected).
            cycle.response_started = cycle.response_complete = True
        cycle.disconnected = True
        cycle.message_event.set()  # the endpoint's pending receive() returns a disconnect
        self.transport.close()

    def _run(self, handler, *args) -> None:
        cycle = self.cycle
        handler(*args)
        if self.cycle is not cycle:  # a request head arrived: it runs without the head timer
            self._disarm()
            self._disarm_body()
            if self.cycle is not None and self.cycle.more_body:
                self._body_timer = self.loop.call_later(self.body_timeout, self._body_timed_out)
        if self.cycle is not None and not self.cycle.more_body:
            self._disarm_body()

    def connection_made(self, transport) -> None:
        super().connection_made(transport)
        self._arm()

    def data_received(self, data: bytes) -> None:
        self._run(super().data_received, data)

    def on_response_complete(self) -> None:
        if self.transport.is_closing():
            super().on_response_complete()
            return
        self._arm()
        self._run(super().on_response_complete)

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm()
        self._disarm_body()
        super().connection_lost(exc)


# The key in an ASGI scope's ``state`` of the request's deadline (event-loop time, which is
# time.monotonic() on asyncio): the moment after which it waits for nothing any more.
DEADLINE = "gpdmp_deadline"


def remaining_s(state: dict) -> float | None:
    """Seconds a request may still wait (>= 0), or None when it has no deadline (no `Admission`
    in front, e.g. a test's app without it)."""
    deadline = state.get(DEADLINE)
    return None if deadline is None else max(0.0, deadline - time.monotonic())


OVERLOADED = "overloaded: no capacity within GPDMP_OVERLOAD_WAIT_S; retry"


READ_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


class Places:
    """At most ``capacity`` requests in the application, writes first, and while a write is in
    it at most ``reads_beside_writes`` reads: the admission queue of `Admission` (event loop
    only, so no lock).

    Why writes first: the service is one Python process, and under saturation its threads share
    the GIL about equally. SQLite serialises writers, so the writer holding the lock got a fifth
    of the CPU (an insert: 17 ms of CPU held the lock 97 ms, with 30 threads of reads beside it)
    while the inserts of a mix of one in ten needed a quarter: they queued on the lock and were
    shed (issue 19). Admitted first, and with the reads' threads drained while a write runs, a
    write gets the CPU it needs; reads go on beside it (``reads_beside_writes``), so a stream of
    writes cannot starve them. Both queues are FIFO. Measured side by side (200 clients, 15 s,
    two rounds each, the lock's hold instrumented): 2 reads beside writes held it p50 34 / 43 ms
    and shed no insert; without the limit (writes still first) 58 / 74 ms, 4 / 22 inserts shed.
    """

    def __init__(self, capacity: int, reads_beside_writes: int) -> None:
        self.capacity, self.reads_beside_writes = capacity, reads_beside_writes
        self.reads = self.writes = 0  # in the application
        self._waiting: dict[bool, collections.deque[asyncio.Future]] = {
            True: collections.deque(), False: collections.deque()}

    def _free(self, write: bool) -> bool:
        if self.reads + self.writes >= self.capacity:
            return False
        return write or self.writes == 0 or self.reads < self.reads_beside_writes

    def _take(self, write: bool) -> None:
        if write:
            self.writes += 1
        else:
            self.reads += 1

    async def acquire(self, write: bool, wait_s: float) -> None:
        """A place for a write (or a read) within ``wait_s``; TimeoutError when none came."""
        queue = self._waiting[write]
        ahead = queue or (not write and self._waiting[True])
        if not ahead and self._free(write):
            self._take(write)
            return
        granted = asyncio.get_running_loop().create_future()
        queue.append(granted)
        try:
            # asyncio's own timeout: anyio's cancel scope was 6 % of a loaded loop's samples.
            async with asyncio.timeout(wait_s):
                await granted
        except BaseException:
            if granted.done() and not granted.cancelled():
                self.release(write)  # granted as the wait ended: give it on
            else:
                granted.cancel()
                with contextlib.suppress(ValueError):
                    queue.remove(granted)
            raise

    def release(self, write: bool) -> None:
        if write:
            self.writes -= 1
        else:
            self.reads -= 1
        self._dispatch()

    def _dispatch(self) -> None:
        for write in (True, False):
            queue = self._waiting[write]
            while queue and self._free(write):
                granted = queue.popleft()
                if not granted.done():
                    self._take(write)
                    granted.set_result(None)


class Admission:
    """At most ``capacity`` requests in the application at once; the next wait at most
    ``wait_s`` for a place, then get 503 with ``Retry-After`` (overload sheds, never queues
    without bound). /health is never held here (it has a check of its own). Writes (every
    method but GET, HEAD, OPTIONS) are admitted first (`Places`).

    Under 200 clients requests had queued for threads and read sessions 11-14 s (issue 19). A
    request's body is received before it queues (bounded by the body timeout of
    `HeadTimeoutH11Protocol`), so slow bodies cannot hold the places; the capacity is the
    thread pool's size, so an admitted request hardly waits for a thread. The deadline
    (arrival + ``wait_s``) goes on in the scope's state: the read-session limit, the SQLite
    writer lock and a baseline's fit wait at most until it (gpdmp.service.db, .prediction), so
    no request waits more than ``wait_s`` in all, beside its own work.
    """

    def __init__(self, app, capacity: int, wait_s: float, reads_beside_writes: int = 2) -> None:
        self.app = app
        self.capacity, self.wait_s = capacity, wait_s
        self.places = Places(capacity, reads_beside_writes)

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http" or scope["path"] == HEALTH_PATH:
            await self.app(scope, receive, send)
            return
        # The body first (the protocol's timeout and BodySizeLimit bound it), then the queue.
        body, message = bytearray(), await receive()
        while message["type"] == "http.request":
            body += message.get("body", b"")
            if not message.get("more_body", False):
                break
            message = await receive()
        if message["type"] != "http.request":  # the client left (or its body timed out)
            return
        arrived = time.monotonic()
        scope.setdefault("state", {})[DEADLINE] = arrived + self.wait_s
        write = scope["method"] not in READ_METHODS
        try:
            await self.places.acquire(write, self.wait_s)
        except TimeoutError:
            event(log, "overloaded", logging.WARNING, method=scope["method"], path=scope["path"],
                  waited_s=self.wait_s)
            start, end = _answer(503, OVERLOADED)
            # The body was read whole: the connection stays usable for the retry.
            start["headers"] = [h for h in start["headers"] if h[0] != b"connection"]
            start["headers"].append((b"retry-after", b"1"))
            await send(start)
            await send(end)
            return
        replayed = False

        async def replay():
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": bytes(body), "more_body": False}
            return await receive()

        try:
            await self.app(scope, replay, send)
        finally:
            self.places.release(write)
