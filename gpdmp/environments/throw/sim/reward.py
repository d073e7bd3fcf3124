"""Reward and success test of the throw, on ball traces.

Pure numpy on ball centres ``[P, T, 2]`` (x, z in metres, one row per sim step) and the rim
centre ``(distance, height)``, so they can be checked on constructed flights without a
simulator. Only the flight counts: steps from the release on (``start``, per rollout).

Reward (in [0, 1]): ``exp(-ALPHA d^2)`` with d the horizontal distance (m) from the ball centre
to the rim centre where the ball's lowest point first comes down through the rim plane (its
centre through z = height + radius) after its release. Nothing of the basket reaches above the
rim plane, so that crossing is still free flight: the reward is smooth in the throw. (Measured
at the centre's crossing of the rim plane itself, a ball landing on the near wall's top rolled
off either side, and every throw 8-20 cm short scored the same 0.33: a plateau PoWER could not
climb.) A throw that never gets that high has no such crossing, and d is then its closest
approach to the rim centre (shaped: a throw falling short still tells the learner how short).
``ALPHA`` = 50 / m^2 gives 0.61 at 10 cm, 0.14 at 20 cm.

Success: the ball centre inside the basket (``|x - distance| < half_width``, ``height - depth <
z < height``) for the whole last ``SETTLE_FRACTION`` of the rollout, having come down through
the rim plane.
"""

from __future__ import annotations

import numpy as np

ALPHA = 50.0            # 1/m^2
SETTLE_FRACTION = 0.1   # success looks at the last 10 % of the rollout


def crossing(ball: np.ndarray, rim: np.ndarray, start: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First downward crossing of the rim plane at or after step ``start``, interpolated.

    Parameters
    ----------
    ball : ndarray [P, T, 2]
        Ball centre (x, z) in m.
    rim : ndarray [2]
        Rim centre (distance, height) in m.
    start : ndarray [P] int
        Release step of each rollout.

    Returns
    -------
    crossed : ndarray [P] bool
    t_c : ndarray [P]
        Fractional step of the crossing (NaN if none).
    dx : ndarray [P]
        Signed horizontal offset x - distance (m) at the crossing (NaN if none).
    """
    h = ball[..., 1] - rim[1]                                    # [P, T] above the rim plane
    steps = np.arange(h.shape[1] - 1)
    down = (h[:, :-1] > 0) & (h[:, 1:] <= 0) & (steps[None, :] >= np.asarray(start)[:, None])
    crossed = down.any(axis=1)
    k = np.argmax(down, axis=1)
    rows = np.arange(h.shape[0])
    h0, h1 = h[rows, k], h[rows, k + 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        a = np.where(crossed, h0 / (h0 - h1), np.nan)
    x0, x1 = ball[rows, k, 0], ball[rows, k + 1, 0]
    dx = np.where(crossed, x0 + a * (x1 - x0) - rim[0], np.nan)
    return crossed, np.where(crossed, k + a, np.nan), dx


def closest(ball: np.ndarray, rim: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Closest approach (m) of the ball centre to the rim centre from step ``start`` on [P]."""
    d = np.linalg.norm(ball - np.asarray(rim)[None, None, :], axis=2)      # [P, T]
    after = np.arange(d.shape[1])[None, :] >= np.asarray(start)[:, None]
    return np.where(after, d, np.inf).min(axis=1)


def inside(ball: np.ndarray, rim: np.ndarray, half_width: float, depth: float) -> np.ndarray:
    """Whether the ball centre is inside the basket [P, T]."""
    dx = ball[..., 0] - rim[0]
    h = ball[..., 1] - rim[1]
    return (np.abs(dx) < half_width) & (h < 0) & (h > -depth)


def score(ball: np.ndarray, rim: np.ndarray, start: np.ndarray, half_width: float,
          depth: float, radius: float, alpha: float = ALPHA, fraction: float = SETTLE_FRACTION
          ) -> tuple[np.ndarray, np.ndarray]:
    """Returns [P] in [0, 1] and successes [P] bool (module docstring). ``radius``: the ball's
    (m); other arguments as :func:`crossing` and :func:`inside`."""
    rim = np.asarray(rim, dtype=float)
    crossed, _, dx = crossing(ball, rim + np.array([0.0, radius]), start)
    d = np.where(crossed, np.nan_to_num(dx), closest(ball, rim, start))
    n_end = max(1, int(round(fraction * ball.shape[1])))
    settled = inside(ball[:, -n_end:], rim, half_width, depth).all(axis=1)
    return np.exp(-alpha * d**2), settled & crossed
