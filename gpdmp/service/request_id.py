"""Request ids: every request gets one, every log line of it carries it, the response says it.

An ASGI middleware, added last so that it runs first: the 401 of the token check, the 413 of
the body limit, the 422s and a 500 all carry ``X-Request-ID`` and log it. A client's own id
(a worker's, to match its lines with ours) is kept when it is safe to log: at most
``MAX_LENGTH`` visible ASCII characters without quotes or backslashes, so it never needs quoting
in a log line nor can forge one. Anything else is replaced by a fresh id, not refused: a bad
correlation id is no reason to fail the request.
"""

from __future__ import annotations

import logging
import re
import uuid

from gpdmp.logfmt import REQUEST_ID, event

HEADER = b"x-request-id"
MAX_LENGTH = 128
_SAFE = re.compile(rb"[!#-\[\]-~]{1,%d}" % MAX_LENGTH)  # 0x21-0x7e without " and \
_BODY = b"Internal Server Error"

log = logging.getLogger(__name__)


def request_id(headers) -> str:
    """The client's ``X-Request-ID`` if it is safe to log, else a fresh uuid4 (hex)."""
    for name, given in headers:
        if name == HEADER:
            if _SAFE.fullmatch(given):
                return given.decode("ascii")
            break
    return uuid.uuid4().hex


class RequestId:
    """Sets :data:`gpdmp.logfmt.REQUEST_ID` for the request and answers it in the header."""

    def __init__(self, app) -> None:
        self.app = app

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        rid = request_id(scope.get("headers", ()))
        # The endpoints run in the thread pool: anyio copies this context into the thread, so
        # their lines carry the id too.
        token = REQUEST_ID.set(rid)
        header = (b"x-request-id", rid.encode("ascii"))
        started = False

        async def send_with_id(message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
                message = {**message, "headers": [
                    *(h for h in message.get("headers", ()) if h[0].lower() != HEADER),
                    header]}
            await send(message)

        try:
            await self.app(scope, receive, send_with_id)
        except Exception as exc:
            # Starlette's own 500 is sent outside every middleware, without the header: answer
            # here, then re-raise so that the server still logs the traceback.
            event(log, "error", logging.ERROR, status=500, method=scope.get("method"),
                  path=scope.get("path"), error=f"{type(exc).__name__}: {exc}")
            if not started:
                await send({"type": "http.response.start", "status": 500, "headers": [
                    (b"content-type", b"text/plain; charset=utf-8"),
                    (b"content-length", str(len(_BODY)).encode()), header]})
                await send({"type": "http.response.body", "body": _BODY})
            raise
        finally:
            REQUEST_ID.reset(token)
