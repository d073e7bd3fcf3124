"""Fixtures of the service tests: databases (SQLite always, PostgreSQL when configured), clients."""

from __future__ import annotations

import functools
import os
import sqlite3
import uuid
import warnings
from collections.abc import Iterator
from contextlib import closing
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

from gpdmp import assets
from gpdmp.dmp import imitate
from gpdmp.worker.local import LocalService, free_port

PG_URL = os.environ.get("GPDMP_TEST_POSTGRES_URL")
PG_REQUIRED = os.environ.get("GPDMP_REQUIRE_POSTGRES") == "1"
BACKENDS = ["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)]


def _postgres_reachable() -> str | None:
    """None if the test server answers, else the reason."""
    assert PG_URL is not None  # asked only when it is set
    try:
        engine = create_engine(PG_URL)
        with engine.connect() as connection:
            connection.execute(text("SELECT 1"))
        engine.dispose()
        return None
    except Exception as exc:  # any driver error means "not usable"
        return f"{type(exc).__name__}: {exc}"


@pytest.fixture(scope="session")
def postgres_server() -> str:
    if not PG_URL:
        pytest.skip("PostgreSQL tests skipped: GPDMP_TEST_POSTGRES_URL is not set")
    reason = _postgres_reachable()
    if reason:
        if PG_REQUIRED:
            pytest.fail(f"GPDMP_REQUIRE_POSTGRES=1 but {PG_URL} is unreachable: {reason}")
        pytest.skip(f"PostgreSQL at {PG_URL} unreachable: {reason}")
    return PG_URL


@pytest.fixture(scope="session")
def sqlite_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("sqlite")


def _schema_url(base: str, schema: str) -> str:
    # Every connection of this URL (also in server subprocesses) works in its own schema.
    url = make_url(base).update_query_dict({"options": f"-csearch_path={schema}"})
    return url.render_as_string(hide_password=False)


@pytest.fixture(params=BACKENDS)
def database_url(request, tmp_path) -> Iterator[str]:
    """An empty database: a fresh SQLite file, or a fresh PostgreSQL schema dropped afterwards."""
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'gpdmp.sqlite3'}"
        return
    base = request.getfixturevalue("postgres_server")
    schema = f"gpdmp_test_{uuid.uuid4().hex[:12]}"
    admin = create_engine(base, isolation_level="AUTOCOMMIT")
    with admin.connect() as connection:
        connection.execute(text(f'CREATE SCHEMA "{schema}"'))
    try:
        yield _schema_url(base, schema)
    finally:
        with admin.connect() as connection:
            connection.execute(text(f'DROP SCHEMA "{schema}" CASCADE'))
        admin.dispose()


@pytest.fixture(scope="session")
def migrated_sqlite(tmp_path_factory) -> Path:
    """One SQLite file migrated to head by Alembic, copied for each test that wants a migrated
    database: migrating afresh cost 0.2-0.6 s per test on this machine, most of a service test's
    time. The migrations themselves run from an empty database in test_migrations.py."""
    from gpdmp.service.migrate import upgrade

    path = tmp_path_factory.mktemp("migrated") / "head.sqlite3"
    upgrade(f"sqlite:///{path}")
    return path


def copy_sqlite(source: Path, target: Path) -> None:
    """A consistent copy through SQLite's backup API (WAL content included), not a file copy."""
    with closing(sqlite3.connect(source)) as src, closing(sqlite3.connect(target)) as dst:
        src.backup(dst)


@pytest.fixture
def migrated_url(request, database_url) -> str:
    """``database_url`` migrated to head (SQLite: a copy of ``migrated_sqlite``)."""
    if database_url.startswith("sqlite:///"):
        copy_sqlite(request.getfixturevalue("migrated_sqlite"),
                    Path(database_url.removeprefix("sqlite:///")))
        return database_url
    from gpdmp.service.migrate import upgrade

    upgrade(database_url)
    return database_url


