"""The safety gate: a robot's limits and the peaks of the trajectory a DMP policy implies.

An extrapolated policy can be unsafe for the robot (the paper's Fig. 7). A skill declares its
robot's limits (:class:`RobotLimits`): per axis d a peak speed v_max_d (m/s), acceleration
a_max_d (m/s^2) and jerk j_max_d (m/s^3), and a workspace box [lo_d, hi_d] (m). A policy is
within the limits when its open-loop rollout over [0, T] (``gpdmp.dmp.rollout_batch``, the
trajectory every environment executes, one DMP step per control step) satisfies, for every
step t and axis d,

    |v_td| <= v_max_d,   |a_td| <= a_max_d,   |j_td| <= j_max_d,   lo_d <= x_td <= hi_d,

with x, v, a the integrator's own position, velocity and acceleration at the DMP's dt (exact for
the zero-order-hold forcing term) and the jerk the numerical derivative of its acceleration,
j_t = (a_{t+1} - a_t) / dt. The step from rest into the first sample (a robot standing still
before t = 0) is not part of it: it is the same for every policy of a skill with the same
start, goal and first kernel weights and belongs to how the robot starts a motion.

The rollout is affine in the weights (``gpdmp.dmp``), so every peak is a maximum of absolute
values of affine functions of the weights and the set of weights within the limits is convex:
a convex combination of safe policies (PoWER's update, ``gpdmp.power``) is safe.

Pure numpy, no I/O.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gpdmp.dmp import DMPConfig, batch_weights, rollout_states

__all__ = ["QUANTITIES", "Peaks", "RobotLimits", "peaks", "within_limits"]

# The derivative limits, in the order of RobotLimits' fields (units m/s, m/s^2, m/s^3).
QUANTITIES = ("velocity", "acceleration", "jerk")
_UNITS = {"velocity": "m/s", "acceleration": "m/s^2", "jerk": "m/s^3"}


@dataclass(frozen=True)
class RobotLimits:
    """A robot's limits per axis of a skill's DMP dimensions.

    Attributes
    ----------
    dims : tuple[str, ...]
        The DMP's dimensions, D.
    velocity, acceleration, jerk : ndarray [D]
        Largest |v|, |a|, |j| per axis (m/s, m/s^2, m/s^3), each > 0.
    workspace : ndarray [D, 2]
        Per axis [lo, hi] (m), lo < hi.
    """

    dims: tuple[str, ...]
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    workspace: np.ndarray

    def __post_init__(self) -> None:
        d = len(self.dims)
        for name in QUANTITIES:
            value = np.asarray(getattr(self, name), float)
            if value.shape != (d,) or not np.all(np.isfinite(value)) or np.any(value <= 0):
                raise ValueError(f"{name} needs one positive finite limit per axis {self.dims}")
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        box = np.asarray(self.workspace, float)
        if box.shape != (d, 2) or not np.all(np.isfinite(box)) or np.any(box[:, 0] >= box[:, 1]):
            raise ValueError(f"workspace needs [lo, hi] with lo < hi per axis {self.dims}")
        box.setflags(write=False)
        object.__setattr__(self, "workspace", box)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], dims: Sequence[str]) -> RobotLimits:
        """The JSON form (a skill definition's ``safety``): ``{"velocity": {axis: v}, ...,
        "workspace": {axis: [lo, hi]}}`` with exactly the axes ``dims``; other keys (a
        ``description``) are ignored. KeyError or ValueError if it does not fit."""
        dims = tuple(dims)
        for name in (*QUANTITIES, "workspace"):
            if set(d[name]) != set(dims):
                raise ValueError(f"{name} must name exactly the axes {list(dims)}")
        def rows(name: str) -> np.ndarray:
            return np.asarray([d[name][a] for a in dims], float)

        return cls(dims=dims, velocity=rows("velocity"), acceleration=rows("acceleration"),
                   jerk=rows("jerk"), workspace=rows("workspace"))

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {name: dict(zip(self.dims, getattr(self, name).tolist(),
                                              strict=True)) for name in QUANTITIES}
        out["workspace"] = dict(zip(self.dims, self.workspace.tolist(), strict=True))
        return out


@dataclass(frozen=True)
class Peaks:
    """The peaks of P rollouts' trajectories, each [P, D]: largest |velocity|, |acceleration|,
    |jerk| (m/s, m/s^2, m/s^3) and the workspace extent, lowest and highest position (m)."""

    dims: tuple[str, ...]
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    low: np.ndarray
    high: np.ndarray

    def within(self, limits: RobotLimits) -> np.ndarray:
        """[P] bool: every peak of rollout p within ``limits`` (the module's inequalities)."""
        if tuple(limits.dims) != tuple(self.dims):
            raise ValueError(f"limits of axes {limits.dims} for a trajectory of {self.dims}")
        ok = ((self.low >= limits.workspace[:, 0]) & (self.high <= limits.workspace[:, 1]))
        for name in QUANTITIES:
            ok &= getattr(self, name) <= getattr(limits, name)
        return np.all(ok, axis=1)

    def violations(self, limits: RobotLimits, p: int = 0) -> list[str]:
        """What rollout ``p`` exceeds, one line per quantity and axis (empty: within)."""
        out = []
        for name in QUANTITIES:
            for d, axis in enumerate(self.dims):
                peak, limit = float(getattr(self, name)[p, d]), float(getattr(limits, name)[d])
                if peak > limit:
                    out.append(f"peak {name} of {axis} {peak:.4g} {_UNITS[name]} above its "
                               f"limit {limit:.4g}")
        for d, axis in enumerate(self.dims):
            lo, hi = limits.workspace[d]
            low, high = float(self.low[p, d]), float(self.high[p, d])
            if low < lo or high > hi:
                out.append(f"{axis} spans [{low:.4g}, {high:.4g}] m, outside the workspace "
                           f"[{lo:.4g}, {hi:.4g}] m")
        return out

    def to_dict(self, p: int = 0) -> dict[str, Any]:
        """Rollout ``p`` as JSON: ``{"velocity": {axis: peak}, ..., "workspace": {axis: [low,
        high]}}`` (the shape of :meth:`RobotLimits.to_dict`)."""
        out: dict[str, Any] = {name: dict(zip(self.dims, getattr(self, name)[p].tolist(),
                                              strict=True)) for name in QUANTITIES}
        out["workspace"] = {axis: [float(self.low[p, d]), float(self.high[p, d])]
                            for d, axis in enumerate(self.dims)}
        return out


def peaks(config: DMPConfig, weights: np.ndarray) -> Peaks:
    """Peaks of the rollouts of ``weights`` [P, D, N] (or [D, N]: P = 1) over [0, T].

    Positions x, velocities v and accelerations a come from ``gpdmp.dmp.rollout_states`` (the
    rollout of ``rollout_batch``) at ``config.dt``; the jerk is (a_{t+1} - a_t) / dt
    (module docstring). Non-finite weights or trajectories give infinite peaks (never within).
    """
    w = batch_weights(config, weights)
    with np.errstate(over="ignore", invalid="ignore"):
        states = rollout_states(config, w, config.n_steps)                   # [3, T, P, D]
    # Reduced with time last and contiguous: one copy, then every reduction reads rows. Over
    # time as the product lays it out ([T, P, D], axis 0) the five reductions of one
    # prediction took 207 us against 31 us so (P = 1, T = 1201; equal at P = 100; measured).
    return _peaks_of_states(config, np.ascontiguousarray(states.transpose(2, 3, 0, 1)))


def _peaks_of_states(config: DMPConfig, states: np.ndarray) -> Peaks:
    """`Peaks` of states [P, D, 3 (pos, vel, acc), T], time last and contiguous."""
    with np.errstate(over="ignore", invalid="ignore"):
        pos, acc = states[:, :, 0], states[:, :, 2]
        derivs = np.abs(states[:, :, 1:]).max(axis=-1)                       # [P, D, 2]
        jerk = (np.abs(np.diff(acc, axis=-1)).max(axis=-1) / config.dt if acc.shape[-1] > 1
                else np.zeros(acc.shape[:-1]))
        low, high = pos.min(axis=-1), pos.max(axis=-1)

    def peak(x: np.ndarray) -> np.ndarray:
        return np.where(np.isfinite(x), x, np.inf)

    bad = ~(np.isfinite(low) & np.isfinite(high))
    return Peaks(dims=config.dims, velocity=peak(derivs[..., 0]),
                 acceleration=peak(derivs[..., 1]), jerk=peak(jerk),
                 low=np.where(bad, -np.inf, low), high=np.where(bad, np.inf, high))


def within_limits(config: DMPConfig, weights: np.ndarray, limits: RobotLimits) -> np.ndarray:
    """[P] bool: the rollout of each weight set [P, D, N] (or [D, N]) within ``limits``."""
    return peaks(config, weights).within(limits)
