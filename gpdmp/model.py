"""The global parametric model w(l) = V^T phi(l) (paper eqs. 7-13), one polynomial order per dim.

Shapes: K primitives, P task components, D dimensions, N kernels per dimension,
J_d basis functions of dimension d (J = p + 1 for a scalar task and order p; for P task
components, every monomial of total degree <= p: J = C(p + P, P)).

Tasks are mapped affinely to [-1, 1] per coordinate before the polynomial basis is
built (`Normalizer`): raw powers of l are ill-conditioned (l^4 spans 4 decades over 0.30-0.45 m
in cm), and an affine change of variable leaves the fitted values and residuals of a polynomial
model unchanged. By default the map is fitted to the training tasks' bounds; with a ``domain``
[P, 2] (per component [lo, hi], e.g. the skill's limits) it is fixed, independent of the data, as
the additive statistics of `gpdmp.stats` need. V is found by least squares (eq. 13 via
QR/lstsq, never an explicit inverse).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Normalizer", "PolynomialModel", "as_domain", "as_tasks", "as_weights",
           "design_matrix", "monomial_exponents"]


def as_tasks(tasks: ArrayLike) -> NDArray[np.float64]:
    """Tasks as a float array [K, P]; a 1-D input is K scalar tasks."""
    x = np.asarray(tasks, dtype=float)
    if x.ndim == 0:
        x = x[None, None]
    elif x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2:
        raise ValueError(f"tasks must have shape [K, P], got {list(np.shape(tasks))}")
    if not np.all(np.isfinite(x)):
        raise ValueError("tasks must be finite")
    return x


def as_weights(weights: ArrayLike, n_samples: int) -> NDArray[np.float64]:
    """Weights as a float array [K, D, N], checked against K."""
    w = np.asarray(weights, dtype=float)
    if w.ndim != 3 or w.shape[0] != n_samples:
        raise ValueError(f"weights must have shape [K={n_samples}, D, N], got {list(w.shape)}")
    if not np.all(np.isfinite(w)):
        raise ValueError("weights must be finite")
    return w


def as_domain(domain: ArrayLike, n_params: int | None = None) -> NDArray[np.float64]:
    """A fixed task domain as a float array [P, 2] of per-component [lo, hi], lo < hi;
    a plain [lo, hi] is one scalar component. Checked against P when given."""
    d = np.asarray(domain, dtype=float)
    if d.shape == (2,):
        d = d[None, :]
    if d.ndim != 2 or d.shape[1] != 2 or d.shape[0] == 0:
        raise ValueError(f"domain must have shape [P, 2] (per component [lo, hi]), "
                         f"got {list(np.shape(domain))}")
    if not np.all(np.isfinite(d)) or not np.all(d[:, 1] > d[:, 0]):
        raise ValueError(f"domain needs finite lo < hi per component, got {d.tolist()}")
    if n_params is not None and d.shape[0] != n_params:
        raise ValueError(f"domain has {d.shape[0]} component(s), the tasks {n_params}")
    return d


@lru_cache(maxsize=64)
def monomial_exponents(n_params: int, order: int) -> np.ndarray:
    """Exponents of every monomial of total degree <= order, [J, P], ordered by degree."""
    # Generated directly (J rows), in the order that filtering all (deg + 1)^P tuples by their
    # degree gives; that filter took minutes for P = 16 at order 2 (43 M tuples).
    # exponent tuples of length n summing to total, ascending
    def exact(total: int, n: int) -> Iterator[tuple[int, ...]]:
        if n == 1:
            yield (total,)
            return
        for first in range(total + 1):
            for rest in exact(total - first, n - 1):
                yield (first, *rest)

    rows = [e for deg in range(order + 1) for e in exact(deg, n_params)]
    out = np.array(rows, dtype=int).reshape(-1, n_params)
    out.setflags(write=False)
    return out


def design_matrix(x: np.ndarray, order: int) -> np.ndarray:
    """Phi (eq. 11) for normalised tasks x [K, P]: [K, J], Phi_kj = prod_i x_ki^e_ji."""
    exps = monomial_exponents(x.shape[1], order)
    return np.prod(x[:, None, :] ** exps[None, :, :], axis=2)


@dataclass(frozen=True)
class Normalizer:
    """Affine map of tasks to [-1, 1]: x = (l - offset) / scale, per coordinate [P]."""

    offset: np.ndarray
    scale: np.ndarray

    @classmethod
    def fit(cls, tasks: np.ndarray) -> Normalizer:
        lo, hi = tasks.min(axis=0), tasks.max(axis=0)
        half = (hi - lo) / 2.0
        # A coordinate with a single value keeps unit scale: any scale would do, 1 is neutral.
        return cls(offset=(hi + lo) / 2.0, scale=np.where(half > 0, half, 1.0))

    @classmethod
    def from_domain(cls, domain: ArrayLike) -> Normalizer:
        """The map of a fixed domain [P, 2] (see `as_domain`) onto [-1, 1]^P."""
        d = as_domain(domain)
        return cls(offset=(d[:, 1] + d[:, 0]) / 2.0, scale=(d[:, 1] - d[:, 0]) / 2.0)

    def __call__(self, tasks: np.ndarray) -> np.ndarray:
        return (tasks - self.offset) / self.scale

    def to_dict(self) -> dict[str, list[float]]:
        return {"offset": self.offset.tolist(), "scale": self.scale.tolist()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Normalizer:
        return cls(offset=np.asarray(d["offset"], float), scale=np.asarray(d["scale"], float))


class PolynomialModel:
    """Global polynomial model of DMP weights over the task, one order per dimension.

    Parameters
    ----------
    orders : polynomial order p_d for each of the D dimensions (the paper's Y: 2, Z: 0).
    domain : optional fixed task domain [P, 2] for the normalisation (module docstring); None
        (default) normalises by the training tasks' bounds. Either way the predictions are the
        same to rounding.

    Fitted attributes
    -----------------
    coef_ : list of D arrays [J_d, N] (V per dimension, in normalised task coordinates).
    normalizer_ : `Normalizer` of the training tasks (or of the domain).
    n_params_ : P.
    """

    def __init__(self, orders: Sequence[int], domain: ArrayLike | None = None) -> None:
        self.orders = tuple(int(p) for p in orders)
        if any(p < 0 for p in self.orders):
            raise ValueError(f"orders must be >= 0, got {self.orders}")
        self.domain = None if domain is None else as_domain(domain)

    def fit(self, tasks: ArrayLike, weights: ArrayLike) -> PolynomialModel:
        """Least-squares fit of V per dimension (eq. 13). tasks [K, P], weights [K, D, N]."""
        x = as_tasks(tasks)
        w = as_weights(weights, x.shape[0])
        if w.shape[1] != len(self.orders):
            raise ValueError(f"weights have {w.shape[1]} dims but {len(self.orders)} orders given")
        self.normalizer_ = (Normalizer.fit(x) if self.domain is None
                            else Normalizer.from_domain(as_domain(self.domain, x.shape[1])))
        self.n_params_ = x.shape[1]
        xn = self.normalizer_(x)
        self.coef_ = []
        for d, p in enumerate(self.orders):
            phi = design_matrix(xn, p)
            # lstsq returns the minimum-norm solution if K < J (the caller's admissibility
            # rule normally prevents that; see gpdmp.selection).
            v, *_ = np.linalg.lstsq(phi, w[:, d, :], rcond=None)
            self.coef_.append(v)
        return self

    def predict(self, tasks: ArrayLike) -> NDArray[np.float64]:
        """Predicted weights w(l) = V^T phi(l) (eq. 8): tasks [M, P] -> [M, D, N]."""
        x = as_tasks(tasks)
        if x.shape[1] != self.n_params_:
            raise ValueError(f"model was fitted on {self.n_params_} task component(s), "
                             f"got {x.shape[1]}")
        xn = self.normalizer_(x)
        return np.stack([design_matrix(xn, p) @ v for p, v in zip(self.orders, self.coef_,
                                                                   strict=True)], axis=1)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "polynomial", "orders": list(self.orders),
                "n_params": self.n_params_, "normalizer": self.normalizer_.to_dict(),
                "coef": [v.tolist() for v in self.coef_]}

    @classmethod
    def from_coefficients(cls, orders: Sequence[int], coef: Sequence[ArrayLike],
                          normalizer: Normalizer) -> PolynomialModel:
        """A fitted model from V per dimension (each [J_d, N], in `normalizer`'s coordinates),
        e.g. as `gpdmp.stats` solves it."""
        model = cls(orders)
        model.n_params_ = int(np.size(normalizer.offset))
        model.normalizer_ = normalizer
        model.coef_ = [np.asarray(v, dtype=float) for v in coef]
        for p, v in zip(model.orders, model.coef_, strict=True):
            if v.ndim != 2 or v.shape[0] != len(monomial_exponents(model.n_params_, p)):
                raise ValueError(f"order {p} needs [J, N] coefficients, got {list(v.shape)}")
        return model

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PolynomialModel:
        model = cls(d["orders"])
        model.n_params_ = int(d["n_params"])
        model.normalizer_ = Normalizer.from_dict(d["normalizer"])
        model.coef_ = [np.asarray(v, float).reshape(-1, np.shape(v)[-1]) for v in d["coef"]]
        return model

    def __repr__(self) -> str:
        return f"PolynomialModel(orders={self.orders})"
