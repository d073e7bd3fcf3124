"""GET /health: liveness and database reachability (no token needed)."""

from __future__ import annotations

import anyio
from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse
from sqlalchemy import text
from sqlalchemy.exc import SQLAlchemyError

from gpdmp.service.auth import PUBLIC, needs
from gpdmp.service.db import read_session
from gpdmp.service.routes import RETRY_AFTER
from gpdmp.service.schemas import Health

router = APIRouter(tags=["health"])
PATH = "/health"  # the one endpoint a token never guards


# Threads of /health's own: under load the shared thread pool has a queue, and a liveness check
# waiting in it would report the queue, not the database. The connection pool keeps as many
# connections beyond the shared pool's threads (gpdmp.service.app), so the check rarely waits.
THREADS = 2


def _check(engine) -> JSONResponse:
    try:
        with read_session(engine) as session:
            session.execute(text("SELECT 1"))
    except SQLAlchemyError as exc:  # unreachable, locked, or no pool connection in time
        return JSONResponse(status_code=503, headers={"Retry-After": "1"}, content={
            "status": "error", "database": f"unreachable: {type(exc).__name__}"})
    return JSONResponse({"status": "ok", "database": "ok"})


@router.get(PATH, response_model=Health, operation_id="health", openapi_extra=needs(PUBLIC),
            responses={503: {"model": Health, "description": "the database is unreachable",
                             "headers": RETRY_AFTER}})
async def health(request: Request):
    # In a thread: a pool checkout must never block the event loop.
    return await anyio.to_thread.run_sync(_check, request.app.state.engine,
                                          limiter=request.app.state.health_limiter)
