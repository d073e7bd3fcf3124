"""Baselines over the task with the global model's fit/predict interface: LWR, GPR, NN.

All take tasks [K, P] and weights [K, D, N] in `fit` and return [M, D, N] from `predict`, and
work in the same affinely normalised task coordinates as `PolynomialModel` (gpdmp.model), so
the experiments compare every method in one loop.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Protocol, Self

import numpy as np
from numpy.typing import ArrayLike, NDArray
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

from gpdmp.constants import METHODS
from gpdmp.model import Normalizer, as_tasks, as_weights

__all__ = ["GPR", "LWR", "METHODS", "Estimator", "NearestNeighbour", "make_estimator"]


class Estimator(Protocol):
    """What `make_estimator` returns: `PolynomialModel` and the baselines below satisfy it.

    ``fit(tasks [K, P], weights [K, D, N])`` returns the fitted estimator itself;
    ``predict(tasks [M, P])`` returns weights [M, D, N]. A 1-D ``tasks`` is K (M) scalars.
    """

    def fit(self, tasks: ArrayLike, weights: ArrayLike) -> Self: ...

    def predict(self, tasks: ArrayLike) -> NDArray[np.float64]: ...


class _Base:
    """Shared input handling: store normalised tasks [K, P] and flat targets [K, D*N]."""

    def _store(self, tasks: ArrayLike, weights: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        x = as_tasks(tasks)
        w = as_weights(weights, x.shape[0])
        self.normalizer_ = Normalizer.fit(x)
        self.shape_ = w.shape[1:]
        self.x_ = self.normalizer_(x)
        self.y_ = w.reshape(w.shape[0], -1)
        return self.x_, self.y_

    def _query(self, tasks: ArrayLike) -> np.ndarray:
        x = as_tasks(tasks)
        if x.shape[1] != self.x_.shape[1]:
            raise ValueError(f"fitted on {self.x_.shape[1]} task component(s), got {x.shape[1]}")
        return self.normalizer_(x)

    def _shape(self, flat: np.ndarray) -> np.ndarray:
        return flat.reshape(flat.shape[0], *self.shape_)


class NearestNeighbour(_Base):
    """The primitive of the closest stored task (the paper's non-incremental start).

    Distance is Euclidean in normalised task coordinates; ties go to the earlier primitive.
    """

    def fit(self, tasks: ArrayLike, weights: ArrayLike) -> NearestNeighbour:
        self._store(tasks, weights)
        return self

    def predict(self, tasks: ArrayLike) -> NDArray[np.float64]:
        q = self._query(tasks)
        dist = np.sum((q[:, None, :] - self.x_[None]) ** 2, axis=2)
        return self._shape(self.y_[np.argmin(dist, axis=1)])


class LWR(_Base):
    """Locally weighted affine regression over the task (Ude et al. 2010 style).

    For a query l*, a weighted least-squares affine fit [1, l] with Gaussian weights
    exp(-||l_k - l*||^2 / (2 h^2)) is evaluated at l*.

    Bandwidth rule: ``bandwidth`` (in normalised task units, where the training data span
    [-1, 1]) if given; otherwise chosen by exact leave-one-out prediction error over
    ``bandwidth_grid`` when K >= 3, and 0.5 (a quarter of the data's span) when K < 3, where
    leave-one-out cannot judge an affine fit. A tiny ridge (``ridge``) keeps the affine fit
    defined when the weights concentrate on one sample; it then tends to the weighted mean.
    """

    def __init__(self, bandwidth: float | None = None,
                 bandwidth_grid: Sequence[float] = (0.1, 0.2, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0),
                 ridge: float = 1e-8) -> None:
        self.bandwidth = bandwidth
        self.bandwidth_grid = tuple(bandwidth_grid)
        self.ridge = ridge

    def _predict_at(self, xq: np.ndarray, x: np.ndarray, y: np.ndarray, h: float) -> np.ndarray:
        """Affine WLS prediction at each query row: xq [M, P] -> [M, D*N]."""
        out = np.empty((xq.shape[0], y.shape[1]))
        a = np.hstack([np.ones((x.shape[0], 1)), x])                      # [K, 1 + P]
        for i, q in enumerate(xq):
            r = np.exp(-np.sum((x - q) ** 2, axis=1) / (2 * h * h))
            r = r / r.max()                                                # scale-free weights
            aw = a * r[:, None]
            gram = a.T @ aw + self.ridge * np.eye(a.shape[1])
            beta = np.linalg.solve(gram, aw.T @ y)
            out[i] = np.concatenate([[1.0], q]) @ beta
        return out

    def fit(self, tasks: ArrayLike, weights: ArrayLike) -> LWR:
        x, y = self._store(tasks, weights)
        if self.bandwidth is not None:
            self.bandwidth_ = float(self.bandwidth)
        elif x.shape[0] < 3:
            self.bandwidth_ = 0.5
        else:
            errors = [self._loo_error(x, y, h) for h in self.bandwidth_grid]
            self.bandwidth_ = float(self.bandwidth_grid[int(np.argmin(errors))])
        return self

    LOO_BLOCK = 512  # held-out rows per batch: memory [LOO_BLOCK, K] per step

    def _loo_error(self, x: np.ndarray, y: np.ndarray, h: float) -> float:
        """Leave-one-out squared error of bandwidth ``h``: sum_k ||f_{-k}(x_k) - y_k||^2, with
        f_{-k} the prediction of `_predict_at` from every sample but k.

        All held-out samples at once (the same fit as `_predict_at`, batched; tested against
        it): with r_kj = exp(-||x_j - x_k||^2 / (2 h^2)) / max_{j != k}(...) for j != k and
        r_kk = 0, the affine fit of row k solves (A^T R_k A + ridge I) beta_k = A^T R_k Y,
        A = [1, x] [K, 1 + P]. A Python loop over k took most of a baseline fit's time.
        """
        a = np.hstack([np.ones((x.shape[0], 1)), x])                      # [K, 1 + P]
        ridge = self.ridge * np.eye(a.shape[1])
        total = 0.0
        for lo in range(0, x.shape[0], self.LOO_BLOCK):
            rows = np.arange(lo, min(lo + self.LOO_BLOCK, x.shape[0]))
            r = np.exp(-np.sum((x[None, :, :] - x[rows, None, :]) ** 2, axis=2)
                       / (2 * h * h))                                      # [B, K]
            r[np.arange(rows.size), rows] = 0.0
            r /= r.max(axis=1, keepdims=True)
            outer = (a[:, :, None] * a[:, None, :]).reshape(a.shape[0], -1)  # [K, (1+P)^2]
            gram = (r @ outer).reshape(rows.size, *ridge.shape) + ridge     # [B, 1+P, 1+P]
            rhs = np.stack([(r * a[:, i]) @ y for i in range(a.shape[1])], axis=1)  # [B, 1+P, M]
            beta = np.linalg.solve(gram, rhs)
            pred = np.einsum("ka,kam->km", a[rows], beta)                  # [B, D*N]
            total += float(np.sum((pred - y[rows]) ** 2))
        return total

    def predict(self, tasks: ArrayLike) -> NDArray[np.float64]:
        return self._shape(self._predict_at(self._query(tasks), self.x_, self.y_,
                                            self.bandwidth_))


class GPR(_Base):
    """Gaussian-process regression (Forte et al. 2012 style), posterior mean.

    scikit-learn's GaussianProcessRegressor with kernel C * RBF + White on normalised task
    coordinates, outputs standardised (``normalize_y``), hyper-parameters by maximum marginal
    likelihood shared by all D*N outputs, deterministic restarts (``random_state``). With K = 1
    the prediction is that primitive (the normalised mean).
    """

    def __init__(self, n_restarts: int = 2, random_state: int = 0) -> None:
        self.n_restarts = n_restarts
        self.random_state = random_state

    def fit(self, tasks: ArrayLike, weights: ArrayLike) -> GPR:
        x, y = self._store(tasks, weights)
        kernel = (ConstantKernel(1.0, (1e-3, 1e3)) * RBF(1.0, (1e-2, 1e2))
                  + WhiteKernel(1e-2, (1e-8, 1e1)))
        self.gp_ = GaussianProcessRegressor(kernel, normalize_y=True,
                                            n_restarts_optimizer=self.n_restarts,
                                            random_state=self.random_state)
        with warnings.catch_warnings():
            # Few samples often put a hyper-parameter on its bound; that is expected here.
            warnings.simplefilter("ignore", ConvergenceWarning)
            self.gp_.fit(x, y)
        return self

    def predict(self, tasks: ArrayLike) -> NDArray[np.float64]:
        return self._shape(np.atleast_2d(self.gp_.predict(self._query(tasks))))



def make_estimator(method: str, orders: Sequence[int] | None = None) -> Estimator:
    """An unfitted estimator by name: "model" needs `orders`; "lwr", "gpr", "nearest"."""
    from gpdmp.model import PolynomialModel

    if method == "model":
        if orders is None:
            raise ValueError("method 'model' needs orders")
        return PolynomialModel(orders)
    if method == "lwr":
        return LWR()
    if method == "gpr":
        return GPR()
    if method == "nearest":
        return NearestNeighbour()
    raise ValueError(f"unknown method {method!r}; choose from {METHODS}")
