"""Seeded perturbations of a ball-in-a-cup rollout: what makes the simulated robot imperfect.

Default magnitudes are the level ``S1`` of ``shared/notes/simulation.md``: the calibration on
a prototype in which one learned policy is valid at its own string length only, while
PoWER can still make it robust. Without noise (S0) the 0.37 m policy also worked at 0.36 and
0.38 m, and a narrower cup with more noise (S2) made validity a coin flip for every policy.
Tracking noise is what makes rollouts fail; the other terms make the initial state vary.

Every rollout's draw depends only on ``(seed, index)`` (``gpdmp.streams.draw_rng``: a
fixed-length key, so no two (stream, index) pairs share a draw), and a batch and the same
rollouts run one by one see the same perturbations.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from gpdmp import streams


@dataclasses.dataclass(frozen=True)
class Perturbation:
    """Magnitudes of the perturbations (SI units).

    Parameters
    ----------
    tracking_std : float
        Std (m) of the smooth noise added to the commanded cup position on each axis, as a
        real arm's tracking error; its derivative is added to the commanded velocity.
    tracking_width : float
        Width (s) of the Gaussian bumps the noise is made of: about the arm's bandwidth.
    ramp : float
        The noise fades in over this time (s) so the cup does not jump at t = 0.
    ball_offset_std : float
        Std (m) of the ball's initial displacement along y from its rest point.
    ball_velocity_std : float
        Std (m/s) of the ball's initial velocity on each axis.
    length_jitter : float
        String length is drawn uniformly in ``l +- length_jitter`` (m): a knot, a stretch.
    """

    tracking_std: float = 0.0015
    tracking_width: float = 0.15
    ramp: float = 0.1
    ball_offset_std: float = 0.002
    ball_velocity_std: float = 0.01
    length_jitter: float = 0.002

    def to_dict(self) -> dict:
        """JSON-safe dict of the magnitudes."""
        return dataclasses.asdict(self)


NONE = Perturbation(tracking_std=0.0, ball_offset_std=0.0, ball_velocity_std=0.0,
                    length_jitter=0.0)
S1 = Perturbation()


@dataclasses.dataclass
class Draw:
    """Perturbations of P rollouts of T steps.

    Attributes
    ----------
    pos : ndarray [P, T, 2]
        Added to the commanded cup position (m).
    vel : ndarray [P, T, 2]
        Added to the commanded cup velocity (m/s); the time derivative of ``pos``.
    ball_offset : ndarray [P, 2]
        Initial ball displacement (m) in (y, z) from its rest point under the cup.
    ball_vel : ndarray [P, 2]
        Initial ball velocity (m/s) relative to the cup.
    length_delta : ndarray [P]
        String length change (m).
    """

    pos: np.ndarray
    vel: np.ndarray
    ball_offset: np.ndarray
    ball_vel: np.ndarray
    length_delta: np.ndarray


@functools.lru_cache(maxsize=16)
def _basis(n_steps: int, dt: float, width: float, ramp: float
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Gaussian bumps ``[T, C]``, their time derivatives, the fade-in window and its derivative.

    The bumps are spaced half a width apart and reach two widths past both ends, so the noise
    is stationary over the rollout; they are scaled so that the noise has unit std.
    """
    t = np.arange(n_steps) * dt
    spacing = width / 2
    centres = np.arange(t[0] - 2 * width, t[-1] + 2 * width + spacing, spacing)
    u = (t[:, None] - centres[None, :]) / width
    phi = np.exp(-0.5 * u**2)
    dphi = -u / width * phi
    scale = 1.0 / np.sqrt((phi**2).sum(axis=1).mean())
    # Smoothstep fade-in: the noise and its derivative start at zero.
    s = np.clip(t / ramp, 0.0, 1.0) if ramp > 0 else np.ones_like(t)
    win = s * s * (3 - 2 * s)
    dwin = 6 * s * (1 - s) / ramp if ramp > 0 else np.zeros_like(t)
    return scale * phi, scale * dphi, win, dwin


def draw(p: Perturbation, seed: int, indices: np.ndarray, n_steps: int, dt: float) -> Draw:
    """Draw the perturbations of rollouts ``indices`` of stream ``seed``.

    Parameters
    ----------
    p : Perturbation
        Magnitudes.
    seed : int
        Stream seed.
    indices : ndarray [P] int
        Rollout numbers within the stream; rollout i always gets the same draw.
    n_steps : int
        Steps T per rollout.
    dt : float
        Step (s).

    Returns
    -------
    Draw
    """
    n = len(indices)
    phi, dphi, win, dwin = _basis(int(n_steps), float(dt), p.tracking_width, p.ramp)
    weights = np.zeros((n, phi.shape[1], 2))
    out = Draw(np.zeros((n, n_steps, 2)), np.zeros((n, n_steps, 2)), np.zeros((n, 2)),
               np.zeros((n, 2)), np.zeros(n))
    for row, index in enumerate(indices):
        rng = streams.draw_rng(seed, index)
        weights[row] = p.tracking_std * rng.standard_normal((phi.shape[1], 2))
        out.ball_offset[row, 0] = p.ball_offset_std * rng.standard_normal()
        out.ball_vel[row] = p.ball_velocity_std * rng.standard_normal(2)
        out.length_delta[row] = rng.uniform(-p.length_jitter, p.length_jitter)
    if p.tracking_std > 0:
        # [T, C] @ [P, C, 2] as one BLAS product (einsum here was 30x slower)
        noise = np.matmul(phi[None], weights)
        dnoise = np.matmul(dphi[None], weights)
        out.pos = noise * win[None, :, None]
        out.vel = dnoise * win[None, :, None] + noise * dwin[None, :, None]
    return out
