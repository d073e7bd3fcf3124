"""Discrete Dynamic Movement Primitives (paper eqs. 1-6): imitation, rollout, batched rollout.

Notation (Hazara & Kyrki 2017, Ijspeert et al. 2013), with tau = 1 / T and T the duration (s):

- canonical system (eq. 1):  dz/dt = -tau * alpha_z * z,  so  z(t) = exp(-alpha_z * t / T)
- transform system (eq. 2):  T^2 * x'' = alpha_x * (beta_x * (g - x) - T * x') + f(z)
- forcing term (eqs. 3-4):   f(z) = a * z * sum_n psi_n(z) w_n / sum_n psi_n(z),  a = g - x0
- kernels (eq. 5):           psi_n(z) = exp(-h_n * (z - c_n)^2)

Centres c_n are equally spaced in *time* (t_n = n T / (N - 1)) and mapped to phase; the widths
give every kernel the same temporal width: sigma_n = width_factor * |c_n - c_{n-1}| in phase,
h_n = 1 / (2 sigma_n^2). (The paper's "h_n = 2/3 |c_n - c_{n-1}|" is garbled by its text
conversion; this is our reading, with width_factor = 2/3 by default.)

Start == goal rule: the amplitude a = g - x0 multiplies the forcing term, so with start == goal
the DMP could not move at all and imitation would divide by zero. When |g - x0| < min_amplitude
(default 1 mm) we use a = 1 for that dimension instead (the unscaled forcing term of Pastor et
al. 2009): weights are then in the forcing term's own units, nothing is NaN, and the rule is a
pure function of the configuration, so imitation and rollout always agree.

Integration is exact for a forcing term held constant over each step (zero-order hold of the
linear spring-damper, computed once with a matrix exponential). For fixed start, goal and
duration the trajectory is affine in the weights, x = x0 p + g q + a M w; `rollout_batch`
precomputes the map [p, q, M] once per duration, rate and kernel set and integrates P weight
sets with one matrix product, and ``imitate(method="trajectory")`` fits w by least squares on
that same map.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
import scipy.linalg
import scipy.signal

__all__ = [
    "DMP",
    "BatchTrajectory",
    "DMPConfig",
    "Trajectory",
    "WeightsError",
    "clear_caches",
    "forcing_basis",
    "imitate",
    "IMITATION_METHODS",
    "integrate",
    "parse_weights",
    "rollout_batch",
]

IMITATION_METHODS = ("ridge", "locally_weighted", "trajectory")


@dataclass(frozen=True)
class DMPConfig:
    """Everything about a DMP except its weights.

    Parameters
    ----------
    dims : names of the D dimensions, e.g. ("y", "z").
    duration : T, seconds.
    start, goal : x0 and g per dimension, metres; length D.
    n_kernels : N, kernels per dimension.
    dt : integration step, seconds (the worker uses the simulator's timestep).
    alpha_x, beta_x : transform-system gains; alpha_x = 4 beta_x is critical damping.
    alpha_z : canonical decay; the default ln(100) makes z(T) = 0.01.
    width_factor : kernel width relative to the centre spacing (see module docstring).
    min_amplitude : |g - x0| below this (metres) uses amplitude 1 (start == goal rule).
    """

    dims: tuple[str, ...]
    duration: float
    start: tuple[float, ...]
    goal: tuple[float, ...]
    n_kernels: int = 55
    dt: float = 0.002
    alpha_x: float = 25.0
    beta_x: float = 6.25
    alpha_z: float = field(default=math.log(100.0))
    width_factor: float = 2.0 / 3.0
    min_amplitude: float = 1e-3

    def __post_init__(self) -> None:
        # Normalise sequences to tuples so the config is hashable (it keys the basis cache).
        object.__setattr__(self, "dims", tuple(str(d) for d in self.dims))
        object.__setattr__(self, "start", tuple(float(v) for v in self.start))
        object.__setattr__(self, "goal", tuple(float(v) for v in self.goal))
        d = len(self.dims)
        if d == 0 or len(set(self.dims)) != d:
            raise ValueError(f"dims must be non-empty and unique, got {self.dims}")
        if len(self.start) != d or len(self.goal) != d:
            raise ValueError(f"start and goal need {d} values (one per dim), got "
                             f"{len(self.start)} and {len(self.goal)}")
        if not all(map(math.isfinite, self.start + self.goal)):
            raise ValueError("start and goal must be finite")
        if self.n_kernels < 2:
            raise ValueError(f"n_kernels must be >= 2, got {self.n_kernels}")
        for name in ("duration", "dt", "alpha_x", "beta_x", "alpha_z", "width_factor"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value}")
        if self.dt > self.duration:
            raise ValueError(f"dt ({self.dt}) must not exceed duration ({self.duration})")

    @property
    def n_dims(self) -> int:
        return len(self.dims)

    @property
    def n_steps(self) -> int:
        """Time steps covering [0, duration] inclusive."""
        return int(round(self.duration / self.dt)) + 1

    @property
    def amplitude(self) -> np.ndarray:
        """Forcing-term factor a per dimension, shape [D]: g - x0, or 1 where |g - x0| is tiny."""
        a = np.asarray(self.goal) - np.asarray(self.start)
        return np.where(np.abs(a) < self.min_amplitude, 1.0, a)

    def centres(self) -> np.ndarray:
        """Kernel centres c_n in phase, shape [N]: equally spaced in time over [0, T]."""
        return np.exp(-self.alpha_z * np.linspace(0.0, 1.0, self.n_kernels))

    def widths(self) -> np.ndarray:
        """Kernel widths h_n, shape [N] (module docstring)."""
        c = self.centres()
        spacing = np.abs(np.diff(c))
        spacing = np.concatenate([spacing[:1], spacing])
        return 1.0 / (2.0 * (self.width_factor * spacing) ** 2)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["dims"], d["start"], d["goal"] = list(self.dims), list(self.start), list(self.goal)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> DMPConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown DMP config field(s): {sorted(unknown)}")
        return cls(**d)


@dataclass(frozen=True)
class Trajectory:
    """One rollout: t [T] (s), pos/vel/acc [T, D] (m, m/s, m/s^2)."""

    t: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray


@dataclass(frozen=True)
class BatchTrajectory:
    """P rollouts: t [T], pos/vel/acc [P, T, D]."""

    t: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray

    def __getitem__(self, p: int) -> Trajectory:
        return Trajectory(self.t, self.pos[p], self.vel[p], self.acc[p])


def phase(config: DMPConfig, t: np.ndarray) -> np.ndarray:
    """Canonical phase z(t) = exp(-alpha_z t / T) (eq. 1 solved), shape of t."""
    return np.exp(-config.alpha_z * np.asarray(t) / config.duration)


def kernels(config: DMPConfig, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Phase z [T, 1] and kernel activations psi_n(z_t) [T, N] (eq. 5) on the time grid t [T]."""
    z = phase(config, t)[:, None]
    return z, np.exp(-config.widths() * (z - config.centres()) ** 2)


def forcing_basis(config: DMPConfig, t: np.ndarray) -> np.ndarray:
    """Kernel vector without the amplitude: [G]_tn = psi_n(z_t) z_t / sum_i psi_i(z_t), [T, N]."""
    z, psi = kernels(config, t)
    # Guard the normaliser far past T where every kernel underflows; z -> 0 there anyway.
    return psi * z / np.maximum(psi.sum(axis=1, keepdims=True), 1e-300)


@lru_cache(maxsize=32)
def _zoh_matrices(duration: float, dt: float, alpha_x: float, beta_x: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Exact discretisation of s' = A s + b u, s = [x, v], u held constant over dt.

    Returns (Ad [2, 2], bd [2], arow [2], binv) with acceleration a = arow . s + binv * u.
    """
    k, c, m = alpha_x * beta_x / duration**2, alpha_x / duration, 1.0 / duration**2
    a = np.array([[0.0, 1.0], [-k, -c]])
    # Augmented-matrix trick: expm([[A, b], [0, 0]] dt) = [[Ad, bd], [0, 1]].
    aug = np.zeros((3, 3))
    aug[:2, :2], aug[1, 2] = a, m
    e = scipy.linalg.expm(aug * dt)
    return e[:2, :2], e[:2, 2], a[1], m


def _response_map(config: DMPConfig, n_steps: int) -> np.ndarray:
    """The weight-to-trajectory map, [3 (pos, vel, acc), T, N + 2], read-only.

    It does not depend on the dimensions, start or goal (those enter through its input
    [x0_d, g_d, a_d w_d]), so it is cached per timing and kernel configuration only: every
    demonstration of the same duration and rate shares it.
    """
    c = config
    return _map_for_timing(c.duration, c.dt, c.n_kernels, c.alpha_x, c.beta_x, c.alpha_z,
                           c.width_factor, n_steps)


@lru_cache(maxsize=32)
def _map_for_timing(duration: float, dt: float, n_kernels: int, alpha_x: float, beta_x: float,
                    alpha_z: float, width_factor: float, n_steps: int) -> np.ndarray:
    """``_response_map`` keyed by the fields it depends on.

    Column 0 is the response to x0 = 1, column 1 to g = 1, column 2 + n to kernel n with unit
    weight and amplitude, so for dimension d: state = map @ [x0_d, g_d, a_d w_d].

    The zero-order-hold recursion s_{i+1} = Ad s_i + bd u_i (s_0 = 0) is a second-order linear
    filter of the input u, so every column is one ``scipy.signal.lfilter`` call in C instead of
    a Python loop over T steps (tests check it against ``integrate``). The start column follows
    from the goal one: x0 = g = 1 with f = 0 rests at 1, so start = [1, 0, 0] - goal.
    """
    config = DMPConfig(dims=("x",), duration=duration, start=(0.0,), goal=(0.0,),
                       n_kernels=n_kernels, dt=dt, alpha_x=alpha_x, beta_x=beta_x,
                       alpha_z=alpha_z, width_factor=width_factor)
    t = np.arange(n_steps) * dt
    ad, bd, arow, m = _zoh_matrices(duration, dt, alpha_x, beta_x)
    n = n_kernels
    u = np.empty((n + 1, n_steps))                   # inputs: the g-unit, then every kernel
    u[0] = config.alpha_x * config.beta_x
    u[1:] = forcing_basis(config, t).T
    num, den = scipy.signal.ss2tf(ad, bd[:, None], np.eye(2), np.zeros((2, 1)))
    out = np.empty((3, n + 2, n_steps))
    out[0, 1:] = scipy.signal.lfilter(num[0], den, u, axis=-1)
    out[1, 1:] = scipy.signal.lfilter(num[1], den, u, axis=-1)
    out[2, 1:] = arow[0] * out[0, 1:] + arow[1] * out[1, 1:] + m * u
    out[:, 0] = -out[:, 1]
    out[0, 0] += 1.0
    resp = np.ascontiguousarray(out.transpose(0, 2, 1))
    resp.setflags(write=False)
    return resp


def _linear_responses(config: DMPConfig, n_steps: int
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Unit responses of the transform system on the time grid (views of ``_response_map``).

    Returns (t [T], start_resp [3, T], goal_resp [3, T], kernel_resp [3, T, N]) such that for
    dimension d: state = x0 * start_resp + g * goal_resp + a_d * kernel_resp @ w_d.
    """
    resp = _response_map(config, n_steps)
    return np.arange(n_steps) * config.dt, resp[:, :, 0], resp[:, :, 1], resp[:, :, 2:]


def clear_caches() -> None:
    """Forget every cached response map (benchmarks time the cold path with it)."""
    _map_for_timing.cache_clear()


def rollout_batch(config: DMPConfig, weights: np.ndarray, n_steps: int | None = None
                  ) -> BatchTrajectory:
    """Open-loop rollout of P weight sets at once.

    Parameters
    ----------
    weights : [P, D, N] (or [D, N], treated as P = 1).
    n_steps : time steps T (default ``config.n_steps``); more keeps integrating past the
        duration, where the forcing term decays with z only (docs/core-api.md: large tail
        weights keep pushing for a while; hold the final state if the robot must stop at T).

    Returns
    -------
    BatchTrajectory with pos, vel, acc of shape [P, T, D]. They are views of one array laid
    out [3, T, P, D] (the matrix product's own output), not contiguous per rollout for P > 1:
    transposing it into [P, T, D] order would cost more than the product (core.md).
    """
    w = batch_weights(config, weights)
    n_steps = config.n_steps if n_steps is None else int(n_steps)
    if n_steps < 1:
        raise ValueError(f"n_steps must be >= 1, got {n_steps}")
    states = rollout_states(config, w, n_steps).transpose(0, 2, 1, 3)
    t = np.arange(n_steps) * config.dt
    return BatchTrajectory(t=t, pos=states[0], vel=states[1], acc=states[2])


def batch_weights(config: DMPConfig, weights: np.ndarray) -> np.ndarray:
    """``weights`` [P, D, N] (or [D, N]: P = 1) as a float array [P, D, N]; ValueError naming
    the expected shape otherwise."""
    w = np.asarray(weights, dtype=float)
    if w.ndim == 2:
        w = w[None]
    expected = (config.n_dims, config.n_kernels)
    if w.ndim != 3 or w.shape[1:] != expected:
        raise ValueError(f"weights must have shape [P, {expected[0]}, {expected[1]}], "
                         f"got {list(np.shape(weights))}")
    return w


def rollout_states(config: DMPConfig, weights: np.ndarray, n_steps: int) -> np.ndarray:
    """The states of P rollouts, [3 (pos, vel, acc), T, P, D], contiguous in that order.

    ``weights`` [P, D, N], checked by the caller. The layout is the matrix product's own: a
    reduction over time (a peak, gpdmp.safety) reads it contiguously, where the [P, T, D] views
    of `rollout_batch` are strided.
    """
    resp = _response_map(config, n_steps)                                  # [3, T, N + 2]
    n_p, n_d, n_k = weights.shape
    inputs = np.empty((n_p, n_d, n_k + 2))                 # [x0_d, g_d, a_d w_d] per rollout
    inputs[:, :, 0], inputs[:, :, 1] = config.start, config.goal
    np.multiply(weights, config.amplitude[None, :, None], out=inputs[:, :, 2:])
    # One BLAS product [3T, N + 2] @ [N + 2, P*D]: the whole batch, free response included.
    return (resp.reshape(-1, n_k + 2) @ inputs.reshape(-1, n_k + 2).T
            ).reshape(3, n_steps, n_p, n_d)


def integrate(config: DMPConfig, weights: np.ndarray, n_steps: int | None = None) -> Trajectory:
    """Step-by-step integration of one DMP, weights [D, N] -> Trajectory [T, D].

    The reference the linear-map rollout is checked against (tests) and measured against
    (benchmarks): it evaluates the canonical phase and the forcing term at every step and
    advances the transform system with the same zero-order-hold step, without precomputation.
    """
    w = np.asarray(weights, dtype=float)
    n_steps = config.n_steps if n_steps is None else int(n_steps)
    ad, bd, arow, m = _zoh_matrices(config.duration, config.dt, config.alpha_x, config.beta_x)
    c, h = config.centres(), config.widths()
    x0, g, amp = np.asarray(config.start), np.asarray(config.goal), config.amplitude
    k = config.alpha_x * config.beta_x
    s = np.stack([x0, np.zeros_like(x0)])                                   # [2, D]
    pos, vel, acc = (np.empty((n_steps, config.n_dims)) for _ in range(3))
    for i in range(n_steps):
        z = math.exp(-config.alpha_z * i * config.dt / config.duration)
        psi = np.exp(-h * (z - c) ** 2)
        u = k * g + amp * z * (w @ psi) / max(psi.sum(), 1e-300)            # [D]
        pos[i], vel[i] = s
        acc[i] = arow @ s + m * u
        s = ad @ s + np.outer(bd, u)
    return Trajectory(t=np.arange(n_steps) * config.dt, pos=pos, vel=vel, acc=acc)


class WeightsError(ValueError):
    """Weights that do not fit a DMP config: ``loc`` is the entry below the weights, ``(dim,)``
    or ``(dim, index)`` (empty for the whole), ``reason`` what is wrong, ``value`` the input."""

    def __init__(self, loc: tuple[str | int, ...], reason: str, value: Any = None) -> None:
        super().__init__("weights" + "".join(f"[{k!r}]" for k in loc) + f": {reason}")
        self.loc, self.reason, self.value = loc, reason, value


def parse_weights(config: DMPConfig, weights: Any) -> np.ndarray:
    """Weights as JSON holds them -> [D, N] floats in ``config.dims`` order.

    ``weights`` is ``{dim: N numbers}`` with exactly the config's dims (what `DMP.to_dict`
    writes) or a list of D such rows in dims order. Each value must be a number (int or float;
    not a bool or a string, which numpy would convert) and finite. The first entry that is not
    raises `WeightsError` (a ValueError) naming it.
    """
    dims, n = config.dims, config.n_kernels
    if isinstance(weights, Mapping):
        extra = sorted(str(k) for k in weights if k not in dims)
        if extra:
            raise WeightsError((extra[0],), f"unknown dimension; the dims are {list(dims)}")
        for dim in dims:
            if dim not in weights:
                raise WeightsError((dim,), "dimension is missing")
        rows = [weights[dim] for dim in dims]
    elif isinstance(weights, Sequence | np.ndarray) and not isinstance(weights, str | bytes):
        if len(weights) != len(dims):
            raise WeightsError((), f"expected {len(dims)} rows (dims {list(dims)}), "
                               f"got {len(weights)}")
        rows = list(weights)
    else:
        raise WeightsError((), f"expected an object of the dims {list(dims)}", weights)
    out = np.empty((len(dims), n))
    for d, (dim, row) in enumerate(zip(dims, rows, strict=True)):
        values = row.tolist() if isinstance(row, np.ndarray) else row
        if not isinstance(values, list | tuple):
            raise WeightsError((dim,), f"expected a list of {n} numbers", row)
        if len(values) != n:
            raise WeightsError((dim,), f"expected {n} weights, got {len(values)}")
        for i, w in enumerate(values):
            if isinstance(w, bool) or not isinstance(w, int | float):
                raise WeightsError((dim, i), "must be a number", w)
        try:
            out[d] = values
        except OverflowError:  # an int beyond float's range
            out[d] = [w if abs(w) <= sys.float_info.max else math.inf for w in values]
        bad = np.flatnonzero(~np.isfinite(out[d]))
        if bad.size:
            raise WeightsError((dim, int(bad[0])), "must be finite", values[bad[0]])
    return out


class DMP:
    """A DMP: configuration plus weights [D, N]."""

    def __init__(self, config: DMPConfig, weights: np.ndarray) -> None:
        w = np.array(weights, dtype=float)
        if w.shape != (config.n_dims, config.n_kernels):
            raise ValueError(f"weights must have shape [{config.n_dims}, {config.n_kernels}], "
                             f"got {list(w.shape)}")
        if not np.all(np.isfinite(w)):
            raise ValueError("weights must be finite")
        self.config = config
        self.weights = w

    def rollout(self, n_steps: int | None = None) -> Trajectory:
        """Open-loop integration: t [T], pos/vel/acc [T, D]."""
        return rollout_batch(self.config, self.weights[None], n_steps)[0]

    def to_dict(self) -> dict[str, Any]:
        return {"config": self.config.to_dict(),
                "weights": {d: self.weights[i].tolist() for i, d in enumerate(self.config.dims)}}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> DMP:
        config = DMPConfig.from_dict(d["config"])
        return cls(config, parse_weights(config, d["weights"]))

    def to_json(self) -> str:
        return json.dumps(self.to_dict())

    @classmethod
    def from_json(cls, s: str) -> DMP:
        return cls.from_dict(json.loads(s))

    def __repr__(self) -> str:
        c = self.config
        return f"DMP(dims={c.dims}, n_kernels={c.n_kernels}, duration={c.duration})"


def forcing_target(config: DMPConfig, pos: np.ndarray, vel: np.ndarray,
                   acc: np.ndarray) -> np.ndarray:
    """f_ref / a from a demonstration (eq. 2 solved for f), shape [T, D]."""
    tt = config.duration
    g = np.asarray(config.goal)
    f = tt**2 * acc - config.alpha_x * (config.beta_x * (g - pos) - tt * vel)
    return f / config.amplitude


def imitate(t: np.ndarray, pos: np.ndarray, *, dims: tuple[str, ...] | list[str],
            vel: np.ndarray | None = None, acc: np.ndarray | None = None,
            method: str = "ridge", regularization: float = 1e-10, **config_kwargs: Any) -> DMP:
    """Fit DMP weights to one demonstration.

    Parameters
    ----------
    t : [T] time stamps, seconds, increasing (need not start at 0).
    pos : [T, D] positions, metres. vel, acc : [T, D], derived with second-order finite
        differences (``np.gradient``) when not given; only the forcing-term methods use them.
    method : one of ``IMITATION_METHODS``.

        - ``"ridge"`` (default) fits the forcing term: with G [T, N] the normalised kernels
          (``forcing_basis``) and F [T, D] = f_ref / a from eq. 2 solved for f
          (``forcing_target``), min_w ||G w_d - F_d||^2 + lambda ||w_d||^2 per dimension,
          all kernels jointly, lambda = regularization * ||G||_F^2 / N.
        - ``"locally_weighted"`` is eq. 6, one weighted regression per kernel,
          w_n = (Z^T Psi_n Z)^-1 Z^T Psi_n f_ref; it ignores that neighbouring kernels overlap.
        - ``"trajectory"`` fits the positions the rollout produces. For fixed start, goal and
          duration the rollout is affine in the weights (module docstring):
          x_d = x0_d p + g_d q + a_d M w_d, with p, q [T] the start and goal unit responses
          and M [T, N] the kernels' unit position responses of this integrator on the DMP's
          time grid; so per dimension min_w ||a_d M w_d - r_d||^2 + a_d^2 lambda ||w_d||^2 with
          r_d = x_d - x0_d p - g_d q and lambda = regularization * ||M||_F^2 / N, solved as
          one least-squares problem [M; sqrt(lambda) I] w_d = [r_d / a_d; 0] (LAPACK gelsy,
          not the normal equations, which would square cond(M), reported in
          benchmarks/results/core.md). It needs no derivatives of the demonstration and
          accounts for the discretisation exactly; pos is linearly interpolated onto the
          grid t_i = i * dt when the demonstration is sampled otherwise.

        The default stays ``"ridge"`` because the worker's demonstration and every simulation
        result were made with it; benchmarks/results/core.md compares the three (RMSE, fit time,
        weight norm, PoWER from each).
    regularization : relative ridge penalty (see lambda above); 0 is plain least squares.
    config_kwargs : other ``DMPConfig`` fields (n_kernels, dt, gains...); start, goal and duration
        come from the demonstration; dt defaults to the demonstration's mean step.

    Returns
    -------
    DMP with weights [D, N].
    """
    t = np.asarray(t, dtype=float)
    pos = np.asarray(pos, dtype=float)
    if pos.ndim == 1:
        pos = pos[:, None]
    if t.ndim != 1 or pos.shape[0] != t.shape[0] or t.shape[0] < 3:
        raise ValueError(f"need t [T] and pos [T, D] with T >= 3, got {t.shape} and {pos.shape}")
    if np.any(np.diff(t) <= 0):
        raise ValueError("time stamps must be strictly increasing")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(pos))):
        raise ValueError("demonstration must be finite")
    if method not in IMITATION_METHODS:
        raise ValueError(f"unknown imitation method {method!r}; use one of {IMITATION_METHODS}")
    if not (math.isfinite(regularization) and regularization >= 0):
        raise ValueError(f"regularization must be finite and >= 0, got {regularization}")
    t = t - t[0]
    config_kwargs.setdefault("dt", float(np.mean(np.diff(t))))
    config = DMPConfig(dims=tuple(dims), duration=float(t[-1]), start=tuple(pos[0]),
                       goal=tuple(pos[-1]), **config_kwargs)
    if pos.shape[1] != config.n_dims:
        raise ValueError(f"pos has {pos.shape[1]} columns but dims has {config.n_dims}")
    if method == "trajectory":
        return DMP(config, _fit_trajectory(config, t, pos, regularization))
    vel = np.gradient(pos, t, axis=0, edge_order=2) if vel is None else np.asarray(vel, float)
    acc = np.gradient(vel, t, axis=0, edge_order=2) if acc is None else np.asarray(acc, float)
    target = forcing_target(config, pos, vel, acc)                 # [T, D]
    basis = forcing_basis(config, t)                               # [T, N]
    if method == "ridge":
        gram = basis.T @ basis
        lam = regularization * np.trace(gram) / config.n_kernels
        weights = scipy.linalg.solve(gram + lam * np.eye(config.n_kernels), basis.T @ target,
                                     assume_a="pos").T
    else:  # locally_weighted
        z, psi = kernels(config, t)                                    # [T, 1], [T, N]
        weights = ((psi * z).T @ target / (psi * z**2).sum(axis=0)[:, None]).T
    return DMP(config, weights)


