"""SQLite connection setup: pragmas on every connection, write sessions begin IMMEDIATE."""

from __future__ import annotations

import sqlite3
import threading

import pytest
from sqlalchemy import create_engine, text

from gpdmp.service.db import make_engine, read_session, write_session
from gpdmp.service.migrate import upgrade


@pytest.fixture
def sqlite_file(tmp_path):
    path = tmp_path / "db.sqlite3"
    upgrade(f"sqlite:///{path}")
    return path


def test_every_connection_gets_wal_busy_timeout_and_foreign_keys(sqlite_file):
    engine = make_engine(f"sqlite:///{sqlite_file}", busy_timeout_ms=1234)
    try:
        connections = [engine.connect() for _ in range(3)]  # three distinct pooled connections
        for connection in connections:
            assert connection.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
            assert connection.exec_driver_sql("PRAGMA busy_timeout").scalar() == 1234
            assert connection.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
        for connection in connections:
            connection.close()
    finally:
        engine.dispose()


def test_write_sessions_hold_the_write_lock_from_begin(sqlite_file):
    engine = make_engine(f"sqlite:///{sqlite_file}")
    other = sqlite3.connect(sqlite_file, timeout=0.05, isolation_level=None)
    try:
        with write_session(engine) as session:
            session.execute(text("SELECT 1"))  # a read, yet the transaction began IMMEDIATE
            with pytest.raises(sqlite3.OperationalError, match="locked"):
                other.execute("BEGIN IMMEDIATE")
            assert other.execute("SELECT count(*) FROM skills").fetchone() == (0,)  # WAL reads
        with read_session(engine) as session:
            session.execute(text("SELECT 1"))  # deferred: no write lock taken
            other.execute("BEGIN IMMEDIATE")
            other.execute("ROLLBACK")
    finally:
        other.close()
        engine.dispose()


def test_foreign_keys_are_enforced(sqlite_file):
    engine = make_engine(f"sqlite:///{sqlite_file}")
    try:
        with write_session(engine) as session, pytest.raises(Exception, match="FOREIGN KEY"):
            session.execute(text(
                "INSERT INTO primitives (skill_id, task, weights, source, created_at) "
                "VALUES (999, '{}', '{}', 'manual', '2026-01-01')"))
            session.commit()
    finally:
        engine.dispose()


def test_a_held_write_lock_gives_503_not_500(make_client, migrated_url, primitive_body):
    if not migrated_url.startswith("sqlite"):
        pytest.skip("SQLite lock timeout")
    client = make_client(sqlite_busy_timeout_ms=100)
    blocker = sqlite3.connect(migrated_url.removeprefix("sqlite:///"), isolation_level=None)
    try:
        blocker.execute("BEGIN IMMEDIATE")  # e.g. a long transaction of another process
        response = client.post("/primitives", json=primitive_body(0.37))
        assert response.status_code == 503
        assert response.headers["retry-after"] == "1"
        blocker.execute("ROLLBACK")
        assert client.post("/primitives", json=primitive_body(0.37)).status_code == 201
        assert client.get("/skills/ball-in-cup").json()["current_version"] == 1
    finally:
        blocker.close()


def test_postgres_writers_of_one_skill_queue_on_its_row_lock(make_client, migrated_url,
                                                             primitive_body, monkeypatch):
    if migrated_url.startswith("sqlite"):
        pytest.skip("PostgreSQL row lock (SQLite: BEGIN IMMEDIATE, tested above)")
    from gpdmp.service import repository

    fits: list[int] = []  # K of every refit (from the statistics: the default skill's path)
    refit_stats = repository.refit_stats

    def counted_refit(spec, stats, task_bounds):
        fits.append(stats.n_samples)
        return refit_stats(spec, stats, task_bounds)

    monkeypatch.setattr(repository, "refit_stats", counted_refit)
    client = make_client()
    other = create_engine(migrated_url)
    statuses: list[int] = []
    inserts = [threading.Thread(target=lambda x=x: statuses.append(
        client.post("/primitives", json=primitive_body(x)).status_code)) for x in (0.37, 0.40)]
    try:
        with other.connect() as blocker:
            blocker.execute(text("SELECT id FROM skills WHERE name = 'ball-in-cup' FOR UPDATE"))
            for thread in inserts:
                thread.start()
            inserts[0].join(timeout=1.0)
            assert all(t.is_alive() for t in inserts) and statuses == [] and fits == []
            blocker.rollback()
        for thread in inserts:
            thread.join(timeout=30)
        assert statuses == [201, 201]
        # Each version fitted once, on its predecessor's primitives + 1. Without the lock both
        # read version 0 and fit K = 1 (measured: [1, 1, 2]); the unique (skill, version) pair
        # then refuses one, which is retried: correct, but a wasted fit per collision.
        assert fits == [1, 2]
        assert client.get("/skills/ball-in-cup").json()["current_version"] == 2
    finally:
        for thread in inserts:
            if thread.is_alive():
                thread.join(timeout=30)
        other.dispose()
