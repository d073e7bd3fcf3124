"""Bearer tokens with scopes: every operation declares the scope it needs; an ASGI middleware
answers 401 (no, unknown or revoked token) or 403 (the token's scope does not grant it).

Scopes (docs/decisions/0005-scoped-tokens-as-sets.md): ``read`` (GETs), ``worker`` (the job
protocol: claim, heartbeat, complete, fail; validity evaluations), ``write`` (primitives, jobs
submitted and cancelled), ``admin`` (skills, retractions, tokens). A token's scope grants a set
(GRANTS): worker and write each include read, admin includes everything, and worker and write
are not comparable: a robot's token cannot insert or cancel, a user's cannot claim.

A route declares its scope once, in its decorator: ``openapi_extra=needs(WORKER)``; the OpenAPI
document carries it (``x-required-scope``), and the middleware enforces the document: the first
operation (in the document's order, the routes' order) whose path template and method match the
request gives the scope. An operation that declares none is admin-only here and fails the walk
test (tests/service/test_scopes.py).

An ASGI middleware rather than a route dependency: FastAPI reads and parses a request's body
before it runs the dependencies, so an unauthenticated malformed or oversized body would get a
422 instead of the 401 (measured before this was a middleware).

``GPDMP_API_TOKEN`` is the bootstrap token (scope admin, never stored); the others live in the
database, hashed (gpdmp.service.tokens). Without GPDMP_API_TOKEN the service is open as before.
"""

from __future__ import annotations

import hashlib
import json
import re
import secrets
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import anyio.to_thread
from starlette.routing import compile_path

from gpdmp.constants import SCOPES

READ, WORKER, WRITE, ADMIN = SCOPES  # in this order (gpdmp.constants.TokenScope)
PUBLIC = "public"  # declared by /health only: no token needed
GRANTS: dict[str, frozenset[str]] = {
    READ: frozenset({READ}),
    WORKER: frozenset({READ, WORKER}),
    WRITE: frozenset({READ, WRITE}),
    ADMIN: frozenset(SCOPES),
}
SCOPE_KEY = "x-required-scope"  # in each operation of the OpenAPI document
BOOTSTRAP_NAME = "GPDMP_API_TOKEN"  # the name the bootstrap token goes by (not a valid token name)
IDENTITY_KEY = "gpdmp.identity"  # where the middleware leaves the caller in the ASGI scope

# What gpdmp.service.tokens.new_token makes: the prefix and 32 random bytes in URL-safe base64.
TOKEN_FORMAT = re.compile(rb"gpdmp_[A-Za-z0-9_-]{43}")
DETAIL = "missing, unknown or revoked bearer token (Authorization: Bearer <token>)"


def digest(token: str | bytes) -> str:
    """SHA-256 of a token, hex (64 characters): what the database stores (gpdmp.service.tokens)."""
    return hashlib.sha256(token.encode() if isinstance(token, str) else token).hexdigest()


def needs(scope: str) -> dict[str, Any]:
    """A route's ``openapi_extra`` declaring the scope it needs: ``openapi_extra=needs(READ)``
    (merge it with other extras: ``{**needs(READ), "parameters": ...}``)."""
    if scope not in (*SCOPES, PUBLIC):
        raise ValueError(f"unknown scope {scope!r}: one of {[*SCOPES, PUBLIC]}")
    return {SCOPE_KEY: scope}


@dataclass(frozen=True)
class Identity:
    """Who made a request: a token's name (None when the service has no token) and scope."""

    name: str | None
    scope: str

    @property
    def grants(self) -> frozenset[str]:
        return GRANTS[self.scope]


OPEN = Identity(None, ADMIN)  # every caller of a service without GPDMP_API_TOKEN
BOOTSTRAP = Identity(BOOTSTRAP_NAME, ADMIN)


def caller(scope: Mapping[str, Any]) -> Identity:
    """The identity the middleware found for this request (OPEN without a token)."""
    return scope.get(IDENTITY_KEY, OPEN)


def operation_scopes(document: dict[str, Any]) -> list[tuple[Any, frozenset[str], dict]]:
    """Per path of an OpenAPI document (in its order): the path's regex (Starlette's, as the
    routes match), its methods, and method -> declared scope (None: none declared)."""
    table = []
    for path, methods in document.get("paths", {}).items():
        regex, _, _ = compile_path(path)
        scopes = {m.upper(): op.get(SCOPE_KEY) for m, op in methods.items()}
        table.append((regex, frozenset(scopes), scopes))
    return table


