"""Shared fixtures of the worker tests: one ball-in-cup environment (thread pool) per session."""

import pytest

from gpdmp.environments.ball_in_cup.environment import BallInCupEnvironment


@pytest.fixture(scope="session")
def env():
    t = BallInCupEnvironment(nthread=2)
    yield t
    t.close()


@pytest.fixture(scope="session")
def env_s1():
    """The level the demonstration was designed at (S1): there its imitation misses the cup."""
    t = BallInCupEnvironment(nthread=2, level="S1")
    yield t
    t.close()
