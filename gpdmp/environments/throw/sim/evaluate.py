"""Batched throws with ``mujoco.rollout``: commanded hand trajectories in, returns out.

One :class:`Evaluator` keeps a persistent thread pool, one MjData per thread, and a pool of
copies of the one compiled scene; each rollout gets a copy with the task's basket position and
its own perturbed ball mass and air density. The grip's release is a control: the rollout's
control spec includes ``mjSTATE_EQ_ACTIVE``, 1 until the release step, 0 from it on.
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import os

import mujoco
import mujoco.rollout
import numpy as np
from threadpoolctl import threadpool_limits

from gpdmp.environments.throw.sim import perturb, reward
from gpdmp.environments.throw.sim.scene import (
    BALL,
    BALL_BODY,
    BALL_QPOS,
    BALL_QVEL,
    BASKET_BODY,
    CONTROL_SPEC,
    HAND,
    HAND_QPOS,
    HAND_QVEL,
    N_CONTROL,
    N_STATE,
    ThrowSpec,
    load_scene,
)

log = logging.getLogger(__name__)


@dataclasses.dataclass
class Result:
    """Outcome of P throws.

    Attributes
    ----------
    returns : ndarray [P]
        Rewards in [0, 1] (``gpdmp.environments.throw.sim.reward``); 0 if unstable.
    successes : ndarray [P] bool
        Ball in the basket for the last 10 % of the rollout (False if unstable).
    unstable : ndarray [P] bool
        MuJoCo reset the state or produced non-finite values: not scored.
    release : ndarray [P] int
        The step at which the grip opened.
    t : ndarray [T]
        Times (s) of the traces.
    ball, hand : ndarray [P, T, 2] or None
        Ball centre and hand (x, z) in m at each step, if traces were asked for.
    """

    returns: np.ndarray
    successes: np.ndarray
    unstable: np.ndarray
    release: np.ndarray
    t: np.ndarray
    ball: np.ndarray | None = None
    hand: np.ndarray | None = None


class Evaluator:
    """Simulates batches of hand trajectories at any basket position.

    Parameters
    ----------
    spec : ThrowSpec or None
        Scene parameters (default ``ThrowSpec()``).
    perturbation : perturb.Perturbation or None
        Magnitudes of perturbed rollouts (default ``perturb.DEFAULT``).
    nthread : int or None
        Threads of the rollout pool; None = number of CPUs (at most 4).
    """

    def __init__(self, spec: ThrowSpec | None = None,
                 perturbation: perturb.Perturbation | None = None,
                 nthread: int | None = None) -> None:
        threadpool_limits(1, user_api="blas")  # MuJoCo's threads own the cores (ball-in-cup)
        self.spec = spec if spec is not None else ThrowSpec()
        self.perturbation = perturbation if perturbation is not None else perturb.DEFAULT
        self.nthread = nthread if nthread is not None else min(4, os.cpu_count() or 1)
        self._pool: mujoco.rollout.Rollout | None = mujoco.rollout.Rollout(nthread=self.nthread)
        self.scene = load_scene(self.spec)
        self._basket = self.scene.body(BASKET_BODY).id
        self._ball = self.scene.body(BALL_BODY).id
        self._copies: list[mujoco.MjModel] = []
        self._datas = [mujoco.MjData(self.scene) for _ in range(max(1, self.nthread))]
        self._const_data = mujoco.MjData(self.scene)
        self.n_rollouts = 0
        self.n_unstable = 0

    def close(self) -> None:
        """Stop the thread pool."""
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    @property
    def dt(self) -> float:
        """Simulation step (s)."""
        return self.spec.timestep

    def models(self, rim: tuple[float, float], mass_factor: np.ndarray,
               drag_factor: np.ndarray) -> list[mujoco.MjModel]:
        """One scene copy per rollout: the basket's rim centre at ``rim`` (m), the ball's mass
        (and inertia, so the drag's equivalent box keeps its size) and the air density scaled."""
        while len(self._copies) < len(mass_factor):
            self._copies.append(copy.copy(self.scene))
        base = self.scene
        for m, fm, fd in zip(self._copies, mass_factor, drag_factor, strict=False):
            m.body_pos[self._basket] = (rim[0], 0.0, rim[1])
            m.body_mass[self._ball] = base.body_mass[self._ball] * fm
            m.body_inertia[self._ball] = base.body_inertia[self._ball] * fm
            m.opt.density = base.opt.density * fd
            # The constants derived from the masses (e.g. the constraints' inverse weights)
            # must follow: without this a 10 % heavier ball moved the landing point by 7 cm
            # through the grip's stiffness, 1 mm with it (measured).
            mujoco.mj_setConst(m, self._const_data)
        return self._copies[:len(mass_factor)]

    def simulate(self, rim: tuple[float, float], pos: np.ndarray, vel: np.ndarray,
                 release: int, *, seed: int | None = None, indices: np.ndarray | None = None,
                 traces: bool = False) -> Result:
        """Roll out P commanded hand trajectories with the basket's rim centre at ``rim``.

        Parameters
        ----------
        rim : (float, float)
            Rim centre (distance, height) in m.
        pos, vel : ndarray [P, T, 2]
            Commanded hand position (m) and velocity (m/s) in (x, z) at times ``k dt``; row 0 is
            also the initial state. The control applied during step k is row k + 1.
        release : int
            Nominal release step: the grip holds during steps 0..release-1.
        seed : int or None
            Perturbation stream; None = the unperturbed robot.
        indices : ndarray [P] int or None
            Rollout numbers within the stream (default 0..P-1).
        traces : bool
            Also return ball and hand traces.
        """
        pos = np.asarray(pos, dtype=float)
        vel = np.asarray(vel, dtype=float)
        if pos.ndim != 3 or pos.shape[2] != 2 or vel.shape != pos.shape:
            raise ValueError(f"pos and vel must be [P, T, 2], got {pos.shape} and {vel.shape}")
        n_roll, n_steps, _ = pos.shape
        if not 0 < release < n_steps:
            raise ValueError(f"release step {release} must lie inside the rollout's {n_steps}")
        releases = np.full(n_roll, int(release))
        mass = drag = np.ones(n_roll)
        if seed is not None:
            idx = np.arange(n_roll) if indices is None else np.asarray(indices)
            if idx.shape != (n_roll,):
                raise ValueError(f"indices must be [P] = [{n_roll}], got {list(idx.shape)}")
            d = perturb.draw(self.perturbation, seed, idx, n_steps, self.dt)
            pos, vel = pos + d.pos, vel + d.vel
            releases = np.clip(releases + d.release_shift, 1, n_steps - 1)
            mass, drag = d.mass_factor, d.drag_factor
        state0 = np.zeros((n_roll, N_STATE))
        state0[:, HAND_QPOS] = state0[:, BALL_QPOS] = pos[:, 0]
        state0[:, HAND_QVEL] = state0[:, BALL_QVEL] = vel[:, 0]
        control = np.empty((n_roll, n_steps, N_CONTROL))
        control[:, :-1, 0:2], control[:, :-1, 2:4] = pos[:, 1:], vel[:, 1:]
        control[:, -1, 0:2], control[:, -1, 2:4] = pos[:, -1], vel[:, -1]
        control[:, :, 4] = np.arange(n_steps)[None, :] < releases[:, None]
        assert self._pool is not None, "the evaluator is closed"
        state, sens = self._pool.rollout(self.models(rim, mass, drag), self._datas, state0,
                                         control, control_spec=CONTROL_SPEC)
        ball = sens[:, :, BALL][..., [0, 2]]  # framepos rows: row k is time k dt
        unstable = self._unstable(state, sens)
        returns, successes = reward.score(ball, np.asarray(rim, float), releases,
                                          self.spec.half_width, self.spec.depth,
                                          self.spec.ball_radius)
        returns[unstable] = 0.0
        successes[unstable] = False
        self.n_rollouts += n_roll
        self.n_unstable += int(unstable.sum())
        if unstable.any():
            log.warning("MuJoCo instability at basket %s: rollouts %s", rim,
                        np.flatnonzero(unstable).tolist())
        res = Result(returns, successes, unstable, releases, np.arange(n_steps) * self.dt)
        if traces:
            res.ball, res.hand = ball, sens[:, :, HAND][..., [0, 2]]
        return res

    def _unstable(self, state: np.ndarray, sens: np.ndarray) -> np.ndarray:
        """Rollouts that are not physics: MuJoCo's reset on divergence or non-finite values."""
        n_steps = state.shape[1]
        expected = (np.arange(n_steps) + 1) * self.dt
        reset = ~np.isclose(state[:, :, 0], expected[None, :], rtol=0,
                            atol=self.dt / 4).all(axis=1)
        nonfinite = ~np.isfinite(state).all(axis=(1, 2)) | ~np.isfinite(sens).all(axis=(1, 2))
        return reset | nonfinite
