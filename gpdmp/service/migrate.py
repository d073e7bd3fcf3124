"""Run the Alembic migrations in migrations/ from any working directory."""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from alembic import command
from alembic.config import Config

# Package data (gpdmp.migrations), so a wheel installed anywhere migrates the same way.
MIGRATIONS_DIR = Path(str(files("gpdmp.migrations")))


def alembic_config(database_url: str) -> Config:
    """Alembic configuration without an ini file: script location is found from this module."""
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS_DIR))
    # ConfigParser interpolation would eat a '%' in URL-encoded options (e.g. search_path).
    config.set_main_option("sqlalchemy.url", database_url.replace("%", "%%"))
    return config


def upgrade(database_url: str, revision: str = "head") -> None:
    command.upgrade(alembic_config(database_url), revision)


def downgrade(database_url: str, revision: str = "base") -> None:
    command.downgrade(alembic_config(database_url), revision)


def current_revision(engine) -> str | None:
    from alembic.migration import MigrationContext

    with engine.connect() as connection:
        return MigrationContext.configure(connection).get_current_revision()


def head_revision() -> str | None:
    from alembic.script import ScriptDirectory

    return ScriptDirectory.from_config(alembic_config("sqlite://")).get_current_head()


def check_schema(engine) -> None:
    """Refuse to serve on a database that is not migrated to head (RuntimeError says what to do)."""
    current, head = current_revision(engine), head_revision()
    if current != head:
        raise RuntimeError(
            f"database schema is at revision {current or 'none'}, the service needs {head}: "
            "run `gpdmp-service migrate` first"
        )
