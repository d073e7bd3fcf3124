"""Database engine and sessions: SQLite pragmas, IMMEDIATE write transactions, dependencies."""

from __future__ import annotations

import contextlib
import json
import sqlite3
import threading
import time
import weakref
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

import anyio
import orjson
from fastapi import Depends, Request
from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from gpdmp.service.errors import Overloaded
from gpdmp.service.limits import DEADLINE, remaining_s

# Execution option that marks a connection as a writer; on SQLite it begins IMMEDIATE.
WRITE_OPTION = "gpdmp_write"
T = TypeVar("T")


def json_loads(text: str | bytes) -> Any:
    """A stored JSON value: orjson's parser (a page of 50 primitives' weights: 2.2 ms with
    json.loads), or json.loads for what only it reads: the NaN and Infinity that json.dumps
    writes (SQLAlchemy's serializer) and orjson refuses."""
    try:
        return orjson.loads(text)
    except orjson.JSONDecodeError:
        return json.loads(text)


def is_sqlite(engine_or_url: Engine | str) -> bool:
    url = engine_or_url.url if isinstance(engine_or_url, Engine) else make_url(engine_or_url)
    return url.get_backend_name() == "sqlite"


def sqlite_file(engine: Engine) -> str | None:
    """The SQLite database's file; None for PostgreSQL, an in-memory database or a URI."""
    database = engine.url.database if is_sqlite(engine) else None
    if not database or database == ":memory:" or database.startswith("file:"):
        return None
    return database


class LoopConnection:
    """A connection of its own to a SQLite file, for reads on the event loop: read-only (it
    can never write), busy timeout 0 (it never waits: a busy or unreadable database reads as
    None), opened at the first read and again after an error; ``opened`` counts the openings.

    In WAL mode a reader never waits for a writer, so such a read costs microseconds. A file on
    local disk only: a hung network file system would hold the event loop."""

    def __init__(self, database: str) -> None:
        self.database = database
        self.opened = 0
        self._connection: sqlite3.Connection | None = None

    def read(self, sql: str) -> tuple[Any, ...] | None:
        """The first row of ``sql``, or None when it could not be read now."""
        try:
            if self._connection is None:
                # A URI for mode=ro, so the path percent-encoded.
                self._connection = sqlite3.connect(
                    Path(self.database).resolve().as_uri() + "?mode=ro", uri=True, timeout=0,
                    isolation_level=None, check_same_thread=False)
                self.opened += 1
            return self._connection.execute(sql).fetchone()
        except sqlite3.Error:
            self.close()
            return None

    def close(self) -> None:
        if self._connection is not None:
            with contextlib.suppress(sqlite3.Error):
                self._connection.close()
            self._connection = None


SqliteSynchronous = Literal["FULL", "NORMAL"]


