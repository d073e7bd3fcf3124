"""A plugin skeleton for a lab's robot: the skill ``lab-lift``, a gripper that must pass the
task's ``height`` (m) halfway through its motion. Copy this file into your own package and
replace what ``LabRobot.execute`` does with your robot's driver; the worker, the learner and
the service stay as they are (docs/worker.md, "Plugging in a robot").

    python examples/robot_plugin.py          # learns one task here, with PoWER (no service)

Register it in your package's pyproject.toml, then every ``gpdmp-worker run`` on that machine
claims ``lab-lift`` jobs (create the skill once: ``POST /skills`` with ``DEFINITION``)::

    [project.entry-points."gpdmp.environments"]
    lab-lift = "mylab.robot_plugin:plugin"

or load it for one run without installing it::

    PYTHONPATH=examples gpdmp-worker run --environment lab-lift=robot_plugin:plugin

Here ``execute`` is a dry run: it rolls the DMP out in software and reads the height at half
time, so the skeleton runs anywhere.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from gpdmp import DMP, DMPConfig, imitate
from gpdmp.worker.environment import EnvironmentPlugin, Streams

DIMS = ("x", "z")      # the DMP's dimensions: the gripper's position in the robot's plane (m)
TOLERANCE = 0.02       # m: a success passes within this of the task's height
TRACKING_NOISE = 0.003  # m: the dry run's stand-in for the robot's tracking error


@dataclass
class Outcome:
    """What ``evaluate`` returns: per rollout, a return >= 0 (PoWER weights by it) and
    success."""

    returns: np.ndarray    # [P]
    successes: np.ndarray  # [P] bool


class LabRobot:
    """The environment (gpdmp.worker.environment.Environment): made once per worker process."""

    # Perturbation streams that never share a draw: exploration, the stopping test, held-out
    # validation (a real robot may ignore them: its noise is its own).
    streams = Streams(exploration=lambda seed: seed, stop_test=lambda seed: 2**41 + seed,
                      heldout=lambda k: 2**42 + k)
    position_std = 0.01  # m: PoWER's exploration scale in the DMP's units

    def __init__(self) -> None:
        pass  # connect to the robot here (and release it in close)

    def check_config(self, config: DMPConfig) -> None:
        """ValueError for a primitive this robot cannot run (dimensions, control rate)."""
        if tuple(config.dims) != DIMS:
            raise ValueError(f"lab-lift moves {DIMS}, got {tuple(config.dims)}")

    def check_task(self, task: Mapping[str, Any]) -> None:
        """ValueError for a task the robot cannot do (the skill's limits are the service's)."""
        if set(task) != {"height"}:
            raise ValueError(f"a lab-lift task is {{'height': ..}}, got {dict(task)}")

    def evaluate(self, config: DMPConfig, weights: np.ndarray, task: Mapping[str, Any], *,
                 seed: int | None = None, indices: np.ndarray | None = None) -> Outcome:
        """Run P policies, weights [P, D, N], at ``task``; seed None: unperturbed, else rollout
        i gets draw ``indices[i]`` of stream ``seed`` (the dry run's tracking noise)."""
        rows = np.arange(len(weights)) if indices is None else np.asarray(indices)
        misses = np.array([self.execute(config, w, task["height"],
                                        None if seed is None else (seed, int(i)))
                           for w, i in zip(weights, rows, strict=True)])
        return Outcome(returns=np.exp(-(misses / TOLERANCE) ** 2), successes=misses < TOLERANCE)

    def execute(self, config: DMPConfig, weights: np.ndarray, height: float,
                draw: tuple[int, int] | None) -> float:
        """One rollout: how far (m) the gripper passed from ``height`` at half time.

        On the robot: send ``DMP(config, weights).rollout()`` (t, pos, vel, acc) to its
        controller, record the gripper, and measure. Here: the planned trajectory itself."""
        trajectory = DMP(config, weights).rollout()
        z = trajectory.pos[len(trajectory.t) // 2, 1]
        if draw is not None:
            z += TRACKING_NOISE * np.random.default_rng(draw).standard_normal()
        return abs(z - height)

    def close(self) -> None:
        pass  # release the robot


def demonstration() -> DMP:
    """The demonstrated policy (jobs with ``init: "demonstration"``): a 1 s minimum-jerk move
    0.3 m forward that lifts 0.1 m at half time and comes back down."""
    t = np.linspace(0.0, 1.0, 201)
    s = 10 * t**3 - 15 * t**4 + 6 * t**5
    pos = np.stack([0.3 * s, 0.1 * np.sin(np.pi * t) ** 2], axis=1)
    return imitate(t, pos, dims=DIMS, n_kernels=15, dt=0.005)


DEFINITION = {  # what POST /skills takes; learn and validate check tasks against its limits
    "name": "lab-lift",
    "description": "a gripper passing a height at half time (examples/robot_plugin.py)",
    "parameters": [{"name": "height", "unit": "m", "limits": [0.02, 0.2],
                    "nominal": [0.05, 0.15]}],
    "dmp": demonstration().config.to_dict(),
}
plugin = EnvironmentPlugin(make=LabRobot, demonstration=demonstration, definition=DEFINITION)


def main() -> None:
    from gpdmp.worker.learn import learn

    robot = plugin.make()
    try:
        start = plugin.demonstration()
        task = {"height": 0.13}
        before = robot.evaluate(start.config, start.weights[None], task)
        print(f"demonstration at height {task['height']} m: return {before.returns[0]:.3f}, "
              f"success {bool(before.successes[0])}")
        learned = learn(robot, start, task, seed=0, max_rollouts=200)
        print(f"learned: converged {learned.converged} after {learned.rollouts} rollouts "
              f"(+{learned.check_rollouts} stop-test), reward {learned.reward:.3f}")
    finally:
        robot.close()


if __name__ == "__main__":
    main()
