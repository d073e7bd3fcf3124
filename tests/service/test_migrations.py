"""Alembic: upgrade from empty, downgrade, models and migrations agree, CLI from any cwd."""

from __future__ import annotations

import datetime as dt
import json
import os
import subprocess
import sys

import numpy as np
import pytest
import sqlalchemy as sa
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext

from gpdmp.service.app import create_app
from gpdmp.service.config import Settings
from gpdmp.service.db import make_engine
from gpdmp.service.migrate import current_revision, downgrade, head_revision, upgrade
from gpdmp.service.skills import bundled_definitions
from gpdmp.service.tables import Base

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


@pytest.mark.slow  # two service processes
def test_migrate_command_from_any_cwd_creates_default_skill(tmp_path):
    data = tmp_path / "data"
    env = {**os.environ, "GPDMP_DATA_DIR": str(data)}
    env.pop("GPDMP_DATABASE_URL", None)
    for _ in range(2):  # a second run is a no-op
        result = subprocess.run([sys.executable, "-m", "gpdmp.service", "migrate"], cwd=tmp_path,
                                env=env, capture_output=True, text=True, timeout=120)
        assert result.returncode == 0, result.stderr
    assert "created skills" not in result.stdout  # the second run created none
    engine = make_engine(f"sqlite:///{data / 'gpdmp.sqlite3'}")
    try:
        with engine.connect() as connection:
            names = connection.execute(sa.text("SELECT name FROM skills")).scalars().all()
            journal = connection.execute(sa.text("PRAGMA journal_mode")).scalar()
            foreign_keys = connection.execute(sa.text("PRAGMA foreign_keys")).scalar()
        assert sorted(names) == ["ball-in-cup", "throw"]
        assert journal == "wal" and foreign_keys == 1
    finally:
        engine.dispose()


def test_service_refuses_an_unmigrated_database(database_url, test_client_class):
    with pytest.raises(RuntimeError, match="gpdmp-service migrate"):
        with test_client_class(create_app(Settings(database_url=database_url))):
            pass


def _the_rows(engine) -> list[sa.RowMapping]:
    """The one skill, model version and job row, as the schema in the database has them."""
    tables = sa.MetaData()
    tables.reflect(engine)
    with engine.connect() as connection:
        return [connection.execute(sa.select(tables.tables[name])).mappings().one()
                for name in ("skills", "model_versions", "jobs")]


def test_names_migration_renames_columns_and_parameter_keys(database_url):
    """0005: a database filled at 0004 keeps its data under the new names, and back again."""
    engine = make_engine(database_url)
    now = dt.datetime(2026, 12, 14, tzinfo=dt.UTC)
    parameter = {"name": "length", "unit": "m", "size": 1, "valid": [0.3, 0.45],
                 "range": [0.2, 0.6]}
    selection = {"criterion": "modified_bic", "max_order": 4}
    result = {"criterion": "modified_bic", "table": {}, "noise_scale": {"y": 0.1}, "n_samples": 1}
    try:
        upgrade(database_url, "0004")
        old = sa.MetaData()
        old.reflect(engine)
        with engine.begin() as connection:
            connection.execute(old.tables["skills"].insert().values(
                id=1, name="s", description="", task=[parameter], dmp={"dims": ["y"]},
                selection=selection, max_abs_weight=1e6, current_version=1, created_at=now))
            connection.execute(old.tables["jobs"].insert().values(
                id=1, skill_id=1, task={"length": 0.4}, init="model", method="model", seed=0,
                max_rollouts=10, status="queued", attempts=0, max_attempts=3, model_version=1,
                created_at=now, updated_at=now))
            connection.execute(old.tables["primitives"].insert().values(
                id=1, skill_id=1, task={"length": 0.4}, weights={"y": [0.0]}, source="learned",
                job_id=1, created_at=now))
            connection.execute(old.tables["model_versions"].insert().values(
                id=1, skill_id=1, version=1, cause="insert", primitive_id=1, primitive_ids=[1],
                n_primitives=1, orders={"y": 0}, model=None, fit=result, settings=selection,
                created_at=now))
        upgrade(database_url)
        with engine.connect() as connection:
            context = MigrationContext.configure(connection, opts={"compare_type": True})
            assert compare_metadata(context, Base.metadata) == []
        skill, version, job = _the_rows(engine)
        assert "task" not in skill and skill["parameters"] == [
            {"name": "length", "unit": "m", "size": 1, "nominal": [0.3, 0.45],
             "limits": [0.2, 0.6]}]
        assert skill["selection"] == selection
        assert "fit" not in version and "settings" not in version
        assert version["selection_result"] == result and version["selection"] == selection
        assert "model_version" not in job and job["version"] == 1

        downgrade(database_url, "0004")
        skill, version, job = _the_rows(engine)
        assert skill["task"] == [parameter]
        assert version["fit"] == result and version["settings"] == selection
        assert job["model_version"] == 1
        assert current_revision(engine) == "0004"
    finally:
        engine.dispose()