def make_engine(url: str, *, busy_timeout_ms: int = 10_000, max_connections: int = 40,
                pool_timeout_s: float = 10.0, sqlite_synchronous: SqliteSynchronous = "FULL",
                wal_limit_bytes: int = 64 * 2**20) -> Engine:
    """Create the engine; on SQLite every connection gets WAL, busy_timeout and foreign keys,
    and a journal_size_limit of ``wal_limit_bytes`` (see `checkpoint_wal`).

    The pool holds up to ``max_connections`` (the app sizes it to its thread pool, so a request
    in a worker thread normally finds one); a checkout that still waits ``pool_timeout_s``
    raises sqlalchemy.exc.TimeoutError, which the app answers with 503 (never a hang).

    SQLite write transactions must begin IMMEDIATE: a deferred transaction that reads and then
    upgrades to a write gets SQLITE_BUSY at once instead of waiting for busy_timeout (measured:
    1,113 of 1,200 concurrent read-then-write transactions failed that way; 0 with IMMEDIATE).
    pysqlite's own implicit BEGIN is switched off so that we can emit the right BEGIN ourselves.
    """
    # Every connection the pool may hand out is kept once opened (no overflow): an overflow
    # connection is closed on return, so under 32 concurrent requests most of them opened a
    # connection (and ran the pragmas below) per request. The number open is bounded by
    # max_connections either way; they are opened lazily.
    pool = {"pool_size": max_connections, "max_overflow": 0, "pool_timeout": pool_timeout_s,
            "json_deserializer": json_loads}
    if not is_sqlite(url):
        # connect_timeout bounds how long a worker thread waits for an unreachable server.
        return create_engine(url, pool_pre_ping=True, connect_args={"connect_timeout": 5},
                             **pool)

    database = make_url(url).database
    if database and database != ":memory:":
        Path(database).parent.mkdir(parents=True, exist_ok=True)
    engine = create_engine(
        url,
        # Threads of the ASGI thread pool share the pool; SQLite serialises writers itself.
        connect_args={"timeout": busy_timeout_ms / 1000, "check_same_thread": False},
        **pool,
    )

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_connection, _record) -> None:
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute(f"PRAGMA busy_timeout={int(busy_timeout_ms)}")
        cursor.execute("PRAGMA foreign_keys=ON")
        # FULL: every commit fsyncs the WAL, so an acknowledged write survives power loss.
        # NORMAL stays consistent after a crash but may lose the last commits on power loss
        # (its saving is measured in benchmarks/results/service.md).
        cursor.execute(f"PRAGMA synchronous={sqlite_synchronous}")
        # Without it the log keeps the largest size it ever reached (30.9 MB, issue 19).
        cursor.execute(f"PRAGMA journal_size_limit={int(wal_limit_bytes)}")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _on_begin(connection) -> None:
        mode = "IMMEDIATE" if connection.get_execution_options().get(WRITE_OPTION) else "DEFERRED"
        connection.exec_driver_sql(f"BEGIN {mode}")

    return engine


def read_session(engine: Engine) -> Session:
    return Session(engine, expire_on_commit=False)


def write_session(engine: Engine) -> Session:
    """A session whose transaction takes the write lock at BEGIN (SQLite: BEGIN IMMEDIATE).

    On PostgreSQL the caller additionally locks the skill row (SELECT ... FOR UPDATE).
    """
    return Session(engine.execution_options(**{WRITE_OPTION: True}), expire_on_commit=False)


async def _get_read_session(request: Request) -> AsyncIterator[Session]:
    """A read session for a sync endpoint (its queries run in the endpoint's worker thread).

    The session keeps its connection from the first query until this teardown, which FastAPI
    runs only after the response is serialised, in another thread-pool hop. So a session can
    hold a connection while it waits for a thread, while the threads wait for connections: with
    40 threads and 40 connections that froze the server (issue 8). Hence at most
    ``app.state.read_sessions`` sessions live at once (requests beyond wait here, on the event
    loop, without a thread), and the pool holds that many connections plus one per thread
    (gpdmp.service.app): a thread never waits for a connection. Closing (a rollback: I/O on
    PostgreSQL) runs in a thread that waits for no thread-pool token, except on SQLite, where it
    only ends a snapshot. A connection is never checked out on the event loop.
    """
    sessions = request.app.state.read_sessions
    # At most until the request's deadline (gpdmp.service.limits.Admission): overload sheds.
    wait = remaining_s(request.scope.get("state", {}))
    try:
        sessions.acquire_nowait()  # a free one is taken even once the deadline has passed
    except anyio.WouldBlock:
        try:
            with anyio.fail_after(wait):
                await sessions.acquire()
        except TimeoutError:
            raise Overloaded("no read session within GPDMP_OVERLOAD_WAIT_S") from None
    try:
        engine = request.app.state.engine
        session = read_session(engine)
        try:
            yield session
        finally:
            if is_sqlite(engine):
                # Ending a read transaction on SQLite only releases its snapshot: no I/O, no
                # wait, so here rather than in one more thread-pool hop per request.
                session.close()
            else:
                with anyio.CancelScope(shield=True):
                    await anyio.to_thread.run_sync(session.close,
                                                   limiter=anyio.CapacityLimiter(1))
    finally:
        sessions.release()


_SQLITE_WRITERS: weakref.WeakKeyDictionary[Engine, threading.Lock] = weakref.WeakKeyDictionary()
_LOCKS_LOCK = threading.Lock()


