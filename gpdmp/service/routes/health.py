"""GET /health: liveness and database reachability (no token needed)."""

from __future__ import annotations

import anyio
from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse
from sqlalchemy import text
from sqlalchemy.exc import SQLAlchemyError

from gpdmp.service.auth import PUBLIC, needs
from gpdmp.service.db import LoopConnection, read_session, sqlite_file
from gpdmp.service.routes import RETRY_AFTER
from gpdmp.service.schemas import Health

router = APIRouter(tags=["health"])
PATH = "/health"  # the one endpoint a token never guards
_OK = {"status": "ok", "database": "ok"}


# Threads of /health's own: under load the shared thread pool has a queue, and a liveness check
# waiting in it would report the queue, not the database. The connection pool keeps as many
# connections beyond the shared pool's threads (gpdmp.service.app), so the check rarely waits.
THREADS = 2


def _probe(app) -> LoopConnection | None:
    """The app's own connection to its engine's SQLite file (made again when the engine
    changes); None for PostgreSQL or an in-memory database."""
    engine = app.state.engine
    cached = getattr(app.state, "health_probe", None)
    if cached is not None and cached[0] is engine:
        return cached[1]
    database = sqlite_file(engine)
    probe = None if database is None else LoopConnection(database)
    app.state.health_probe = (engine, probe)
    return probe


def _check(engine) -> JSONResponse:
    try:
        with read_session(engine) as session:
            session.execute(text("SELECT 1"))
    except SQLAlchemyError as exc:  # unreachable, locked, or no pool connection in time
        return JSONResponse(status_code=503, headers={"Retry-After": "1"}, content={
            "status": "error", "database": f"unreachable: {type(exc).__name__}"})
    return JSONResponse(_OK)


@router.get(PATH, response_model=Health, operation_id="health", openapi_extra=needs(PUBLIC),
            responses={503: {"model": Health, "description": "the database is unreachable",
                             "headers": RETRY_AFTER}})
async def health(request: Request):
    # On SQLite a read of the schema (sqlite_master, the first page) on the event loop: under
    # 200 clients the thread-pool hop, each end waiting for the GIL behind the busy loop, put
    # /health's p99 near 250 ms (issue 19). Busy (a checkpoint truncating the log, recovery)
    # or unreadable: the thread path, which waits with the pool's busy timeout.
    probe = _probe(request.app)
    if probe is not None and probe.read("SELECT count(*) FROM sqlite_master") is not None:
        return JSONResponse(_OK)
    # In a thread: a pool checkout must never block the event loop.
    return await anyio.to_thread.run_sync(_check, request.app.state.engine,
                                          limiter=request.app.state.health_limiter)