def test_a_populated_database_from_the_first_revision_upgrades_to_head(database_url):
    """Every migration on data, not only on an empty schema: 0002 rebuilds ``primitives`` (its
    ``job_id`` becomes a foreign key) while model versions reference it, which SQLite refused
    with enforcement on (FOREIGN KEY constraint failed on DROP TABLE)."""
    engine = make_engine(database_url)
    now = dt.datetime(2026, 12, 14, tzinfo=dt.UTC)
    try:
        upgrade(database_url, "0001")
        old = sa.MetaData()
        old.reflect(engine)
        with engine.begin() as connection:
            connection.execute(old.tables["skills"].insert().values(
                id=1, name="s", description="", task=[{"name": "length", "valid": [0.3, 0.45]}],
                dmp={"dims": ["y"]}, selection={}, current_version=1, created_at=now))
            connection.execute(old.tables["primitives"].insert().values(
                id=1, skill_id=1, task={"length": 0.37}, weights={"y": [0.5]}, source="manual",
                job_id="run-7", created_at=now))
            connection.execute(old.tables["model_versions"].insert().values(
                id=1, skill_id=1, version=1, cause="insert", primitive_id=1, primitive_ids=[1],
                n_primitives=1, settings={}, created_at=now))
        upgrade(database_url)
        assert current_revision(engine) == head_revision()
        with engine.connect() as connection:
            primitive = connection.execute(sa.text(
                "SELECT job_id, client_ref FROM primitives")).one()
            parameters = connection.execute(sa.text("SELECT parameters FROM skills")).scalar()
            versions = connection.execute(sa.text("SELECT count(*) FROM model_versions")).scalar()
            if engine.dialect.name == "sqlite":  # enforcement is back on for the service
                assert connection.execute(sa.text("PRAGMA foreign_keys")).scalar() == 1
        assert tuple(primitive) == (None, "run-7") and versions == 1
        if isinstance(parameters, str):  # SQLite hands JSON text to a text() query
            parameters = json.loads(parameters)
        assert parameters == [{"name": "length", "nominal": [0.3, 0.45]}]
    finally:
        engine.dispose()


def _insert_job(connection, jobs: sa.Table, job_id: int, status: str, now: dt.datetime) -> None:
    connection.execute(jobs.insert().values(
        id=job_id, skill_id=1, task={"length": 0.4}, init="model", method="model", seed=0,
        max_rollouts=10, status=status, attempts=0, max_attempts=3, created_at=now,
        updated_at=now))


