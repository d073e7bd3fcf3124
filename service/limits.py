"""ASGI middleware refusing oversized request bodies before they are parsed or stored."""

from __future__ import annotations

import json

from fastapi import HTTPException


def _detail(max_bytes: int) -> list[dict[str, object]]:
    return [{"loc": ["body"], "type": "value_error",
             "msg": f"request body larger than {max_bytes} bytes"}]


class BodyTooLarge(HTTPException):
    """Raised while a streamed (chunked) body is read; FastAPI renders it as a 422."""

    def __init__(self, max_bytes: int) -> None:
        super().__init__(status_code=422, detail=_detail(max_bytes))


class BodySizeLimit:
    """422 for bodies above ``max_bytes``, declared (Content-Length) or streamed (chunked)."""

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
                await send({"type": "http.response.start", "status": 422, "headers": [
                    (b"content-type", b"application/json"),
                    (b"content-length", str(len(body)).encode()),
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