def _sqlite_writer_lock(engine: Engine) -> threading.Lock | contextlib.nullcontext:
    """On SQLite one lock per engine (process) that writers take before BEGIN IMMEDIATE.

    SQLite's busy handler polls with growing sleeps: 20 threads of one process waiting for the
    write lock that way held most of the thread pool and timed out (measured: 503s and 20 s
    latencies at 200 clients). Queued on a Python lock they wait without polling, and only
    other processes' writers meet busy_timeout. PostgreSQL queues writers on the skill's row.
    """
    if not is_sqlite(engine):
        return contextlib.nullcontext()
    with _LOCKS_LOCK:
        return _SQLITE_WRITERS.setdefault(engine, threading.Lock())


# How long a checkpoint waits for the readers of older snapshots (writers wait meanwhile).
CHECKPOINT_WAIT_MS = 1000


def wal_path(engine: Engine) -> Path | None:
    """The SQLite database's write-ahead log file; None for PostgreSQL or an in-memory one."""
    database = engine.url.database if is_sqlite(engine) else None
    return None if not database or database == ":memory:" else Path(database + "-wal")


def wal_bytes(engine: Engine) -> int:
    path = wal_path(engine)
    try:
        return 0 if path is None else path.stat().st_size
    except FileNotFoundError:
        return 0


def checkpoint_wal(engine: Engine) -> tuple[int, int, int]:
    """Copy the write-ahead log into the database and truncate it to zero bytes
    (``PRAGMA wal_checkpoint(TRUNCATE)``): (busy, frames in the log, frames checkpointed), busy
    1 when readers of older snapshots did not finish within CHECKPOINT_WAIT_MS (the log then
    stays as it was; try again later).

    SQLite's own checkpoints (every 1000 pages) are PASSIVE: they copy only the frames no
    reader still needs, and the log restarts from its beginning only once it is copied whole
    while no reader uses it. A read session holds its snapshot until its response is sent
    (gpdmp.service.db._get_read_session), so under steady load some reader always does and the
    log grew without bound (issue 19). TRUNCATE waits for those readers (new ones read the
    database file) and holds the write lock meanwhile: this process's writers queue on the
    writer lock as they do for each other.
    """
    if wal_path(engine) is None:  # PostgreSQL or in memory: no log file to bound
        return 0, 0, 0
    database = str(engine.url.database)
    with _sqlite_writer_lock(engine), contextlib.closing(sqlite3.connect(
            database, timeout=CHECKPOINT_WAIT_MS / 1000, isolation_level=None,
            check_same_thread=False)) as connection:
        # Its own connection: the wait above is not the pool's busy_timeout.
        busy, frames, done = connection.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchone()
    return int(busy), int(frames), int(done)


class Writer:
    """Runs one write transaction in a fresh write session, retrying on a lost race.

    A race shows up as an IntegrityError (two writers of the same idempotency key, or the unique
    (skill, version) pair if locking were ever bypassed): the retry re-reads and then sees the
    other writer's commit.
    """

    def __init__(self, engine: Engine, attempts: int = 3, deadline: float | None = None) -> None:
        self.engine = engine
        self.attempts = attempts
        self.deadline = deadline  # time.monotonic(): wait for the writer lock until then

    def __call__(self, transaction: Callable[[Session], T]) -> T:
        lock = _sqlite_writer_lock(self.engine)
        if isinstance(lock, contextlib.nullcontext) or self.deadline is None:
            with lock:
                return self._run(transaction)
        if not lock.acquire(timeout=max(0.0, self.deadline - time.monotonic())):
            raise Overloaded("the write lock was not free within GPDMP_OVERLOAD_WAIT_S")
        try:
            return self._run(transaction)
        finally:
            lock.release()

    def _run(self, transaction: Callable[[Session], T]) -> T:
        attempt = 1
        while True:
            with write_session(self.engine) as session:
                try:
                    return transaction(session)
                except IntegrityError:
                    session.rollback()
                    if attempt >= self.attempts:
                        raise
            attempt += 1


async def _get_writer(request: Request) -> Writer:
    return Writer(request.app.state.engine,
                  deadline=request.scope.get("state", {}).get(DEADLINE))


ReadSession = Annotated[Session, Depends(_get_read_session)]
WriteTransaction = Annotated[Writer, Depends(_get_writer)]
