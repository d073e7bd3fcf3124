"""HTTP limits: oversized request bodies (ASGI middleware) and slow request heads (uvicorn)."""

from __future__ import annotations

import asyncio
import json
from functools import cache

from fastapi import HTTPException
from uvicorn.protocols.http.h11_impl import H11Protocol


def _detail(max_bytes: int) -> list[dict[str, object]]:
    return [{"loc": ["body"], "type": "value_error",
             "msg": f"request body larger than {max_bytes} bytes"}]


class BodyTooLarge(HTTPException):
    """Raised while a streamed (chunked) body is read; rendered as 413 like a declared one."""

    def __init__(self, max_bytes: int) -> None:
        super().__init__(status_code=413, detail=_detail(max_bytes))


class BodySizeLimit:
    """413 for bodies above ``max_bytes``, declared (Content-Length) or streamed (chunked)."""

    def __init__(self, app, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        for name, value in scope.get("headers", ()):
            if name == b"content-length" and value.isdigit() and int(value) > self.max_bytes:
                body = json.dumps({"detail": _detail(self.max_bytes)}).encode()
                await send({"type": "http.response.start", "status": 413, "headers": [
                    (b"content-type", b"application/json"),
                    (b"content-length", str(len(body)).encode()),
                    (b"connection", b"close"),
                ]})
                await send({"type": "http.response.body", "body": body})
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

        await self.app(scope, limited_receive, send)


@cache
def _head_timeout() -> float:
    from gpdmp.service.config import Settings

    return Settings().timeout_request_head_s


class HeadTimeoutH11Protocol(H11Protocol):
    """uvicorn's h11 protocol, closing connections that do not send a request head in time.

    uvicorn's keep-alive timeout is cancelled by any received byte, so a client trickling a
    header one byte at a time (slowloris), or one that connects and sends nothing, held its
    connection forever. Here a timer of ``GPDMP_TIMEOUT_REQUEST_HEAD_S`` seconds runs from the
    opening of the connection and from each response until the next request head is complete.
    (The setting is read from the environment, as uvicorn's worker processes do, because uvicorn
    hands a protocol class nothing but its own config.)
    """

    _head_timer: asyncio.TimerHandle | None = None

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.head_timeout = _head_timeout()

    def _arm(self) -> None:
        self._disarm()
        self._head_timer = self.loop.call_later(self.head_timeout, self._head_timed_out)

    def _disarm(self) -> None:
        if self._head_timer is not None:
            self._head_timer.cancel()
            self._head_timer = None

    def _head_timed_out(self) -> None:
        self._head_timer = None
        if self.cycle is None or self.cycle.response_complete:  # no request in progress
            self.timeout_keep_alive_handler()

    def _run(self, handler, *args) -> None:
        cycle = self.cycle
        handler(*args)
        if self.cycle is not cycle:  # a request head arrived: it runs without the timer
            self._disarm()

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
        super().connection_lost(exc)
