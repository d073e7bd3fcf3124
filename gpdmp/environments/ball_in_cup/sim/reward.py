"""Reward (paper eq. 28) and success test of ball-in-a-cup, on ball and rim traces.

Pure numpy on arrays ``[P, T, 3]`` (world positions in metres, one row per sim step), so they
can be tested on constructed trajectories without a simulator.
"""

from __future__ import annotations

import numpy as np

ALPHA = 100.0  # eq. 28 scaling (1/m^2), the paper's value
SETTLE_FRACTION = 0.1  # success looks at the last 10 % of the rollout


def crossing(ball: np.ndarray, rim: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First downward crossing of the rim plane, interpolated linearly between steps.

    Parameters
    ----------
    ball, rim : ndarray [P, T, 3]
        Ball centre and rim centre positions (m), x out of plane, z up.

    Returns
    -------
    crossed : ndarray [P] bool
        Whether the ball went from above the rim plane (h > 0) to on/below it (h <= 0).
    t_c : ndarray [P]
        Fractional step index of the first such crossing (NaN if none).
    d : ndarray [P]
        Horizontal ball-rim distance (m) at the crossing (NaN if none).
    """
    h = ball[..., 2] - rim[..., 2]  # [P, T] height of the ball centre above the rim plane
    down = (h[:, :-1] > 0) & (h[:, 1:] <= 0)  # [P, T-1] crossings from step k to k+1
    crossed = down.any(axis=1)
    k = np.argmax(down, axis=1)  # first True (0 when none; masked below)
    rows = np.arange(h.shape[0])
    h0, h1 = h[rows, k], h[rows, k + 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        a = np.where(crossed, h0 / (h0 - h1), np.nan)  # in (0, 1]
    rel = ball[..., :2] - rim[..., :2]  # [P, T, 2] horizontal offset (x, y)
    rel_c = rel[rows, k] + a[:, None] * (rel[rows, k + 1] - rel[rows, k])
    d = np.where(crossed, np.linalg.norm(rel_c, axis=1), np.nan)
    t_c = np.where(crossed, k + a, np.nan)
    return crossed, t_c, d


def reward(ball: np.ndarray, rim: np.ndarray, alpha: float = ALPHA) -> np.ndarray:
    """Paper eq. 28: ``exp(-alpha d^2)`` at the first downward rim crossing, else 0 [P].

    A ball that never rises above the rim gets 0; so does one that rises and never comes
    back down through the rim plane within the rollout (no t_c exists). Arguments as
    :func:`score`.
    """
    crossed, _, d = crossing(ball, rim)
    return _reward(crossed, d, alpha)


def _reward(crossed: np.ndarray, d: np.ndarray, alpha: float) -> np.ndarray:
    """Eq. 28 from the crossing flags [P] and horizontal distances d [P] (m)."""
    return np.where(crossed, np.exp(-alpha * np.nan_to_num(d) ** 2), 0.0)


def score(ball: np.ndarray, rim: np.ndarray, half_width: float, depth: float,
          alpha: float = ALPHA, fraction: float = SETTLE_FRACTION
          ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`reward` and :func:`success` together, finding the rim crossing once.

    Parameters
    ----------
    ball, rim : ndarray [P, T, 3]
        Ball and rim positions (m).
    half_width, depth : float
        Inner half-width and depth of the cup (m).
    alpha : float
        Eq. 28 scaling (1/m^2).
    fraction : float
        Fraction of the steps at the end that must all be inside for a success.

    Returns
    -------
    returns : ndarray [P]
        Eq. 28 returns in [0, 1].
    successes : ndarray [P] bool
    """
    crossed, _, d = crossing(ball, rim)
    n_end = max(1, int(round(fraction * ball.shape[1])))
    settled = inside(ball[:, -n_end:], rim[:, -n_end:], half_width, depth).all(axis=1)
    return _reward(crossed, d, alpha), settled & crossed


def inside(ball: np.ndarray, rim: np.ndarray, half_width: float, depth: float) -> np.ndarray:
    """Whether the ball centre is inside the cup [P, T]: ``|dy| < half_width`` and
    ``-depth < h < 0``. Arguments as :func:`score`."""
    h = ball[..., 2] - rim[..., 2]
    dy = ball[..., 1] - rim[..., 1]
    return (np.abs(dy) < half_width) & (h < 0) & (h > -depth)


def success(ball: np.ndarray, rim: np.ndarray, half_width: float, depth: float,
            fraction: float = SETTLE_FRACTION) -> np.ndarray:
    """Ball inside the cup for the whole last ``fraction`` of the rollout, having got there
    over the rim (a downward rim crossing happened: a ball cannot be in the cup otherwise, so
    this only rules out simulation artefacts such as tunnelling through the floor) [P] bool.
    Arguments as :func:`score`."""
    return score(ball, rim, half_width, depth, fraction=fraction)[1]
