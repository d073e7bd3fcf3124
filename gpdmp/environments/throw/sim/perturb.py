"""Perturbed throws: what differs between two executions of the same DMP on the robot.

- Tracking noise: a smooth random offset of the commanded hand position (Gaussian bumps
  ``tracking_width`` wide, std ``tracking_std``, faded in over ``ramp``), its derivative added
  to the commanded velocity.
- Release-time jitter: the grip opens ``release_jitter`` steps early or late at most (uniform
  integer), so the ball leaves a little before or after the nominal release.
- Ball mass and drag: the ball's mass times a factor uniform in ``1 +- mass_jitter``, the air
  density (MuJoCo's drag) times a factor uniform in ``1 +- drag_jitter``.

Every draw depends on (stream, rollout index) only: ``gpdmp.streams.draw_rng(seed, index)``, a
fixed-length key, so no two (stream, index) pairs share a draw.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from gpdmp import streams


@dataclasses.dataclass(frozen=True)
class Perturbation:
    """Magnitudes of the perturbations (SI units)."""

    tracking_std: float = 0.0015   # m
    tracking_width: float = 0.1    # s
    ramp: float = 0.1              # s
    release_jitter: int = 2        # steps (2 ms each): +- 4 ms
    mass_jitter: float = 0.1       # relative
    drag_jitter: float = 0.3       # relative

    def __post_init__(self) -> None:
        for name in ("tracking_std", "tracking_width", "ramp", "mass_jitter", "drag_jitter"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must not be negative")
        if self.release_jitter < 0 or self.mass_jitter >= 1 or self.drag_jitter > 1:
            raise ValueError("release_jitter >= 0, mass_jitter < 1 and drag_jitter <= 1")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


NONE = Perturbation(tracking_std=0.0, release_jitter=0, mass_jitter=0.0, drag_jitter=0.0)
DEFAULT = Perturbation()


@dataclasses.dataclass
class Draw:
    """Perturbations of P rollouts of T steps.

    Attributes
    ----------
    pos, vel : ndarray [P, T, 2]
        Added to the commanded hand position (m) and velocity (m/s).
    release_shift : ndarray [P] int
        Steps the release comes late (negative: early).
    mass_factor, drag_factor : ndarray [P]
        Factors on the ball's mass and on the air density.
    """

    pos: np.ndarray
    vel: np.ndarray
    release_shift: np.ndarray
    mass_factor: np.ndarray
    drag_factor: np.ndarray


@functools.lru_cache(maxsize=8)
def _basis(n_steps: int, dt: float, width: float, ramp: float
           ) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian bumps ``[T, C]`` scaled to unit std, times a smoothstep fade-in, and their time
    derivatives ``[T, C]``."""
    t = np.arange(n_steps) * dt
    spacing = width / 2
    centres = np.arange(t[0] - 2 * width, t[-1] + 2 * width + spacing, spacing)
    u = (t[:, None] - centres[None, :]) / width
    phi = np.exp(-0.5 * u**2)
    dphi = -u / width * phi
    scale = 1.0 / np.sqrt((phi**2).sum(axis=1).mean())
    s = np.clip(t / ramp, 0.0, 1.0) if ramp > 0 else np.ones_like(t)
    win = (s * s * (3 - 2 * s))[:, None]
    dwin = (6 * s * (1 - s) / ramp if ramp > 0 else np.zeros_like(t))[:, None]
    return scale * phi * win, scale * (dphi * win + phi * dwin)


def draw(p: Perturbation, seed: int, indices: np.ndarray, n_steps: int, dt: float) -> Draw:
    """The perturbations of rollouts ``indices [P]`` of stream ``seed``, T = ``n_steps``."""
    n = len(indices)
    phi, dphi = _basis(int(n_steps), float(dt), p.tracking_width, p.ramp)
    coef = np.zeros((n, phi.shape[1], 2))
    out = Draw(np.zeros((n, n_steps, 2)), np.zeros((n, n_steps, 2)), np.zeros(n, dtype=int),
               np.ones(n), np.ones(n))
    for row, index in enumerate(indices):
        rng = streams.draw_rng(seed, index)
        coef[row] = p.tracking_std * rng.standard_normal((phi.shape[1], 2))
        out.release_shift[row] = rng.integers(-p.release_jitter, p.release_jitter + 1)
        out.mass_factor[row] = 1 + rng.uniform(-p.mass_jitter, p.mass_jitter)
        out.drag_factor[row] = 1 + rng.uniform(-p.drag_jitter, p.drag_jitter)
    if p.tracking_std > 0:
        out.pos = np.matmul(phi[None], coef)       # [T, C] @ [P, C, 2]
        out.vel = np.matmul(dphi[None], coef)
    return out
