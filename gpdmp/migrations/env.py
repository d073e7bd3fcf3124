"""Alembic environment of the service: one database URL, batch mode on SQLite."""

from __future__ import annotations

from alembic import context
from sqlalchemy import Connection, text

from gpdmp.service.db import WRITE_OPTION, is_sqlite, make_engine
from gpdmp.service.tables import Base

config = context.config
target_metadata = Base.metadata


def _database_url() -> str:
    url = config.get_main_option("sqlalchemy.url")
    if url:
        return url
    from gpdmp.service.config import Settings

    return Settings().resolved_database_url


def _run(connection: Connection) -> None:
    context.configure(
        connection=connection,
        target_metadata=target_metadata,
        # SQLite cannot ALTER most things in place: batch mode copies the table.
        render_as_batch=connection.dialect.name == "sqlite",
        compare_type=True,
    )
    with context.begin_transaction():
        if connection.dialect.name == "postgresql":
            # Two `migrate` runs at once: the second waits here, then finds the schema at head.
            connection.execute(text("SELECT pg_advisory_xact_lock(hashtext('gpdmp-migrations'))"))
        context.run_migrations()


def run_migrations_offline() -> None:
    url = _database_url()
    context.configure(
        url=url,
        target_metadata=target_metadata,
        literal_binds=True,
        render_as_batch=is_sqlite(url),
    )
    with context.begin_transaction():
        context.run_migrations()


def run_migrations_online() -> None:
    connection = config.attributes.get("connection")
    if connection is not None:
        _run(connection)
        return
    engine = make_engine(_database_url())
    try:
        # SQLite: BEGIN IMMEDIATE, so concurrent `migrate` runs queue instead of failing.
        with engine.execution_options(**{WRITE_OPTION: True}).connect() as connection:
            sqlite = connection.dialect.name == "sqlite"
            if sqlite:
                _sqlite_foreign_keys(connection, on=False)
            _run(connection)
            if sqlite:
                _check_foreign_keys(connection)
            connection.commit()
            if sqlite:
                _sqlite_foreign_keys(connection, on=True)
    finally:
        engine.dispose()


def _sqlite_foreign_keys(connection: Connection, *, on: bool) -> None:
    """Switch SQLite's foreign-key enforcement, outside any transaction (inside one the pragma
    is a no-op, so it goes straight to the driver, before SQLAlchemy begins).

    Batch mode rebuilds a table by copy, drop and rename; with enforcement on, dropping a table
    that other rows reference fails (a populated database could not be migrated). SQLite's own
    procedure for such changes: enforcement off, change, ``PRAGMA foreign_key_check``, commit.
    """
    assert not connection.in_transaction()
    connection.connection.driver_connection.execute(  # type: ignore[union-attr]
        f"PRAGMA foreign_keys={'ON' if on else 'OFF'}")


def _check_foreign_keys(connection: Connection) -> None:
    broken = connection.exec_driver_sql("PRAGMA foreign_key_check").all()
    if broken:
        raise RuntimeError(f"migration left rows with dangling foreign keys: {broken[:10]}")


if context.is_offline_mode():
    run_migrations_offline()
else:
    run_migrations_online()
