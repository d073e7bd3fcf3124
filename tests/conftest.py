"""Fixtures shared by every test directory: a real uvicorn serving the service in this process."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager

import pytest


@contextmanager
def serving(database_url: str, **settings) -> Iterator[str]:
    """uvicorn on a free loopback port, in a thread, on ``database_url`` (migrated here) ->
    the base URL. One at a time per process: the service's caches are per process."""
    import uvicorn
    from gpdmp.service.app import create_app
    from gpdmp.service.config import Settings
    from gpdmp.service.migrate import upgrade

    upgrade(database_url)
    app = create_app(Settings(database_url=database_url, **settings))
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=0, log_level="warning",
                                           lifespan="on"))
    thread = threading.Thread(target=server.run, name="uvicorn", daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError("uvicorn did not start")
        time.sleep(0.02)
    port = server.servers[0].sockets[0].getsockname()[1]
    try:
        yield f"http://127.0.0.1:{port}"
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