def test_job_status_check_keeps_the_data_and_refuses_a_bad_status(database_url,
                                                                   test_client_class):
    """0006: a database filled at 0005 (a job in every status, a model version whose selection
    result has the form before 0006) upgrades with its data; the database then refuses a status
    outside the queue's, and the old version is served in today's form (with every criterion's
    choice); downgraded, the constraint is gone and the data stays."""
    engine = make_engine(database_url)
    now = dt.datetime(2026, 12, 17, tzinfo=dt.UTC)
    statuses = ("queued", "running", "done", "failed", "dead", "cancelled")
    # The stored form before 0006: no "orders", no "choices" (both follow from the table).
    table = {"modified_bic": {"y": {"0": 5.0, "1": 2.0}}, "aic": {"y": {"0": 1.0, "1": 3.0}},
             "aicc": {"y": {"0": 1.5, "1": None}}}
    result = {"criterion": "modified_bic", "table": table, "noise_scale": {"y": 0.1},
              "n_samples": 3}
    try:
        upgrade(database_url, "0005")
        old = sa.MetaData()
        old.reflect(engine)
        with engine.begin() as connection:
            connection.execute(old.tables["skills"].insert().values(
                id=1, name="s", description="", dmp={
                    "dims": ["y"], "duration": 1.0, "start": [0.0], "goal": [1.0],
                    "n_kernels": 2}, parameters=[{"name": "length", "size": 1}],
                selection={"criterion": "modified_bic"}, max_abs_weight=1e6, current_version=1,
                created_at=now))
            for i, status in enumerate(statuses, 1):
                _insert_job(connection, old.tables["jobs"], i, status, now)
            connection.execute(old.tables["primitives"].insert().values(
                id=1, skill_id=1, task={"length": 0.4}, weights={"y": [0.0, 1.0]},
                source="manual", created_at=now))
            connection.execute(old.tables["model_versions"].insert().values(
                id=1, skill_id=1, version=1, cause="insert", primitive_id=1, primitive_ids=[1],
                n_primitives=1, orders={"y": 1}, model=None, selection_result=result,
                selection={"criterion": "modified_bic"}, task_bounds=[[0.4, 0.4]],
                created_at=now))
        upgrade(database_url)
        assert current_revision(engine) == head_revision()
        new = sa.MetaData()
        new.reflect(engine)
        with engine.connect() as connection:
            kept = connection.execute(sa.select(new.tables["jobs"].c.status)
                                      .order_by(new.tables["jobs"].c.id)).scalars().all()
        assert tuple(kept) == statuses
        with pytest.raises(sa.exc.IntegrityError), engine.begin() as connection:
            _insert_job(connection, new.tables["jobs"], 99, "lost", now)
        app = create_app(Settings(database_url=database_url))
        with test_client_class(app) as client:
            model = client.get("/model", params={"skill": "s"}).json()
        assert model["orders"] == {"y": 1} and model["criterion"] == "modified_bic"
        assert model["choices"] == {"modified_bic": {"y": 1}, "aic": {"y": 0}, "aicc": {"y": 0}}
        assert model["table"] == table and model["n_samples"] == 3

        downgrade(database_url, "0005")
        assert current_revision(engine) == "0005"
        with engine.begin() as connection:
            _insert_job(connection, old.tables["jobs"], 99, "lost", now)  # no constraint now
            count = connection.execute(sa.text("SELECT count(*) FROM jobs")).scalar()
        assert count == len(statuses) + 1
        # A database holding such a row is not migrated: nothing changes, the rows are named.
        with pytest.raises(RuntimeError, match=r"99 \('lost'\)"):
            upgrade(database_url)
        assert current_revision(engine) == "0005"
    finally:
        engine.dispose()


def _lists(engine) -> dict[tuple[int, int], list[int]]:
    """Per (skill, version) its stored primitive_ids (a schema at 0006 or before)."""
    with engine.connect() as connection:
        rows = connection.execute(sa.text(
            "SELECT skill_id, version, primitive_ids FROM model_versions")).all()
    return {(s, v): json.loads(ids) if isinstance(ids, str) else ids for s, v, ids in rows}


def _served(client, skill: str) -> tuple[list, dict[int, list[int]]]:
    """The skill's history (every summary) and per version the primitives it was fitted on."""
    history = client.get("/model/history", params={"skill": skill, "limit": 1000}).json()
    members = {v["version"]: client.get("/model", params={"skill": skill, "version": v["version"]}
                                        ).json()["primitive_ids"] for v in history["items"]}
    return history["items"], members


def test_version_changes_migration_keeps_memberships_history_and_replays(
        database_url, test_client_class, primitive_body):
    """0007 on a database filled through the API (inserts under an Idempotency-Key,
    retractions, two skills interleaved): downgraded to 0006 every version holds exactly the
    primitive ids it was fitted on; upgraded again, memberships, history and the stored replay
    are what they were, and the next insert refits on the right primitives."""
    upgrade(database_url)
    rng = np.random.default_rng(7)
    app = create_app(Settings(database_url=database_url))
    with test_client_class(app) as client:
        assert client.post("/skills", json=_SECOND_SKILL).status_code == 201
        keyed: tuple | None = None
        ids: list[int] = []
        for i, length in enumerate((0.31, 0.35, 0.39, 0.43, 0.47, 0.33)):
            headers = {"Idempotency-Key": f"key-{i}"}
            body = primitive_body(length, rng)
            answer = client.post("/primitives", json=body, headers=headers)
            assert answer.status_code == 201
            ids.append(answer.json()["primitive"]["id"])
            keyed = keyed or (body, headers, answer.json())
            second = {**primitive_body(length, rng), "skill": "second",
                      "task": {"width": length / 10}}
            assert client.post("/primitives", json=second).status_code == 201
            if i in (2, 4):  # retract the skill's second-newest primitive: a gap in the ids
                assert client.delete(f"/primitives/{ids[-2]}").status_code == 200
        before = {name: _served(client, name) for name in ("ball-in-cup", "second")}
    engine = make_engine(database_url)
    try:
        downgrade(database_url, "0006")
        assert current_revision(engine) == "0006"
        lists = _lists(engine)
        with engine.connect() as connection:
            skill_ids: dict[str, int] = dict(
                connection.execute(sa.text("SELECT name, id FROM skills")).all())
        assert lists == {(skill_ids[name], v): ids for name, (_, members) in before.items()
                         for v, ids in members.items()}
        assert sum(len(b) < v for (_, v), b in lists.items()) >= 4  # after the retractions
        upgrade(database_url)
        assert current_revision(engine) == head_revision()
        with test_client_class(create_app(Settings(database_url=database_url))) as client:
            assert {name: _served(client, name) for name in before} == before
            assert keyed is not None
            body, headers, answer = keyed
            replay = client.post("/primitives", json=body, headers=headers)
            assert replay.headers.get("idempotent-replayed") == "true"
            assert replay.json() == answer
            new = client.post("/primitives", json=primitive_body(0.45, rng)).json()
            fitted = client.get("/model").json()
        last = before["ball-in-cup"][1]
        assert fitted["primitive_ids"] == [*last[max(last)], new["primitive"]["id"]]
        assert fitted["primitive_ids"] == sorted(set(ids) - {ids[1], ids[3]}) + [
            new["primitive"]["id"]]
    finally:
        engine.dispose()


