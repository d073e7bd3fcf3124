"""Environment plugins of the end-to-end job tests (``gpdmp-worker run --environment``).

``slow``: the real MuJoCo ball-in-cup, but every rollout takes ``DELAY`` s longer, as on a
real robot; it keeps a job running long enough to kill, cancel or restart around it.
``broken``: a robot whose every rollout raises, so each attempt of a job fails (retryable).
"""

from __future__ import annotations

import os
import time

from gpdmp.environments.ball_in_cup.environment import BallInCupEnvironment
from gpdmp.worker.environment import EnvironmentPlugin, ball_in_cup

DELAY = float(os.environ.get("GPDMP_TEST_ROLLOUT_DELAY", "0.05"))  # s per rollout


class SlowBallInCup(BallInCupEnvironment):
    def evaluate(self, config, weights, *args, **kwargs):
        time.sleep(DELAY * len(weights))
        return super().evaluate(config, weights, *args, **kwargs)


class BrokenBallInCup(BallInCupEnvironment):
    def evaluate(self, *args, **kwargs):
        raise RuntimeError("the robot's arm controller is not responding")


def slow() -> EnvironmentPlugin:
    builtin = ball_in_cup()
    return EnvironmentPlugin(make=SlowBallInCup, demonstration=builtin.demonstration,
                             task_value=builtin.task_value)


def broken() -> EnvironmentPlugin:
    builtin = ball_in_cup()
    return EnvironmentPlugin(make=BrokenBallInCup, demonstration=builtin.demonstration,
                             task_value=builtin.task_value)
