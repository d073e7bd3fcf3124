"""GET /health: liveness and database reachability (no token needed)."""

from __future__ import annotations

import contextlib
import sqlite3
from pathlib import Path

import anyio
from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse
from sqlalchemy import text
from sqlalchemy.exc import SQLAlchemyError

from gpdmp.service.auth import PUBLIC, needs
from gpdmp.service.db import is_sqlite, read_session
from gpdmp.service.routes import RETRY_AFTER
from gpdmp.service.schemas import Health

router = APIRouter(tags=["health"])
PATH = "/health"  # the one endpoint a token never guards
_OK = {"status": "ok", "database": "ok"}


# Threads of /health's own: under load the shared thread pool has a queue, and a liveness check
# waiting in it would report the queue, not the database. The connection pool keeps as many
# connections beyond the shared pool's threads (gpdmp.service.app), so the check rarely waits.
THREADS = 2


class SqliteProbe:
    """/health's own connection to a SQLite file, read on the event loop: one read transaction
    of the schema (``sqlite_master``, the database's first page) with busy timeout 0.

    In WAL mode a reader never waits for a writer, so the check costs microseconds and needs
    no thread: under 200 clients its thread-pool hop, each end waiting for the GIL behind the
    busy loop, put /health's p99 near 250 ms (issue 19). Where SQLite does answer busy (a
    checkpoint truncating the log, recovery), or the file cannot be read, the check goes to
    the thread path, which waits with the pool's busy timeout. A file on local disk only: a
    hung network file system would hold the event loop (SQLite on one is not supported).
    """

    def __init__(self, database: str) -> None:
        self.database = database
        self._connection: sqlite3.Connection | None = None

    def __call__(self) -> bool:
        """True if the schema was read; False: ask the thread path."""
        try:
            if self._connection is None:
                # Read-only: the check can never write. A URI, so percent-encoded.
                self._connection = sqlite3.connect(
                    Path(self.database).resolve().as_uri() + "?mode=ro", uri=True, timeout=0,
                    isolation_level=None, check_same_thread=False)
            self._connection.execute("SELECT count(*) FROM sqlite_master").fetchone()
            return True
        except sqlite3.Error:
            if self._connection is not None:
                with contextlib.suppress(sqlite3.Error):
                    self._connection.close()
            self._connection = None
            return False


def _probe(app) -> SqliteProbe | None:
    """The app's probe of its engine's file (made again when the engine changes); None for
    PostgreSQL or an in-memory database."""
    engine = app.state.engine
    cached = getattr(app.state, "health_probe", None)
    if cached is not None and cached[0] is engine:
        return cached[1]
    database = engine.url.database if is_sqlite(engine) else None
    probe = (None if not database or database == ":memory:" or database.startswith("file:")
             else SqliteProbe(database))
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
    probe = _probe(request.app)
    if probe is not None and probe():
        return JSONResponse(_OK)
    # In a thread: a pool checkout must never block the event loop.
    return await anyio.to_thread.run_sync(_check, request.app.state.engine,
                                          limiter=request.app.state.health_limiter)