def _fit_trajectory(config: DMPConfig, t: np.ndarray, pos: np.ndarray,
                    regularization: float) -> np.ndarray:
    """Weights [D, N] of ``imitate(method="trajectory")``: t [T'] from 0, pos [T', D].

    Dividing dimension d's problem by a_d^2 leaves min_w ||M w - r_d / a_d||^2 + lambda ||w||^2
    with the same M and lambda for every dimension: one least-squares solve of the stacked
    system [M; sqrt(lambda) I] w = [r / a; 0] with D right-hand sides (QR with column pivoting,
    LAPACK gelsy; never the normal equations, which would square cond(M)).
    """
    _, r_start, r_goal, r_kernel = _linear_responses(config, config.n_steps)
    grid = np.arange(config.n_steps) * config.dt
    if grid.shape != t.shape or not np.allclose(grid, t, rtol=0, atol=1e-9):
        pos = np.stack([np.interp(grid, t, pos[:, d]) for d in range(config.n_dims)], axis=1)
    x0, g = np.asarray(config.start), np.asarray(config.goal)
    residual = (pos - r_start[0][:, None] * x0 - r_goal[0][:, None] * g) / config.amplitude
    n = config.n_kernels
    m = r_kernel[0]                                                            # [T, N]
    lam = regularization * float(np.sum(m**2)) / n
    design = np.vstack([m, math.sqrt(lam) * np.eye(n)])                       # [T + N, N]
    rhs = np.vstack([residual, np.zeros((n, config.n_dims))])                 # [T + N, D]
    return scipy.linalg.lstsq(design, rhs, lapack_driver="gelsy")[0].T