_SECOND_SKILL = {
    "name": "second",
    "parameters": [{"name": "width", "unit": "m", "limits": [0.0, 0.1]}],
    "dmp": {"dims": ["y", "z"], "duration": 2.4, "start": [0.0, 0.0], "goal": [0.09, 0.01],
            "n_kernels": 55},
}


def test_version_changes_migration_refuses_lists_the_changes_do_not_give(database_url):
    """0007 on versions written at 0006 by hand: upgraded and downgraded exactly; a version
    whose list is not what the changes before it give stops the upgrade, which names it and
    changes nothing."""
    engine = make_engine(database_url)
    now = dt.datetime(2026, 12, 17, tzinfo=dt.UTC)
    changes = [("insert", 1), ("insert", 2), ("insert", 3), ("retract", 2), ("insert", 4)]
    lists = [[1], [1, 2], [1, 2, 3], [1, 3], [1, 3, 4]]
    try:
        upgrade(database_url, "0006")
        old = sa.MetaData()
        old.reflect(engine)
        with engine.begin() as connection:
            connection.execute(old.tables["skills"].insert().values(
                id=1, name="s", description="", dmp={
                    "dims": ["y"], "duration": 1.0, "start": [0.0], "goal": [1.0],
                    "n_kernels": 2}, parameters=[{"name": "length", "limits": [0.2, 0.6]}],
                selection={"criterion": "modified_bic"}, max_abs_weight=1e6,
                current_version=len(changes), created_at=now))
            for i in range(1, 5):
                connection.execute(old.tables["primitives"].insert().values(
                    id=i, skill_id=1, task={"length": 0.3 + i / 100},
                    weights={"y": [float(i), 1.0]}, source="manual", created_at=now))
            for v, ((cause, pid), ids) in enumerate(zip(changes, lists, strict=True), 1):
                connection.execute(old.tables["model_versions"].insert().values(
                    id=v, skill_id=1, version=v, cause=cause, primitive_id=pid,
                    primitive_ids=ids, n_primitives=len(ids), selection={}, created_at=now))
        upgrade(database_url)
        with engine.connect() as connection:
            columns = {c["name"] for c in sa.inspect(connection).get_columns("model_versions")}
        assert "primitive_ids" not in columns
        downgrade(database_url, "0006")
        assert _lists(engine) == {(1, v): ids for v, ids in enumerate(lists, 1)}

        with engine.begin() as connection:  # version 4 as if the retraction had not happened
            connection.execute(old.tables["model_versions"].update()
                               .where(old.tables["model_versions"].c.version == 4)
                               .values(primitive_ids=[1, 2, 3]))
        with pytest.raises(RuntimeError, match="skill 1 version 4; nothing was changed"):
            upgrade(database_url)
        assert current_revision(engine) == "0006"
        assert _lists(engine)[(1, 4)] == [1, 2, 3]
    finally:
        engine.dispose()


