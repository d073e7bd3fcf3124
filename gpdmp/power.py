"""PoWER policy search with smooth correlated exploration (paper Algorithm 1, eqs. 25-27).

Policy parameters theta [D, N] are DMP weights. Exploration per dimension d:
eps_d ~ N(0, gamma_d * beta * R^-1), with the control-cost matrix R = sum_j h_j A_j^T A_j
(eq. 25) built from finite-difference matrices A_j of shape [(N + j), N] that include the
boundary rows of eq. 26 (without them R is singular). With the paper's h_2 = 1 the noise is
smooth and small at both ends of the motion (diag R^-1 ~ 0.9 at the ends, ~965 mid-way for
N = 55). Samples are drawn through the banded Cholesky factor R = U^T U: eps = U^-1 xi,
xi ~ N(0, I), so cov(eps) = R^-1 without ever forming R^-1.

beta (eq. 27) = 1 / sum_i r_i^2 over the importance-sampled (best n) rollouts, capped at
``beta_max`` (default 1): the sum is 0 while no rollout scores, and small sums would otherwise
blow the noise up. So gamma is the exploration scale while returns are low and the noise shrinks
as the best returns approach 1 (with 10 kept returns of 1, beta = 0.1).

Update (Kober & Peters): keep the best ``n_best`` rollouts of all so far, take each one's
epsilon relative to the CURRENT mean, theta += sum_j eps_j r_j / sum_j r_j. While every kept
return is 0 the update is skipped (it would be 0/0) and exploration continues around theta.

Admissible samples (the safety gate, gpdmp.safety): with ``admissible`` given, a sample it
refuses is never evaluated (on a robot: never executed) and is drawn again from the same
distribution; such samples are counted (``PowerResult.skipped``), not as rollouts. The update
is a convex combination of evaluated samples (theta + sum_j r_j (theta_j - theta) / sum_j r_j
= sum_j r_j theta_j / sum_j r_j), so when the admissible set is convex (the robot's limits
are) and theta0 and every evaluated sample lie in it, every mean does too. Without
``admissible``, or when every sample is admissible, the draws are exactly those of before.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from gpdmp import streams
from gpdmp.constants import MAX_ROLLOUTS
from gpdmp.dmp import DMPConfig, _linear_responses

__all__ = ["CorrelatedNoise", "PowerConfig", "PowerResult", "control_cost",
           "exploration_gamma", "finite_difference", "power"]


def finite_difference(n: int, order: int) -> np.ndarray:
    """Finite-difference matrix A_j with boundary rows, [(n + order), n] (eq. 26 for order 2).

    Row i is the order-th difference stencil placed so that it covers the zero-padded sequence
    (..., 0, w_0, ..., w_{n-1}, 0, ...): for order 2 the first rows are [1, 0, ...] and
    [-2, 1, 0, ...], the last [..., 0, 1, -2] and [..., 0, 1].
    """
    if order < 1:
        raise ValueError("order must be >= 1")
    stencil = np.array([math.comb(order, k) * (-1) ** (order - k) for k in range(order + 1)],
                       dtype=float)
    a = np.zeros((n + order, n))
    for i in range(n + order):
        for k, c in enumerate(stencil):
            col = i - order + k
            if 0 <= col < n:
                a[i, col] = c
    return a


def control_cost(n: int, h: Sequence[float] = (0.0, 1.0)) -> np.ndarray:
    """R = sum_j h_j A_j^T A_j (eq. 25), [n, n]; h[j-1] weighs the j-th difference."""
    r = np.zeros((n, n))
    for j, hj in enumerate(h, start=1):
        if hj:
            a = finite_difference(n, j)
            r += hj * a.T @ a
    return r


class CorrelatedNoise:
    """Sampler of eps ~ N(0, scale * R^-1) through the banded Cholesky factor of R.

    Parameters
    ----------
    n : N, the length of one parameter vector.
    h : finite-difference weights (h_1, h_2, ...); the paper uses h = (0, 1).
    """

    def __init__(self, n: int, h: Sequence[float] = (0.0, 1.0)) -> None:
        self.n = n
        self.h = tuple(h)
        r = control_cost(n, self.h)
        self.bandwidth = max(j for j, hj in enumerate(self.h, start=1) if hj)
        u = self.bandwidth
        # Upper banded storage: ab[u + i - j, j] = R[i, j] for i <= j.
        ab = np.zeros((u + 1, n))
        for k in range(u + 1):
            ab[u - k, k:] = np.diagonal(r, k)
        self._chol = scipy.linalg.cholesky_banded(ab, lower=False)    # R = U^T U

    def sample(self, rng: np.random.Generator, size: int, scale: float = 1.0) -> np.ndarray:
        """`size` independent draws, [size, N], each with covariance scale * R^-1."""
        xi = rng.standard_normal((self.n, size))
        eps = scipy.linalg.solve_banded((0, self.bandwidth), self._chol, xi)   # U eps = xi
        return math.sqrt(scale) * eps.T

    def covariance(self) -> np.ndarray:
        """R^-1 [N, N] (for tests and calibration only; the sampler never forms it)."""
        return scipy.linalg.cho_solve_banded((self._chol, False), np.eye(self.n))


def exploration_gamma(config: DMPConfig, position_std: float,
                      h: Sequence[float] = (0.0, 1.0)) -> np.ndarray:
    """gamma per dimension, [D], so that with beta = 1 the largest std over time of the DMP
    position caused by exploration noise equals ``position_std`` (metres).

    Position noise of dimension d is a_d * M eps (M the kernel-to-position map of
    gpdmp.dmp), so its variance at step t is gamma_d * a_d^2 * [M R^-1 M^T]_tt.
    """
    if not position_std > 0:
        raise ValueError("position_std must be positive")
    _, _, _, resp = _linear_responses(config, config.n_steps)
    m = resp[0]                                                        # [T, N]
    cov = CorrelatedNoise(config.n_kernels, h).covariance()
    var_unit = np.max(np.einsum("tn,nk,tk->t", m, cov, m))
    return position_std**2 / (var_unit * config.amplitude**2)


@dataclass(frozen=True)
class PowerConfig:
    """PoWER settings.

    n_initial : rollouts sampled around the initial policy before the first update (paper: 11).
    n_best : rollouts kept by importance sampling. batch_size : rollouts per later iteration
    (paper: 1). max_rollouts : hard cap on exploration rollouts. gamma : exploration scale, a
    float or one per dimension. beta_max : cap of eq. 27's beta. h : finite-difference weights.
    tol, patience : converged when for ``patience`` consecutive updates the mean moved by less
    than ``tol`` times its exploration std (sqrt(gamma beta max diag R^-1)), i.e. exploration
    no longer finds anything better; 0 patience disables it.
    final_evaluation : evaluate the final mean once more with `evaluate` (no exploration
    noise); a caller whose `evaluate` is noisy for other reasons (a perturbed robot) and who
    judges the final policy itself turns it off, and `final_return` is then NaN.
    max_skipped : with ``admissible``, learning ends (``stopped_by = "skipped"``) once this many
    samples have been refused: exploration that keeps leaving the admissible set.
    """

    n_initial: int = 11
    n_best: int = 10
    batch_size: int = 1
    max_rollouts: int = MAX_ROLLOUTS
    gamma: float | tuple[float, ...] = 1.0
    beta_max: float = 1.0
    h: tuple[float, ...] = (0.0, 1.0)
    tol: float = 1e-3
    patience: int = 20
    final_evaluation: bool = True
    max_skipped: int = 10_000

    def __post_init__(self) -> None:
        for name in ("n_initial", "n_best", "batch_size", "max_rollouts", "max_skipped"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1")
        if np.any(np.asarray(self.gamma, float) <= 0):
            raise ValueError("gamma must be positive")


@dataclass
class PowerResult:
    """theta [D, N]; final_return of theta without exploration noise (NaN if
    ``final_evaluation`` is off); n_rollouts exploration rollouts used (the final evaluation
    not included); curve rows (rollout index, return, best so
    far); converged: stopped by the convergence test or by `stop`, not by max_rollouts;
    skipped: samples refused by ``admissible`` (never evaluated, not rollouts)."""

    theta: np.ndarray
    final_return: float
    n_rollouts: int
    curve: list[tuple[int, float, float]] = field(default_factory=list)
    converged: bool = False
    stopped_by: str = "max_rollouts"
    skipped: int = 0


def power(evaluate: Callable[[np.ndarray], np.ndarray], theta0: np.ndarray,
          config: PowerConfig | None = None, seed: int = 0,
          callback: Callable[[dict], None] | None = None,
          stop: Callable[[np.ndarray], bool] | None = None,
          admissible: Callable[[np.ndarray], np.ndarray] | None = None) -> PowerResult:
    """Run PoWER from theta0 [D, N].

    Parameters
    ----------
    evaluate : weights [P, D, N] -> returns [P], each >= 0 (e.g. eq. 28's reward).
    callback : called after each evaluated batch with {"rollouts", "returns", "best",
        "beta", "theta", "skipped"} for progress display.
    stop : extra stopping test on the updated mean theta (e.g. "the noiseless policy succeeds");
        the caller counts any rollouts it spends there.
    admissible : weights [P, D, N] -> [P] bool; a refused sample is drawn again, never
        evaluated, and counted in ``skipped`` (module docstring).

    Deterministic for a given seed (and a deterministic `evaluate`). The noise comes from
    ``gpdmp.streams.power_rng(seed)``, a key of its own, so it never equals a perturbation draw.
    """
    config = config or PowerConfig()
    theta = np.array(theta0, dtype=float)
    if theta.ndim != 2:
        raise ValueError(f"theta0 must be [D, N], got shape {list(theta.shape)}")
    n_dims, n = theta.shape
    gamma = np.broadcast_to(np.asarray(config.gamma, float), (n_dims,))
    rng = streams.power_rng(seed)
    noise = CorrelatedNoise(n, config.h)
    std_unit = math.sqrt(float(np.max(np.diag(noise.covariance()))))

    params: list[np.ndarray] = []
    returns: list[float] = []
    curve: list[tuple[int, float, float]] = []
    beta = config.beta_max
    quiet = 0
    skipped = 0

    def draw(count: int) -> np.ndarray:
        eps = np.stack([noise.sample(rng, count, gamma[d] * beta) for d in range(n_dims)], axis=1)
        return theta[None] + eps                                           # [count, D, N]

    def explore(count: int) -> bool:
        """Evaluate ``count`` admissible samples; False if the skip budget ran out first."""
        nonlocal skipped
        batch = draw(count)
        if admissible is not None:
            refused = np.flatnonzero(~np.asarray(admissible(batch), bool))
            while refused.size:
                skipped += refused.size
                if skipped >= config.max_skipped:
                    return False
                batch[refused] = draw(refused.size)
                refused = refused[~np.asarray(admissible(batch[refused]), bool)]
        r = np.asarray(evaluate(batch), dtype=float).reshape(-1)
        if r.shape[0] != count or not np.all(np.isfinite(r)) or np.any(r < 0):
            raise ValueError(f"evaluate must return {count} finite returns >= 0, got {r}")
        for b in range(count):
            params.append(batch[b])
            returns.append(float(r[b]))
            curve.append((len(returns), float(r[b]), max(returns)))
        if callback is not None:
            callback({"rollouts": len(returns), "returns": r, "best": max(returns),
                      "beta": beta, "theta": theta, "skipped": skipped})
        return True

    stopped_by = "max_rollouts"
    if not explore(min(config.n_initial, config.max_rollouts)):
        return PowerResult(theta=theta, final_return=math.nan, n_rollouts=len(returns),
                           curve=curve, stopped_by="skipped", skipped=skipped)
    while True:
        best = np.argsort(returns, kind="stable")[::-1][: config.n_best]
        r_best = np.asarray(returns)[best]
        if r_best.sum() > 0:
            eps = np.stack([params[i] for i in best]) - theta[None]        # relative to mean
            step = np.tensordot(r_best, eps, axes=1) / r_best.sum()
            theta = theta + step
            beta = min(config.beta_max, 1.0 / float(np.sum(r_best**2)))
            moved = float(np.max(np.abs(step) / (np.sqrt(gamma * beta)[:, None] * std_unit)))
            quiet = quiet + 1 if moved < config.tol else 0
            if stop is not None and stop(theta):
                stopped_by = "stop"
                break
            if config.patience and quiet >= config.patience:
                stopped_by = "converged"
                break
        if len(returns) >= config.max_rollouts:
            break
        if not explore(min(config.batch_size, config.max_rollouts - len(returns))):
            stopped_by = "skipped"
            break
    final = (float(np.asarray(evaluate(theta[None]), dtype=float).reshape(-1)[0])
             if config.final_evaluation else math.nan)
    return PowerResult(theta=theta, final_return=final, n_rollouts=len(returns), curve=curve,
                       converged=stopped_by in ("converged", "stop"), stopped_by=stopped_by,
                       skipped=skipped)
