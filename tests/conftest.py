"""Fixtures shared by every test directory: a real uvicorn serving the service in this process."""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager

import pytest

from gpdmp.worker.local import LOOPBACK, free_port, wait_healthy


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
