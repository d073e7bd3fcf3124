"""Fixtures shared by every test directory (a real uvicorn serving the service in this process)
and the rules that mark the slow tests.

``make test-fast`` runs ``pytest -m "not slow and not db"``: the unit tests. A test is
``slow`` when it starts a process or a real server (a Python interpreter, uvicorn, a worker, pip,
pyright, Chromium), needs PostgreSQL, or learns long in MuJoCo (PoWER runs of 40 rollouts or
more); ``make test`` and CI run all. Most slow tests are marked here from where they live and the
fixtures they use, so a new test in those places needs no decorator; a test that starts a process
itself, or learns long, carries ``@pytest.mark.slow`` (``tests/test_markers.py`` checks the
first). A test is ``db`` when it is given a database (``database_url``, a real SQLite file or
PostgreSQL): in-process, but not a unit test; ``pytest -m "not slow"`` runs those too.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from pathlib import Path

import pytest

from gpdmp.worker.local import LOOPBACK, free_port, wait_healthy

TESTS = Path(__file__).resolve().parent
# Fixtures that start a real server (here or in a subprocess): their tests are `e2e`.
E2E_FIXTURES = frozenset({"live_server", "serve", "start_server"})
# Fixtures that give a test a database (a real SQLite file, or PostgreSQL): their tests are `db`.
DB_FIXTURES = frozenset({"database_url", "postgres_server"})
# Whole modules that are slow, path under tests/ -> markers beside `slow` (tests/browser/ is
# `browser` by its directory).
SLOW_MODULES: dict[str, tuple[str, ...]] = {
    "service/test_e2e.py": ("e2e",),            # the service and a worker as processes
    "service/test_jobs_e2e.py": ("e2e",),
    "service/test_plugin_e2e.py": ("e2e",),     # pip installs a plugin into a fresh venv
    "service/test_fuzz.py": ("e2e",),           # schemathesis against a real uvicorn
    "service/test_generated_client.py": ("e2e",),  # openapi-python-client, then the client
    "service/test_load.py": ("e2e",),
    "worker/test_main_job.py": ("e2e",),
    "test_layout.py": (),                       # basedpyright, an editable install
    "test_wheel.py": (),                        # builds the wheel, installs it in a fresh venv
}


@pytest.hookimpl(tryfirst=True)  # before `-m` deselects by marker
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        path = item.path.resolve()
        module = path.relative_to(TESTS).as_posix() if path.is_relative_to(TESTS) else ""
        for name in SLOW_MODULES.get(module, ()):
            item.add_marker(name)
        if module.startswith("browser/"):
            item.add_marker("browser")
        fixtures = set(getattr(item, "fixturenames", ()))
        if fixtures & E2E_FIXTURES:
            item.add_marker("e2e")
        if "postgres_server" in fixtures:
            item.add_marker("postgres")
        if fixtures & DB_FIXTURES:
            item.add_marker("db")
        if module in SLOW_MODULES or any(item.get_closest_marker(name)
                                         for name in ("e2e", "browser", "postgres")):
            item.add_marker("slow")


# What the database tests did, for the one summary line: backend -> outcomes (passed, failed,
# skipped), and the first skip reason of the PostgreSQL tests.
_BACKEND_RUNS: dict[str, dict[str, int]] = {"sqlite": {}, "postgresql": {}}
_POSTGRES_SKIP: list[str] = []


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    """Count each database test once per outcome: its call, or the setup that skipped it."""
    if "db" not in report.keywords or not (report.when == "call" or report.skipped):
        return
    backend = "postgresql" if "postgres" in report.keywords else "sqlite"
    counts = _BACKEND_RUNS[backend]
    counts[report.outcome] = counts.get(report.outcome, 0) + 1
    if backend == "postgresql" and report.skipped and not _POSTGRES_SKIP:
        longrepr = report.longrepr
        reason = longrepr[2] if isinstance(longrepr, tuple) else str(longrepr)
        _POSTGRES_SKIP.append(reason.removeprefix("Skipped: ").strip().partition("\n")[0])


def backends_line(runs: dict[str, dict[str, int]], skip_reason: str | None,
                  postgres_url: str | None) -> str:
    """One line saying which database backends the run exercised, e.g. ``backends: sqlite,
    postgresql (127.0.0.1:5432, 213 tests)`` or ``backends: sqlite; postgresql skipped:
    <reason>`` (the tests that take a database by fixture, tests/conftest.py's DB_FIXTURES)."""
    from urllib.parse import urlsplit

    parts, skipped = [], []
    for backend, counts in runs.items():
        ran = counts.get("passed", 0) + counts.get("failed", 0)
        if ran and backend == "postgresql":
            split = urlsplit(postgres_url or "")
            where = f"{split.hostname}:{split.port or 5432}, " if split.hostname else ""
            parts.append(f"{backend} ({where}{ran} tests)")
        elif ran:
            parts.append(backend)
        elif counts.get("skipped"):
            reason = skip_reason if backend == "postgresql" and skip_reason else "all skipped"
            skipped.append(f"{backend} skipped: {reason}")
    if not parts and not skipped:
        return "backends: none (no database test selected)"
    return "backends: " + (", ".join(parts) or "none") + "".join(f"; {s}" for s in skipped)


def pytest_terminal_summary(terminalreporter) -> None:
    terminalreporter.write_line(backends_line(
        _BACKEND_RUNS, _POSTGRES_SKIP[0] if _POSTGRES_SKIP else None,
        os.environ.get("GPDMP_TEST_POSTGRES_URL")))


@pytest.fixture(scope="session")
def summary_line() -> Callable[..., str]:
    """`backends_line`, for tests/test_markers.py."""
    return backends_line


@pytest.fixture(scope="session")
def slow_modules() -> dict[str, tuple[str, ...]]:
    """The table above, for tests/test_markers.py."""
    return SLOW_MODULES


@contextmanager
def serving(database_url: str, **settings) -> Iterator[str]:
    """uvicorn on a free loopback port, in a thread, on ``database_url`` (migrated here) ->
    the base URL once /health answers. One at a time per process: the service's caches are per
    process. (`gpdmp.worker.local.LocalService` starts a server in a subprocess.)"""
    import uvicorn

    from gpdmp.service.app import create_app
    from gpdmp.service.config import Settings
    from gpdmp.service.migrate import upgrade

    upgrade(database_url)
    app = create_app(Settings(database_url=database_url, **settings))
    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host=LOOPBACK, port=port, log_level="warning",
                                           lifespan="on"))
    thread = threading.Thread(target=server.run, name="uvicorn", daemon=True)
    thread.start()
    url = f"http://{LOOPBACK}:{port}"
    try:
        wait_healthy(url, 30.0, gone=lambda: None if thread.is_alive() else "its thread ended")
        yield url
    finally:
        server.should_exit = True
        thread.join(timeout=10)


@pytest.fixture(scope="session")
def serve() -> Callable[..., AbstractContextManager[str]]:
    """`serving` for fixtures of wider scope than ``live_server``."""
    return serving


@pytest.fixture
def live_server(tmp_path) -> Iterator[Callable[..., str]]:
    """``live_server(**settings)`` -> base URL of a real server on a fresh SQLite file."""
    with_servers: list[AbstractContextManager[str]] = []

    def start(**settings) -> str:
        context = serving(f"sqlite:///{tmp_path / f'live{len(with_servers)}.sqlite3'}",
                          **settings)
        with_servers.append(context)
        return context.__enter__()

    yield start
    for context in reversed(with_servers):
        context.__exit__(None, None, None)
