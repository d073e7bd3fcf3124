"""Alembic: upgrade from empty, downgrade, models and migrations agree, CLI from any cwd."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
import sqlalchemy as sa
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from gpdmp.service.app import create_app
from gpdmp.service.config import Settings
from gpdmp.service.db import make_engine
from gpdmp.service.migrate import current_revision, downgrade, head_revision, upgrade
from gpdmp.service.models import Base

TABLES = {"skills", "primitives", "model_versions", "idempotency_keys"}


def _tables(engine) -> set[str]:
    return set(sa.inspect(engine).get_table_names())


def test_upgrade_downgrade_and_models_agree(database_url):
    engine = make_engine(database_url)
    try:
        assert not _tables(engine) & TABLES
        upgrade(database_url)
        assert TABLES <= _tables(engine)
        assert current_revision(engine) == head_revision()
        with engine.connect() as connection:
            context = MigrationContext.configure(connection, opts={"compare_type": True})
            assert compare_metadata(context, Base.metadata) == []
        downgrade(database_url, "base")
        assert not _tables(engine) & TABLES
        assert current_revision(engine) is None
        upgrade(database_url)  # and back again
        assert TABLES <= _tables(engine)
    finally:
        engine.dispose()


def test_migrate_command_from_any_cwd_creates_default_skill(tmp_path):
    data = tmp_path / "data"
    env = {**os.environ, "GPDMP_DATA_DIR": str(data)}
    env.pop("GPDMP_DATABASE_URL", None)
    for _ in range(2):  # a second run is a no-op
        result = subprocess.run([sys.executable, "-m", "gpdmp.service", "migrate"], cwd=tmp_path,
                                env=env, capture_output=True, text=True, timeout=120)
        assert result.returncode == 0, result.stderr
    assert "created skills ['ball-in-cup']" not in result.stdout
    engine = make_engine(f"sqlite:///{data / 'gpdmp.sqlite3'}")
    try:
        with engine.connect() as connection:
            names = connection.execute(sa.text("SELECT name FROM skills")).scalars().all()
            journal = connection.execute(sa.text("PRAGMA journal_mode")).scalar()
            foreign_keys = connection.execute(sa.text("PRAGMA foreign_keys")).scalar()
        assert names == ["ball-in-cup"]
        assert journal == "wal" and foreign_keys == 1
    finally:
        engine.dispose()


def test_service_refuses_an_unmigrated_database(database_url, test_client_class):
    with pytest.raises(RuntimeError, match="gpdmp-service migrate"):
        with test_client_class(create_app(Settings(database_url=database_url))):
            pass