@pytest.fixture(scope="session")
def test_client_class():
    """starlette's TestClient (it warns about httpx at import; the warning is not ours to fix)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from fastapi.testclient import TestClient
    return TestClient


@pytest.fixture
def make_client(migrated_url, test_client_class):
    """Factory of in-process clients (lifespan run) on the migrated database."""
    from gpdmp.service.app import create_app
    from gpdmp.service.config import Settings

    clients = []

    def make(**settings):
        client = test_client_class(create_app(Settings(database_url=migrated_url, **settings)))
        client.__enter__()
        clients.append(client)
        return client

    yield make
    for client in clients:
        client.__exit__(None, None, None)


@pytest.fixture
def client(make_client):
    return make_client()


def weights_for(length: float, rng: np.random.Generator | None = None,
                n: int = 55) -> dict[str, list[float]]:
    """Synthetic ball-in-cup weights: y quadratic in the length, z constant, plus small noise."""
    s = np.linspace(0.0, 1.0, n)
    y = 40.0 * np.sin(np.pi * s) * (1.0 + 8.0 * (length - 0.37) ** 2 + 2.0 * (length - 0.37))
    z = 10.0 * np.cos(np.pi * s)
    if rng is not None:
        y = y + rng.normal(scale=0.01, size=n)
        z = z + rng.normal(scale=0.01, size=n)
    return {"y": y.tolist(), "z": z.tolist()}


@functools.cache
def _demonstration_weights() -> np.ndarray:
    data = np.loadtxt(assets.path("demonstration.csv"), delimiter=",", skiprows=1)
    return imitate(data[:, 0], data[:, 1:3], dims=("y", "z"), n_kernels=55, dt=0.002).weights


# Lengths of the deliberately unsafe database: its primitives are within ball-in-cup's robot
# limits, the trend they follow is not at 0.45 m (tests/worker/test_safety.py measures it).
UNSAFE_DATABASE = (0.30, 0.33, 0.37, 0.40)
UNSAFE_AT = 0.45


def steep_weights(length: float) -> dict[str, list[float]]:
    """The demonstration's weights scaled by 1 + 10 (l - 0.37): a swing that grows fast with
    the string length. Within ball-in-cup's limits at 0.30-0.40 m (peak speed 1.72 m/s at 0.40),
    above them at 0.45 (2.38 m/s > 2 m/s): a model fitted on UNSAFE_DATABASE extrapolates to an
    unsafe policy, as the paper's Fig. 7 warns."""
    w = _demonstration_weights() * (1.0 + 10.0 * (length - 0.37))
    return {"y": w[0].tolist(), "z": w[1].tolist()}


def primitive_body(length: float, rng=None, **extra) -> dict:
    return {"task": {"length": length}, "weights": weights_for(length, rng), "source": "learned",
            "reward": 0.9, "rollouts": 20, **extra}


def stored_state(client) -> tuple[int, int]:
    """(primitives stored, retracted ones included; the default skill's current model version)."""
    page = client.get("/primitives", params={"include_retracted": True, "limit": 500}).json()
    return len(page["items"]), client.get("/skills/ball-in-cup").json()["current_version"]


# ---- real servers -------------------------------------------------------------------------------

@pytest.fixture
def start_server(tmp_path):
    """``start_server(env)`` -> a started `LocalService` (``url``, ``port``, ``stop``, ``start``
    again on the same port, ``output``), logging into the test's tmp_path; closed at the end."""
    servers: list[LocalService] = []

    def start(env: dict[str, str], log_level: str = "warning") -> LocalService:
        port = free_port()
        server = LocalService(env, cwd=tmp_path, port=port, log_level=log_level,
                              log_path=tmp_path / f"server-{port}.log")
        servers.append(server)
        return server.start(timeout=30.0)

    yield start
    for server in servers:
        server.close()


@pytest.fixture(name="weights_for")
def _weights_for_fixture():
    return weights_for


@pytest.fixture(name="primitive_body")
def _primitive_body_fixture():
    return primitive_body


@pytest.fixture(name="stored_state")
def _stored_state_fixture():
    return stored_state


def _rss(x: np.ndarray, w: np.ndarray, order: int) -> float:
    """RSS of the least-squares polynomial fit of w [K, N] on normalised tasks x [K, P]."""
    from gpdmp.model import design_matrix

    phi = design_matrix(x, order)
    return float(np.sum((w - phi @ np.linalg.lstsq(phi, w, rcond=None)[0]) ** 2))


