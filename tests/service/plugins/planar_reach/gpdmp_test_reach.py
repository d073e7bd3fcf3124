"""A synthetic planar robot, the skill ``planar-reach``: a point that must pass through the task's
(x, y) halfway through its motion. No simulator, numpy alone: what a lab's plugin implements,
in miniature (tests/service/test_plugin_e2e.py installs it from a copy outside the tree).

Every task it is handed is appended to the JSON-lines file ``$REACH_TASK_LOG`` (if set), so a
test can see exactly what reached the robot.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from gpdmp.dmp import DMP, DMPConfig, imitate, rollout_batch
from gpdmp.worker.environment import EnvironmentPlugin, Streams

TOLERANCE = 0.05   # a success passes within this distance (m) of (x, y)
NOISE = 0.004      # std (m) of a perturbed rollout's via-point error (tracking)
DIMS = ("a", "b")


@dataclass
class Rollouts:
    returns: np.ndarray    # [P] in (0, 1]
    successes: np.ndarray  # [P] bool


class Reach:
    """The environment: rollouts [P] of weights [P, 2, N] at a task {"x": .., "y": ..}."""

    streams = Streams(exploration=lambda seed: seed, stop_test=lambda seed: 2**41 + seed,
                      heldout=lambda k: 2**42 + k)
    position_std = 0.02  # m

    def __init__(self) -> None:
        self.log = os.environ.get("REACH_TASK_LOG")

    def check_config(self, config: DMPConfig) -> None:
        if tuple(config.dims) != DIMS:
            raise ValueError(f"dims must be {DIMS}, got {tuple(config.dims)}")

    def check_task(self, task: Mapping[str, Any]) -> None:
        if set(task) != {"x", "y"}:
            raise ValueError(f"a planar-reach task is {{'x': .., 'y': ..}}, got {dict(task)}")

    def evaluate(self, config: DMPConfig, weights: np.ndarray, task: Mapping[str, Any], *,
                 seed: int | None = None, indices: np.ndarray | None = None) -> Rollouts:
        if self.log:
            with open(self.log, "a") as f:
                f.write(json.dumps(dict(task)) + "\n")
        mid = rollout_batch(config, np.asarray(weights, float)).pos[:, config.n_steps // 2]
        if seed is not None:
            rows = np.arange(len(mid)) if indices is None else np.asarray(indices)
            mid = mid + np.stack([NOISE * np.random.default_rng([seed, int(i)]).standard_normal(2)
                                  for i in rows])
        d = np.linalg.norm(mid - np.array([task["x"], task["y"]]), axis=1)
        return Rollouts(returns=np.exp(-(d / TOLERANCE) ** 2), successes=d < TOLERANCE)

    def close(self) -> None:
        pass


def demonstration() -> DMP:
    """A minimum-jerk straight line from (0, 0) to (1, 1) in 1 s: at half time it is at (0.5,
    0.5)."""
    t = np.linspace(0.0, 1.0, 101)
    s = 10 * t**3 - 15 * t**4 + 6 * t**5
    return imitate(t, np.stack([s, s], axis=1), dims=DIMS, n_kernels=8, dt=0.01)


DEFINITION = {
    "name": "planar-reach",
    "description": "a point through (x, y) at half time (gpdmp's plugin test)",
    "parameters": [{"name": "x", "unit": "m", "limits": [0.0, 1.0], "nominal": [0.4, 0.6]},
                   {"name": "y", "unit": "m", "limits": [0.0, 1.0], "nominal": [0.4, 0.6]}],
    "dmp": demonstration().config.to_dict(),
}
plugin = EnvironmentPlugin(make=Reach, demonstration=demonstration, definition=DEFINITION)
