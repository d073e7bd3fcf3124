"""Batched ball-in-a-cup rollouts with ``mujoco.rollout``: cup trajectories in, returns out.

One :class:`Evaluator` keeps a persistent thread pool (``mujoco.rollout.Rollout``), one MjData
per thread, and the compiled scenes (``mujoco.MjModel``) per string length. It takes
commanded cup positions and velocities ``[P, T, 2]`` (the DMP's output, one row per sim step),
simulates all P rollouts in one call, and returns eq. 28 returns, successes and instability
flags (and traces on request).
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

from gpdmp.environments.ball_in_cup.sim import perturb, reward
from gpdmp.environments.ball_in_cup.sim.levels import get_level
from gpdmp.environments.ball_in_cup.sim.scene import (
    BALL,
    BALL_QPOS,
    BALL_QVEL,
    CUP_QPOS,
    CUP_QVEL,
    N_STATE,
    RIM,
    STRING,
    CupSpec,
    load_scene,
)

log = logging.getLogger(__name__)

# An instability shows as the string stretching or the ball sinking into a wall by this much (m).
STRETCH_TOLERANCE = 0.03
PENETRATION_TOLERANCE = 0.01


@dataclasses.dataclass
class Result:
    """Outcome of P rollouts.

    Attributes
    ----------
    returns : ndarray [P]
        Eq. 28 returns in [0, 1]; 0 for unstable rollouts.
    successes : ndarray [P] bool
        Ball in the cup for the whole last 10 % of the rollout (False if unstable).
    unstable : ndarray [P] bool
        MuJoCo reset the state, produced non-finite values, stretched the string or let the
        ball sink into the cup: the rollout is not physics and is not scored.
    reasons : list[str]
        One message per unstable rollout (``"rollout i: why"``).
    warnings : dict[str, int]
        MuJoCo warning counters at the end of this batch, summed over the threads' MjData
        (a lower bound on how many rollouts warned: the per-rollout verdict is ``unstable``).
    t : ndarray [T]
        Times (s) of the traces.
    max_stretch : ndarray [P]
        Largest string length minus its rest length (m): how far the limit constraint gave.
    ball, rim : ndarray [P, T, 3] or None
        World positions (m) of ball centre and rim centre at each step, if traces requested.
    cup_cmd : ndarray [P, T, 2] or None
        Commanded cup position (m) including tracking noise, if traces requested.
    """

    returns: np.ndarray
    successes: np.ndarray
    unstable: np.ndarray
    reasons: list[str]
    warnings: dict[str, int]
    t: np.ndarray
    max_stretch: np.ndarray
    ball: np.ndarray | None = None
    rim: np.ndarray | None = None
    cup_cmd: np.ndarray | None = None


@dataclasses.dataclass
class Inputs:
    """The arguments of one ``mujoco.rollout`` call for P rollouts of T steps.

    Attributes
    ----------
    mj_models : MjModel or list[MjModel]
        The scene, or one copy per rollout with its jittered string length.
    state0 : ndarray [P, nstate]
        Initial full-physics states.
    ctrl : ndarray [P, T, 4]
        Controls: commanded position y, z, then velocity y, z.
    lengths : ndarray [P]
        String length of each rollout (m).
    cup_cmd : ndarray [P, T, 2]
        Commanded cup position (m), perturbations included.
    """

    mj_models: mujoco.MjModel | list[mujoco.MjModel]
    state0: np.ndarray
    ctrl: np.ndarray
    lengths: np.ndarray
    cup_cmd: np.ndarray


class Evaluator:
    """Simulates batches of cup trajectories at any string length.

    Parameters
    ----------
    spec : CupSpec or None
        Cup, ball and actuator parameters; its ``length`` is only the default length
        (None: the cup of ``gpdmp.environments.ball_in_cup.sim.levels.DEFAULT_LEVEL``).
    perturbation : perturb.Perturbation or None
        Magnitudes used when a rollout is given a perturbation seed (None: the default
        level's).
    nthread : int or None
        Threads of the rollout pool; None = number of CPUs (at most 4).
    """

    def __init__(self, spec: CupSpec | None = None,
                 perturbation: perturb.Perturbation | None = None,
                 nthread: int | None = None) -> None:
        # MuJoCo's rollout threads own the cores. OpenBLAS threads left spinning after the DMP's
        # matrix product steal them (measured: evaluator / bare rollout 0.78 -> 0.90 on 2
        # cores), so this process's BLAS runs on one thread; its products here are small.
        threadpool_limits(1, user_api="blas")
        level = get_level()
        self.spec = spec if spec is not None else level.spec()
        self.perturbation = perturbation if perturbation is not None else level.perturbation
        self.nthread = nthread if nthread is not None else min(4, os.cpu_count() or 1)
        self._pool = mujoco.rollout.Rollout(nthread=self.nthread)
        self._datas: list[mujoco.MjData] | None = None
        self._copies: dict[float, list[mujoco.MjModel]] = {}
        self.n_rollouts = 0
        self.n_unstable = 0

    def close(self) -> None:
        """Stop the thread pool."""
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def __enter__(self) -> Evaluator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def dt(self) -> float:
        """Simulation step (s)."""
        return self.spec.timestep

    def scene(self, length: float) -> mujoco.MjModel:
        """The compiled scene at string length ``length`` (m), cached."""
        return load_scene(self.spec.with_length(length))

    def _data(self, mj_model: mujoco.MjModel) -> list[mujoco.MjData]:
        """One MjData per pool thread; the scenes of all lengths have the same sizes."""
        if self._datas is None:
            self._datas = [mujoco.MjData(mj_model) for _ in range(max(1, self.nthread))]
        return self._datas

    def _jittered(self, length: float, deltas: np.ndarray) -> list[mujoco.MjModel]:
        """One scene copy per rollout with the string's tendon_range set to ``length + delta``."""
        key = float(length)
        pool = self._copies.setdefault(key, [])
        while len(pool) < len(deltas):
            pool.append(copy.copy(self.scene(key)))
        for m, delta in zip(pool, deltas, strict=False):
            m.tendon_range[0, 1] = key + delta
        return pool[:len(deltas)]

    def inputs(self, length: float, pos: np.ndarray, vel: np.ndarray, *,
               seed: int | None = None, indices: np.ndarray | None = None) -> Inputs:
        """What :meth:`simulate` hands to ``mujoco.rollout``: perturbed controls, initial
        states and (jittered) scenes. Parameters as :meth:`simulate`."""
        pos = np.asarray(pos, dtype=float)
        vel = np.asarray(vel, dtype=float)
        if pos.ndim != 3 or pos.shape[2] != 2 or vel.shape != pos.shape:
            raise ValueError(f"pos and vel must be [P, T, 2], got {pos.shape} and {vel.shape}")
        n_roll, n_steps, _ = pos.shape
        length = float(length)
        mj_models: mujoco.MjModel | list[mujoco.MjModel] = self.scene(length)
        lengths = np.full(n_roll, length)
        ball0 = np.zeros((n_roll, 2))
        ballv0 = np.zeros((n_roll, 2))
        if seed is not None:
            idx = np.arange(n_roll) if indices is None else np.asarray(indices)
            if idx.shape != (n_roll,):
                raise ValueError(f"indices must be [P] = [{n_roll}], got {list(idx.shape)}")
            d = perturb.draw(self.perturbation, seed, idx, n_steps, self.dt)
            pos, vel = pos + d.pos, vel + d.vel
            lengths = lengths + d.length_delta
            # Keep the ball on its (jittered) string: offset along y, hanging height adjusted.
            dy = d.ball_offset[:, 0]
            ball0[:, 0] = dy
            ball0[:, 1] = -d.length_delta + (lengths - np.sqrt(lengths**2 - dy**2))
            ballv0 = d.ball_vel
            if self.perturbation.length_jitter > 0:
                mj_models = self._jittered(length, d.length_delta)
        state0 = np.zeros((n_roll, N_STATE))
        state0[:, CUP_QPOS] = pos[:, 0]
        state0[:, BALL_QPOS] = pos[:, 0] + ball0
        state0[:, CUP_QVEL] = vel[:, 0]
        state0[:, BALL_QVEL] = vel[:, 0] + ballv0
        ctrl = np.empty((n_roll, n_steps, 4))
        ctrl[:, :-1, :2], ctrl[:, :-1, 2:] = pos[:, 1:], vel[:, 1:]
        ctrl[:, -1, :2], ctrl[:, -1, 2:] = pos[:, -1], vel[:, -1]
        return Inputs(mj_models, state0, ctrl, lengths, pos)

    def simulate(self, length: float, pos: np.ndarray, vel: np.ndarray, *,
                 seed: int | None = None, indices: np.ndarray | None = None,
                 traces: bool = False) -> Result:
        """Roll out P commanded cup trajectories at string length ``length``.

        Parameters
        ----------
        length : float
            String length (m).
        pos, vel : ndarray [P, T, 2]
            Commanded rim position (m) and velocity (m/s) in (y, z) at times ``k dt``; row 0
            is also the initial cup state. The control applied during step k is row k + 1,
            so the position actuator aims where the cup should be at the end of the step.
        seed : int or None
            Perturbation stream; None = no perturbation (the unperturbed robot).
        indices : ndarray [P] int or None
            Rollout numbers within the stream (default 0..P-1).
        traces : bool
            Also return ball, rim and commanded cup traces.

        Returns
        -------
        Result
        """
        inp = self.inputs(length, pos, vel, seed=seed, indices=indices)
        n_roll, n_steps, _ = inp.ctrl.shape
        datas = self._data(self.scene(length))
        for data in datas:
            data.warning.number[:] = 0
        state, sens = self._pool.rollout(inp.mj_models, datas, inp.state0, inp.ctrl)
        raised = _warning_counts(datas)
        # framepos sensors are evaluated before each step's integration: row k is time k dt.
        ball, rim = sens[:, :, BALL], sens[:, :, RIM]
        stretch = np.max(sens[:, :, STRING], axis=1) - inp.lengths
        unstable, reasons = self._check(state, sens, stretch)
        returns, successes = reward.score(ball, rim, self.spec.half_width, self.spec.depth)
        returns[unstable] = 0.0
        successes[unstable] = False
        self.n_rollouts += n_roll
        self.n_unstable += int(unstable.sum())
        if raised or reasons:
            log.warning("MuJoCo instability at l=%.3f m: %s %s", length, raised, reasons)
        res = Result(returns, successes, unstable, reasons, raised, np.arange(n_steps) * self.dt,
                     stretch)
        if traces:
            res.ball, res.rim, res.cup_cmd = ball, rim, inp.cup_cmd
        return res

    def _check(self, state: np.ndarray, sens: np.ndarray,
               stretch: np.ndarray) -> tuple[np.ndarray, list[str]]:
        """Flag rollouts that are not physics (reset, NaN, stretched string, sunk ball)."""
        n_roll, n_steps = state.shape[:2]
        # state row k holds time (k+1) dt; MuJoCo's auto-reset on divergence sets it back to 0.
        expected = (np.arange(n_steps) + 1) * self.dt
        reset = ~np.isclose(state[:, :, 0], expected[None, :], rtol=0, atol=self.dt / 4).all(1)
        nonfinite = ~np.isfinite(state).all(axis=(1, 2)) | ~np.isfinite(sens).all(axis=(1, 2))
        stretched = stretch > STRETCH_TOLERANCE
        rel = sens[:, :, BALL] - sens[:, :, RIM]
        dy, h = rel[..., 1], rel[..., 2]
        s = self.spec
        lo = -s.depth - s.wall - s.ball_radius + PENETRATION_TOLERANCE
        hi = -s.depth + s.ball_radius - PENETRATION_TOLERANCE
        sunk = ((np.abs(dy) < s.half_width) & (h > lo) & (h < hi)).any(axis=1)
        reasons = []
        for i in range(n_roll):
            why = [name for name, flag in (("state reset", reset[i]), ("non-finite", nonfinite[i]),
                                           (f"string stretched {stretch[i] * 1e3:.1f} mm",
                                            stretched[i]),
                                           ("ball sank into the cup floor", sunk[i])) if flag]
            if why:
                reasons.append(f"rollout {i}: " + ", ".join(why))
        return reset | nonfinite | stretched | sunk, reasons


def _warning_counts(datas: list[mujoco.MjData]) -> dict[str, int]:
    counts: dict[str, int] = {}
    for data in datas:
        for name, w in mujoco.mjtWarning.__members__.items():
            if name == "mjNWARNING":
                continue
            n = int(data.warning[int(w)].number)
            if n:
                counts[name] = counts.get(name, 0) + n
    return counts
