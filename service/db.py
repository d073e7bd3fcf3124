"""Database engine and sessions: SQLite pragmas, IMMEDIATE write transactions, dependencies."""

from __future__ import annotations

from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Annotated, TypeVar

from fastapi import Depends, Request
from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

# Execution option that marks a connection as a writer; on SQLite it begins IMMEDIATE.
WRITE_OPTION = "gpdmp_write"
T = TypeVar("T")


def is_sqlite(engine_or_url: Engine | str) -> bool:
    url = engine_or_url.url if isinstance(engine_or_url, Engine) else make_url(engine_or_url)
    return url.get_backend_name() == "sqlite"


def make_engine(url: str, *, busy_timeout_ms: int = 10_000) -> Engine:
    """Create the engine; on SQLite every connection gets WAL, busy_timeout and foreign keys.

    SQLite write transactions must begin IMMEDIATE: a deferred transaction that reads and then
    upgrades to a write gets SQLITE_BUSY at once instead of waiting for busy_timeout (measured:
    1,113 of 1,200 concurrent read-then-write transactions failed that way; 0 with IMMEDIATE).
    pysqlite's own implicit BEGIN is switched off so that we can emit the right BEGIN ourselves.
    """
    if not is_sqlite(url):
        # connect_timeout bounds how long /health and /predict (which run on the event loop)
        # can stall when the server is unreachable.
        return create_engine(url, pool_pre_ping=True, pool_size=10, max_overflow=20,
                             connect_args={"connect_timeout": 5})

    database = make_url(url).database
    if database and database != ":memory:":
        Path(database).parent.mkdir(parents=True, exist_ok=True)
    engine = create_engine(
        url,
        # Threads of the ASGI thread pool share the pool; SQLite serialises writers itself.
        connect_args={"timeout": busy_timeout_ms / 1000, "check_same_thread": False},
        pool_size=20,
        max_overflow=20,
    )

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_connection, _record) -> None:
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute(f"PRAGMA busy_timeout={int(busy_timeout_ms)}")
        cursor.execute("PRAGMA foreign_keys=ON")
        # WAL + NORMAL stays consistent after a crash; only the last commits may be lost on power
        # loss, and no fsync per commit keeps insert latency low.
        cursor.execute("PRAGMA synchronous=NORMAL")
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
    # async generator: opening and closing a Session does no I/O until the first query (which
    # runs in the endpoint's worker thread); a sync generator would cost two thread-pool hops.
    with read_session(request.app.state.engine) as session:
        yield session


class Writer:
    """Runs one write transaction in a fresh write session, retrying on a lost race.

    A race shows up as an IntegrityError (two writers of the same idempotency key, or the unique
    (skill, version) pair if locking were ever bypassed): the retry re-reads and then sees the
    other writer's commit.
    """

    def __init__(self, engine: Engine, attempts: int = 3) -> None:
        self.engine = engine
        self.attempts = attempts

    def __call__(self, transaction: Callable[[Session], T]) -> T:
        for attempt in range(self.attempts):
            with write_session(self.engine) as session:
                try:
                    return transaction(session)
                except IntegrityError:
                    session.rollback()
                    if attempt == self.attempts - 1:
                        raise
        raise AssertionError("unreachable")


async def _get_writer(request: Request) -> Writer:
    return Writer(request.app.state.engine)


ReadSession = Annotated[Session, Depends(_get_read_session)]
WriteTransaction = Annotated[Writer, Depends(_get_writer)]
