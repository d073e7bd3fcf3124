"""The throw environment: DMP weights and a task ``{"distance": d, "height": h}`` in, returns
and successes out.

Glues the core's DMP (``gpdmp.dmp.rollout_batch``) to the simulation
(``gpdmp.environments.throw.sim.evaluate.Evaluator``): the DMP's hand position and velocity at
every sim step are the actuator controls, one DMP step per sim step. The grip opens at
``RELEASE_TIME`` after the start (a fixed time: the DMP's phase there is fixed too, since the
duration is the skill's). After the DMP's duration the hand stops smoothly (as ball-in-cup's
cup) and the rollout goes on for ``HOLD`` seconds in all, so the ball can land and settle
before success is judged.

The task: the rim centre of the basket, ``distance`` (m) in front of the hand's starting point
and ``height`` (m) above it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from gpdmp.dmp import DMPConfig, rollout_batch
from gpdmp.environments.throw.sim import perturb
from gpdmp.environments.throw.sim.evaluate import Evaluator, Result
from gpdmp.environments.throw.sim.scene import ThrowSpec, check_basket
from gpdmp.worker.environment import KEYED_STREAMS, check_sim_config

DIMS = ("x", "z")
RELEASE_TIME = 0.5    # s after the start: the grip opens
HOLD = 0.6            # s after the DMP: the ball flies, lands and settles
STOP_TIME = 0.05      # s time constant of the hand's stop after the DMP
# Exploration of PoWER: the largest hand-position std at beta = 1 (m). Measured from the
# demonstration at (1.2, 0.15), seeds 0-2, cap 400: 0.005 m never converged, 0.01 m converged
# in 2 of 3 (261-393 rollouts), 0.02 m in 3 of 3 (37-79), 0.04 m in 3 of 3 (20-23, but
# stopping at the first test: held-out success of those was not measured).
POSITION_STD = 0.02
MAX_DURATION = 3.0    # s: a throw is under a second; a longer primitive is a wrong file
TASK = ("distance", "height")
# Perturbation streams, as ball-in-cup's (gpdmp.streams): exploration, stopping test and
# held-out verdicts each their own purpose in a fixed-length key; never a shared draw.
STREAMS = KEYED_STREAMS


class ThrowEnvironment:
    """Throwing a ball into a basket at (distance, height), for primitives with dims
    ("x", "z"): the skill ``throw``'s environment (``gpdmp.worker.environment.Environment``).

    Parameters
    ----------
    spec : ThrowSpec or None
        Scene parameters (default ``ThrowSpec()``).
    perturbation : perturb.Perturbation or None
        Magnitudes of perturbed rollouts (default ``perturb.DEFAULT``).
    nthread : int or None
        Threads of the rollout pool.
    """

    streams = STREAMS
    position_std = POSITION_STD

    def __init__(self, spec: ThrowSpec | None = None,
                 perturbation: perturb.Perturbation | None = None,
                 nthread: int | None = None) -> None:
        self.evaluator = Evaluator(spec, perturbation, nthread)

    def close(self) -> None:
        """Stop the evaluator's thread pool."""
        self.evaluator.close()

    def check_config(self, config: DMPConfig) -> None:
        """Raise ValueError unless ``config`` drives this simulation (dims, dt, duration)."""
        check_sim_config(config, DIMS, self.evaluator.dt)
        if not RELEASE_TIME < config.duration <= MAX_DURATION:
            raise ValueError(f"primitive duration {config.duration} s must exceed the release "
                             f"time {RELEASE_TIME} s and be at most {MAX_DURATION} s")

    def check_task(self, task: Mapping[str, Any]) -> None:
        """Raise ValueError unless the scene can model ``task`` (``check_basket``); the skill's
        ``limits`` (assets/skills/throw.json) are checked by the service."""
        check_basket(*_rim(task), self.evaluator.spec)

    def n_steps(self, config: DMPConfig) -> int:
        """Steps of a rollout of ``config``: the DMP's plus the hold."""
        return config.n_steps + int(round(HOLD / config.dt))

    def release_step(self, config: DMPConfig) -> int:
        """The step at which the grip opens."""
        return int(round(RELEASE_TIME / config.dt))

    def controls(self, config: DMPConfig, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Commanded hand position (m) and velocity (m/s) ``[P, T, 2]`` for weights [P, 2, N]:
        the DMP, then a smooth stop, v(s) = v_T exp(-s / STOP_TIME)."""
        traj = rollout_batch(config, weights)
        n_dmp, n_all = config.n_steps, self.n_steps(config)
        s = np.arange(1, n_all - n_dmp + 1) * config.dt
        decay = np.exp(-s / STOP_TIME)[None, :, None]
        pos = np.empty((traj.pos.shape[0], n_all, 2))
        vel = np.empty_like(pos)
        pos[:, :n_dmp], vel[:, :n_dmp] = traj.pos, traj.vel
        x_end, v_end = traj.pos[:, -1:], traj.vel[:, -1:]
        pos[:, n_dmp:] = x_end + v_end * STOP_TIME * (1 - decay)
        vel[:, n_dmp:] = v_end * decay
        return pos, vel

    def evaluate(self, config: DMPConfig, weights: np.ndarray, task: Mapping[str, Any], *,
                 seed: int | None = None, indices: np.ndarray | None = None,
                 traces: bool = False) -> Result:
        """Roll out P weight sets ``[P, 2, N]`` at the task ``{"distance", "height"}`` (m);
        ``seed`` None = the unperturbed robot, else rollout i gets draw ``indices[i]``
        (default i) of stream ``seed``."""
        self.check_config(config)
        rim = check_basket(*_rim(task), self.evaluator.spec)
        pos, vel = self.controls(config, np.asarray(weights, dtype=float))
        return self.evaluator.simulate(rim, pos, vel, self.release_step(config), seed=seed,
                                       indices=indices, traces=traces)

    def heldout_successes(self, config: DMPConfig, weights: np.ndarray,
                          task: Mapping[str, Any], streams: int, draws: int) -> np.ndarray:
        """Successes ``[streams, draws]`` of ``weights [2, N]`` at ``task`` on the held-out
        streams ``STREAMS.heldout(k)``, k < ``streams``, draws 0..draws-1 of each."""
        w = np.repeat(np.asarray(weights, dtype=float)[None], draws, axis=0)
        return np.stack([self.evaluate(config, w, task, seed=STREAMS.heldout(k)).successes
                         for k in range(streams)])


def _rim(task: Mapping[str, Any]) -> tuple[Any, Any]:
    """(distance, height) of a throw task; ValueError if it is not ``{"distance", "height"}``."""
    if set(task) != set(TASK):
        raise ValueError(f"a throw task is {{'distance': d, 'height': h}} (m), got {dict(task)}")
    return task["distance"], task["height"]