def check_refits(database_url: str, skill: str = "ball-in-cup") -> dict[str, float]:
    """Every model version of ``skill`` against the full refit on the primitives it was fitted on
    (read straight from the database): the same members count, task bounds exactly, the same
    chosen orders, and the criterion table and coefficients to float rounding; the stored
    statistics describe the current version. Returns the largest relative differences seen."""
    from sqlalchemy import select
    from sqlalchemy.orm import Session

    from gpdmp.model import Normalizer, PolynomialModel
    from gpdmp.selection import SelectionSettings, fit_global_model
    from gpdmp.service.db import make_engine
    from gpdmp.service.fitting import members
    from gpdmp.service.skills import SkillSpec
    from gpdmp.service.tables import ModelVersion, Primitive, Skill, SufficientStatsRow
    from gpdmp.stats import STATS_CRITERIA, SufficientStats

    engine = make_engine(database_url)
    worst = {"table": 0.0, "coef": 0.0}
    try:
        with Session(engine) as session:
            spec = SkillSpec.of(session.scalars(select(Skill).where(Skill.name == skill)).one())
            domain = spec.domain
            assert domain is not None
            rows = {p.id: p for p in session.scalars(
                select(Primitive).where(Primitive.skill_id == spec.id))}
            versions = session.scalars(select(ModelVersion).where(
                ModelVersion.skill_id == spec.id).order_by(ModelVersion.version)).all()
            for version in versions:
                ids = members(session, spec.id, version.version)
                assert version.n_primitives == len(ids), version.version
                if not ids:
                    assert version.model is None
                    continue
                tasks = np.array([spec.flatten(rows[i].task) for i in ids])
                weights = np.array([[rows[i].weights[d] for d in spec.dims] for i in ids])
                full_model, full = fit_global_model(
                    tasks, weights, SelectionSettings.from_dict(version.selection),
                    STATS_CRITERIA, domain=domain)
                assert version.orders == dict(zip(spec.dims, full.orders, strict=True))
                assert version.task_bounds == [[float(lo), float(hi)] for lo, hi in zip(
                    tasks.min(axis=0), tasks.max(axis=0), strict=True)]
                assert version.selection_result is not None and version.model is not None
                stored = version.selection_result["table"]
                expected = full.to_dict(spec.dims)["table"]
                assert set(stored) == set(expected) == set(STATS_CRITERIA)
                x = Normalizer.from_domain(domain)(tasks)
                for criterion, by_dim in expected.items():
                    for d, (dim, costs) in enumerate(by_dim.items()):
                        assert set(stored[criterion][dim]) == set(costs)
                        for order, cost in costs.items():
                            got = stored[criterion][dim][order]
                            assert (got is None) == (cost is None)
                            # A fit whose residual is rounding (it interpolates, or the weights
                            # are exactly polynomial) has a cost of rounding: not compared.
                            w = weights[:, d]
                            if cost is not None and _rss(x, w, int(order)) > 1e-12 * np.sum(w**2):
                                worst["table"] = max(worst["table"],
                                                     abs(got - cost) / max(abs(cost), 1.0))
                model = PolynomialModel.from_dict(version.model)
                for got, want in zip(model.coef_, full_model.coef_, strict=True):
                    worst["coef"] = max(worst["coef"],
                                        float(np.max(np.abs(got - want)) / np.max(np.abs(want))))
            current = versions[-1]
            row = session.get(SufficientStatsRow, spec.id)
            assert row is not None and row.version == current.version
            stats = SufficientStats.from_bytes(row.data)
            assert stats.n_samples == current.n_primitives
    finally:
        engine.dispose()
    # Float rounding: the statistics' costs within ~1e-12 of the full fit's (gpdmp.stats); the
    # coefficients carry the condition number of the design on top (measured: 4e-14, 3e-13).
    assert worst["table"] < 1e-12 and worst["coef"] < 1e-10, worst
    return worst


@pytest.fixture(name="check_refits")
def _check_refits_fixture():
    return check_refits
