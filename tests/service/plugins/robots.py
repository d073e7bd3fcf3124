"""Environment plugins of the end-to-end job tests (``gpdmp-worker run --environment``).

``slow``: the real MuJoCo ball-in-cup, but every rollout takes ``DELAY`` s longer, as on a
real robot; it keeps a job running long enough to kill, cancel or restart around it.
``broken``: a robot whose every rollout raises, so each attempt of a job fails (retryable).
"""

from __future__ import annotations

import dataclasses
import os
import time

from gpdmp.environments.ball_in_cup.environment import BallInCupEnvironment
from gpdmp.environments.ball_in_cup.plugin import plugin as ball_in_cup
from gpdmp.worker.environment import EnvironmentPlugin

DELAY = float(os.environ.get("GPDMP_TEST_ROLLOUT_DELAY", "0.05"))  # s per rollout


class SlowBallInCup(BallInCupEnvironment):
    def evaluate(self, config, weights, *args, **kwargs):
        time.sleep(DELAY * len(weights))
        return super().evaluate(config, weights, *args, **kwargs)


class BrokenBallInCup(BallInCupEnvironment):
    def evaluate(self, *args, **kwargs):
        raise RuntimeError("the robot's arm controller is not responding")


def slow() -> EnvironmentPlugin:
    return dataclasses.replace(ball_in_cup, make=SlowBallInCup)


def broken() -> EnvironmentPlugin:
    return dataclasses.replace(ball_in_cup, make=BrokenBallInCup)
