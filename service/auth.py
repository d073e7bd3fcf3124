"""Bearer-token access control: every endpoint but /health when GPDMP_API_TOKEN is set."""

from __future__ import annotations

import secrets

from fastapi import HTTPException, Request


async def require_token(request: Request) -> None:
    # async: no I/O here, and a sync dependency would cost a thread-pool hop per request.
    token: str | None = request.app.state.settings.token
    if token is None:
        return
    scheme, _, given = request.headers.get("authorization", "").partition(" ")
    if scheme.lower() != "bearer" or not secrets.compare_digest(given.encode(), token.encode()):
        raise HTTPException(
            status_code=401,
            detail="missing or wrong bearer token (Authorization: Bearer <GPDMP_API_TOKEN>)",
            headers={"WWW-Authenticate": "Bearer"},
        )
