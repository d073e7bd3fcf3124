"""Environment plugins of the end-to-end job tests (``gpdmp-worker run --environment``).

``slow``: the real MuJoCo ball-in-cup, but every rollout takes ``DELAY`` s longer, as on a
real robot; it keeps a job running long enough to kill, cancel or restart around it.
``broken``: a robot whose every rollout raises, so each attempt of a job fails (retryable).
``guarded``: the real MuJoCo ball-in-cup that records every call in the file
``GPDMP_TEST_GUARD_LOG`` and refuses (raises, and records ``UNSAFE``) any weight set outside
the skill's robot limits: the e2e test fails on any such line (the safety gate must never
hand it one).
"""

from __future__ import annotations

import dataclasses
import os
import time

import numpy as np

from gpdmp.environments.ball_in_cup.environment import BallInCupEnvironment
from gpdmp.environments.ball_in_cup.plugin import plugin as ball_in_cup
from gpdmp.safety import RobotLimits, peaks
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


class GuardedBallInCup(BallInCupEnvironment):
    """Executes only weight sets within ball-in-cup's robot limits (the plugin's definition)."""

    limits = RobotLimits.from_dict(ball_in_cup.definition["safety"],  # type: ignore[index]
                                   ball_in_cup.definition["dmp"]["dims"])  # type: ignore[index]

    def evaluate(self, config, weights, *args, **kwargs):
        found = peaks(config, np.asarray(weights, float))
        ok = found.within(self.limits)
        with open(os.environ["GPDMP_TEST_GUARD_LOG"], "a") as log:
            for p in np.flatnonzero(~ok):
                log.write(f"UNSAFE {'; '.join(found.violations(self.limits, int(p)))}\n")
            log.write(f"executed {int(ok.sum())}\n")
        if not ok.all():
            raise RuntimeError("asked to execute a trajectory outside the robot's limits")
        return super().evaluate(config, weights, *args, **kwargs)


def guarded() -> EnvironmentPlugin:
    return dataclasses.replace(ball_in_cup, make=GuardedBallInCup)