def _json(status: int, detail: str, extra: Iterable[tuple[bytes, bytes]] = ()):
    body = json.dumps({"detail": detail}).encode()
    start = {"type": "http.response.start", "status": status, "headers": [
        (b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
        *extra]}
    return start, {"type": "http.response.body", "body": body}


def refusal(identity: Identity, needed: str) -> str:
    """The 403's message: what the operation needs and what the token has."""
    return (f"this operation needs scope '{needed}'; token '{identity.name}' has scope "
            f"'{identity.scope}' (grants {', '.join(s for s in SCOPES if s in identity.grants)})")


Lookup = Callable[[Any, str], "Identity | None"]  # (engine, sha256 hex) -> identity, in a thread


class ScopedTokens:
    """401 unless a known, unrevoked ``Authorization: Bearer <token>``; 403 unless its scope
    grants the matching route's declared scope. ``open_paths`` (the docs, the dashboard's
    files) and PUBLIC routes pass without a token.

    Database tokens are looked up by their SHA-256 in a worker thread and the answer (also "no
    such token") is kept ``cache_seconds`` per process, so a revocation holds on every server
    within that time; at most ``cache_size`` answers are kept.
    """

    def __init__(self, app, *, fastapi_app, token: str, open_paths: Iterable[str],
                 lookup: Lookup, cache_seconds: float, cache_size: int = 4096) -> None:
        self.app = app
        self.fastapi_app = fastapi_app  # its routes, read when a request comes
        self.token = token.encode()
        self.open_paths = frozenset(open_paths)
        self.lookup = lookup
        self.cache_seconds = cache_seconds
        self.cache_size = cache_size
        self._cache: dict[str, tuple[float, Identity | None]] = {}
        self._operations: list[tuple[Any, frozenset[str], dict]] | None = None

    def _route_scope(self, scope) -> tuple[bool, str | None]:
        """(an operation matches, the scope it declares)."""
        if self._operations is None:  # the routes are all added by the first request
            self._operations = operation_scopes(self.fastapi_app.openapi())
        method = "GET" if scope["method"] == "HEAD" else scope["method"]
        for regex, methods, scopes in self._operations:
            if method in methods and regex.match(scope["path"]):
                return True, scopes[method]
        return False, None

    @staticmethod
    def _bearer(headers: Iterable[tuple[bytes, bytes]]) -> bytes | None:
        for name, value in headers:
            if name == b"authorization":
                scheme, _, given = value.partition(b" ")
                return given if scheme.lower() == b"bearer" and given else None
        return None

    async def _identity(self, scope, given: bytes) -> Identity | None:
        if secrets.compare_digest(given, self.token):
            return BOOTSTRAP
        if not TOKEN_FORMAT.fullmatch(given):  # no database lookup for what no token can be
            return None
        key = digest(given)
        now = time.monotonic()
        cached = self._cache.get(key)
        if cached is not None and cached[0] > now:
            return cached[1]
        identity = await anyio.to_thread.run_sync(
            self.lookup, scope["app"].state.engine, key)
        if len(self._cache) >= self.cache_size:
            self._cache.clear()  # simple and bounded: a burst of wrong tokens costs re-lookups
        self._cache[key] = (now + self.cache_seconds, identity)
        return identity

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http" or scope["path"] in self.open_paths:
            await self.app(scope, receive, send)
            return
        matched, needed = self._route_scope(scope)
        if needed == PUBLIC:
            await self.app(scope, receive, send)
            return
        given = self._bearer(scope.get("headers", ()))
        identity = None if given is None else await self._identity(scope, given)
        if identity is None:
            for message in _json(401, DETAIL, [(b"www-authenticate", b"Bearer")]):
                await send(message)
            return
        # An operation that declares no scope is admin-only (fail closed); no operation at all
        # (a 404 or 405 to come) needs any valid token.
        needed = (needed or ADMIN) if matched else READ
        if needed not in identity.grants:
            for message in _json(403, refusal(identity, needed)):
                await send(message)
            return
        scope[IDENTITY_KEY] = identity
        await self.app(scope, receive, send)


SCHEME = "bearer"  # the name of the security scheme in the OpenAPI document


def declare_security(app) -> None:
    """Put the bearer scheme in ``app``'s OpenAPI document (components.securitySchemes, so
    /docs shows "Authorize" and generated clients send the token) and the requirement on every
    operation but the PUBLIC ones, whose ``security`` is empty."""
    build = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is not None:
            return app.openapi_schema
        document = build()
        document.setdefault("components", {})["securitySchemes"] = {SCHEME: {
            "type": "http", "scheme": "bearer", "description": "GPDMP_API_TOKEN, or a token "
            "of `gpdmp-service token create`; each operation's x-required-scope says which "
            "scope it needs (read, worker, write, admin)"}}
        for methods in document["paths"].values():
            for operation in methods.values():
                public = operation.get(SCOPE_KEY) == PUBLIC
                operation["security"] = [] if public else [{SCHEME: []}]
        return document

    app.openapi = openapi
