"""Shared fixtures of the worker tests: one ball-in-cup task (thread pool) per session."""

import pytest

from worker.task import BallInCupTask


@pytest.fixture(scope="session")
def task():
    t = BallInCupTask(nthread=2)
    yield t
    t.close()
