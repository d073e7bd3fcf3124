"""Bearer-token access control: every request but /health and the docs when a token is set.

An ASGI middleware rather than a route dependency: FastAPI reads and parses a request's body
before it runs the dependencies, so an unauthenticated malformed or oversized body would get a
422 instead of the 401 (measured before this was a middleware).
"""

from __future__ import annotations

import json
import secrets
from collections.abc import Iterable

DETAIL = "missing or wrong bearer token (Authorization: Bearer <GPDMP_API_TOKEN>)"
_BODY = json.dumps({"detail": DETAIL}).encode()


class BearerToken:
    """401 unless ``Authorization: Bearer <token>``, except on ``open_paths``."""

    def __init__(self, app, token: str, open_paths: Iterable[str]) -> None:
        self.app = app
        self.token = token.encode()
        self.open_paths = frozenset(open_paths)

    def _authorised(self, headers: Iterable[tuple[bytes, bytes]]) -> bool:
        for name, value in headers:
            if name == b"authorization":
                scheme, _, given = value.partition(b" ")
                return scheme.lower() == b"bearer" and secrets.compare_digest(given, self.token)
        return False

    async def __call__(self, scope, receive, send) -> None:
        if (scope["type"] != "http" or scope["path"] in self.open_paths
                or self._authorised(scope.get("headers", ()))):
            await self.app(scope, receive, send)
            return
        await send({"type": "http.response.start", "status": 401, "headers": [
            (b"content-type", b"application/json"),
            (b"content-length", str(len(_BODY)).encode()),
            (b"www-authenticate", b"Bearer"),
        ]})
        await send({"type": "http.response.body", "body": _BODY})