def test_aliases_migration_gives_the_bundled_skills_their_limits(database_url, test_client_class):
    """0008 on a database at 0007: the bundled skills get the robot limits of their definitions
    (a skill of a bundled name with other DMP dims, and any other skill, none); jobs and
    aliases work; downgraded, the columns and the table are gone and the rest stays."""
    engine = make_engine(database_url)
    now = dt.datetime(2026, 12, 17, tzinfo=dt.UTC)
    try:
        upgrade(database_url, "0007")
        old = sa.MetaData()
        old.reflect(engine)
        bundled = {s.name: s for s in bundled_definitions()}
        with engine.begin() as connection:
            for i, (name, dims) in enumerate((("ball-in-cup", ["y", "z"]), ("throw", ["q"]),
                                              ("mine", ["y", "z"])), 1):
                dmp = bundled["ball-in-cup"].dmp.model_dump() | {
                    "dims": dims, "start": [0.0] * len(dims), "goal": [0.1] * len(dims)}
                connection.execute(old.tables["skills"].insert().values(
                    id=i, name=name, description="", dmp=dmp,
                    parameters=[p.model_dump(exclude_none=True)
                                for p in bundled["ball-in-cup"].parameters],
                    selection={"criterion": "modified_bic"}, max_abs_weight=1e6,
                    current_version=0, created_at=now))
        upgrade(database_url)
        app = create_app(Settings(database_url=database_url))
        with test_client_class(app) as client:
            safety = {s["name"]: s["safety"] for s in client.get("/skills").json()}
            assert safety["throw"] is None and safety["mine"] is None
            expected = bundled["ball-in-cup"].safety
            assert expected is not None
            assert safety["ball-in-cup"] == expected.model_dump(exclude={"description"})
            assert client.get("/skills/ball-in-cup/aliases").json() == []
        downgrade(database_url, "0007")
        columns = {c["name"] for c in sa.inspect(engine).get_columns("skills")}
        assert "safety" not in columns and "model_aliases" not in _tables(engine)
        assert "alias" not in {c["name"] for c in sa.inspect(engine).get_columns("jobs")}
        with engine.connect() as connection:
            assert connection.execute(sa.text("SELECT count(*) FROM skills")).scalar() == 3
    finally:
        engine.dispose()



def test_campaigns_migration_makes_old_jobs_learn_jobs_and_downgrades_only_without_validations(
        database_url):
    """0010 on a database with jobs from 0007: each is a learn job (server default) and keeps
    its data; the database refuses another kind; downgraded, the columns and tables are gone
    and the jobs stay, but not while a validation job exists (0007 cannot hold it)."""
    engine = make_engine(database_url)
    now = dt.datetime(2026, 12, 17, tzinfo=dt.UTC)
    try:
        upgrade(database_url, "0007")
        old = sa.MetaData()
        old.reflect(engine)
        with engine.begin() as connection:
            connection.execute(old.tables["skills"].insert().values(
                id=1, name="s", description="", dmp={}, parameters=[], selection={},
                max_abs_weight=1e6, current_version=0, created_at=now))
            _insert_job(connection, old.tables["jobs"], 1, "done", now)
        upgrade(database_url, "0010")
        new = sa.MetaData()
        new.reflect(engine)
        jobs = new.tables["jobs"]
        with engine.connect() as connection:
            assert connection.execute(sa.select(jobs.c.kind, jobs.c.params, jobs.c.status)
                                      ).all() == [("learn", None, "done")]
        with pytest.raises(sa.exc.IntegrityError), engine.begin() as connection:
            connection.execute(jobs.update().values(kind="sweep"))
        with engine.begin() as connection:
            _insert_job(connection, jobs, 2, "queued", now)
            connection.execute(jobs.update().where(jobs.c.id == 2).values(
                kind="validate", params={"version": 1}))
        with pytest.raises(RuntimeError, match="validation jobs exist"):
            downgrade(database_url, "0007")
        assert current_revision(engine) == "0010"
        assert {"campaigns", "campaign_steps"} <= _tables(engine)  # nothing changed
        assert "job_id" in {c["name"] for c in
                            sa.inspect(engine).get_columns("validity_evaluations")}
        with engine.begin() as connection:
            connection.execute(jobs.delete().where(jobs.c.id == 2))
        downgrade(database_url, "0007")
        assert {"campaigns", "campaign_steps"}.isdisjoint(_tables(engine))
        with engine.connect() as connection:
            assert connection.execute(sa.text("SELECT id, status FROM jobs")).all() == [
                (1, "done")]
        assert "kind" not in {c["name"] for c in sa.inspect(engine).get_columns("jobs")}
    finally:
        engine.dispose()
