"""``gpdmp-service serve`` and ``migrate`` on a database that cannot be served: one line with
the fix and exit 2, before uvicorn starts (no traceback)."""

from __future__ import annotations

import sqlite3

import pytest

from gpdmp.service.cli import DatabaseNotReady, check_database, main
from gpdmp.service.config import Settings

NOWHERE = "postgresql+psycopg://postgres@127.0.0.1:9/test"  # the discard port


@pytest.mark.parametrize("command", ["serve", "migrate"])
def test_an_unreachable_database_is_one_line_with_the_fix(command, monkeypatch, capsys):
    monkeypatch.setenv("GPDMP_DATABASE_URL", NOWHERE)
    assert main([command, "--port", "8999"] if command == "serve" else [command]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"gpdmp-service: cannot reach the database at {NOWHERE}: ")
    assert "GPDMP_DATABASE_URL" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_an_unmigrated_database_says_run_migrate(tmp_path):
    path = tmp_path / "empty.sqlite3"
    sqlite3.connect(path).close()
    with pytest.raises(DatabaseNotReady, match=r"revision none, .* run `gpdmp-service migrate`"):
        check_database(Settings(database_url=f"sqlite:///{path}"))


def test_a_data_directory_that_cannot_be_made_is_one_line(monkeypatch, tmp_path, capsys):
    (tmp_path / "file").write_text("")
    monkeypatch.delenv("GPDMP_DATABASE_URL", raising=False)
    monkeypatch.setenv("GPDMP_DATA_DIR", str(tmp_path / "file" / "data"))
    assert main(["serve", "--port", "8999"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("gpdmp-service: cannot create the database ") and "GPDMP_DATA_DIR" in err
    assert len(err.strip().splitlines()) == 1
