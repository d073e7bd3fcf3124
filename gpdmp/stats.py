"""Sufficient statistics of a skill's primitives: order selection whose cost does not grow with K.

Shapes: K primitives, P task components, D dimensions, N kernels, J = C(max_order + P, P) basis
functions of the max-order model. Tasks are normalised by a FIXED domain [P, 2] (the skill's
limits; `gpdmp.model.Normalizer.from_domain`), so that every primitive maps to the same row
phi(task) [J] whatever else is in the skill, and the statistics are sums over primitives:

    H = Phi^T Phi [J, J],   B = Phi^T W [J, D N],   S_d = W_d^T W_d [N, N] (one per dimension),

with Phi [K, J] the monomials ordered by total degree and W [K, D N]. The order-p basis is the
first J_p columns of Phi, so these sums serve every order <= max_order. `add` / `remove` (a
retraction) change them by phi phi^T, phi w^T and w_d w_d^T: O(J^2 + J D N + D N^2) per call,
independent of K. `select` gives `select_orders`' table (modified_bic, aic, bic, aicc) from them:

    R = chol(H) (upper, unpivoted),  C = R^-T B [J, D N],
    RSS_p,d = tr(S_d) - ||C[:J_p, d]||_F^2,   E_p,d^T E_p,d = S_d - C[:J_p, d]^T C[:J_p, d],

the last one for the noise scale "linear_mle" (p = 1; p = 0 as its fallback) and, with
RSS_0 / (K N), the aic floor. Costs: O(J^3 + J^2 D N) for the factor, O(J_1 D N^2) and an O(N^3)
eigenvalue per dimension for "linear_mle", O(J_p^2 D N) for the model: none grows with K.

Precision. Forming the Schur complement tr(S) - ||C||^2 cancels the ||W||^2 scale down to the
residual's (weights of 1e3-1e4 with residuals of 1e1: five digits), and the fixed domain's
monomials are ill-conditioned on clustered tasks (cond(Phi) ~ 3e5 for lengths 0.33-0.37 m in
limits 0.2-0.6 m). A retraction subtracts what an insert added, so the rounding of every sum ever
held stays behind. Measured against the full fit (benchmarks/results/core.md): sums in float64
lose 1e-10-8e-9 of RSS on inserts alone and 0.12 at K = 10 after 100,000 inserts and
retractions; the R factor of [Phi, W_d] (Givens rotations in, hyperbolic rotations out) is
accurate for inserts (<= 2e-13) but its downdate breaks down below K = J + N, where every sample
has leverage one (1.7e-3 at K = 10, 0.86 at K = 3 after the same 100,000). So the sums are kept in
double-word arithmetic (`gpdmp.doubleword`, ~106 bits: products of floats are exact, each
addition rounds at ~1e-32 of its result), and the factor, C, RSS and E^T E are computed in it,
then rounded to float64: the RSS is within 1.5e-12 of the full fit's and the costs within 4e-13
in every measured case (the full fit's own rounding), whatever the sequence of inserts and
retractions.

Rank. Orders whose design is rank-deficient (repeated tasks) are handled as `select_orders`
does: a pivot with |r_jj| <= 1e-10 max(1, max_j ||Phi_j||) marks column j as dependent on the
earlier ones (its row of R and C is dropped), the same test as the full path's QR diagonal
(max |R| is the largest column norm, sqrt(K) for tasks inside the domain). A fit of rank K
interpolates: its RSS and E are set to exactly 0 (the full path's are ~1e-30 of the weights'
scale, the sums' residue ~1e-32 of the largest sums ever held; K = 1 then falls back to s = 1
as the full path does).

LOO (exact leave-one-out) needs each primitive's residual and leverage, which sums cannot give:
`select` refuses ``loo`` (ValueError); a caller that wants it takes `select_orders` on the data.

`remove` trusts its caller: the statistics hold no primitive, so retracting one that was never
added cannot be detected in general (only when it leaves a negative sum of squares, refused).
"""

from __future__ import annotations

import base64
import struct
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from gpdmp import doubleword as dw
from gpdmp.model import Normalizer, PolynomialModel, as_domain, design_matrix
from gpdmp.selection import (
    CRITERIA,
    SelectionResult,
    SelectionSettings,
    _lowest,
    admissible_orders,
    criterion_costs,
    mle_variance_floor,
    n_basis,
    noise_scales,
)

__all__ = ["STATS_CRITERIA", "SufficientStats"]

STATS_CRITERIA: tuple[str, ...] = tuple(c for c in CRITERIA if c != "loo")
_MAGIC = b"GPSS"
_FORMAT = 1
_HEADER = struct.Struct("<4sBHHHHQ")   # magic, format, P, D, N, max_order, K
_LIMIT = 1e150                          # |values| below it keep Dekker's products exact
_RANK_TOL = 1e-10                       # select_orders' QR test


@lru_cache(maxsize=32)
def _layout(n_basis_max: int, n_dims: int, n_kernels: int) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (left, right) into a row [phi (J), w (D N)] whose products are the sums'
    entries, in storage order: H upper triangle, B row-major, each S_d's upper triangle."""
    j, n = n_basis_max, n_kernels
    h0, h1 = np.triu_indices(j)
    b0, b1 = np.divmod(np.arange(j * n_dims * n), n_dims * n)
    s0, s1 = np.triu_indices(n)
    left = [h0, b0] + [j + d * n + s0 for d in range(n_dims)]
    right = [h1, j + b1] + [j + d * n + s1 for d in range(n_dims)]
    out = np.concatenate(left), np.concatenate(right)
    for a in out:
        a.setflags(write=False)
    return out


def _dw_index(x: dw.DW, index: Any) -> dw.DW:
    return x[0][index], x[1][index]


class SufficientStats:
    """Additive statistics of one skill's primitives (module docstring), mutable.

    Parameters
    ----------
    domain : [P, 2] fixed task domain, per component [lo, hi] (the skill's limits).
    n_dims : D; n_kernels : N; max_order : the highest order `select` may consider.

    Attributes: ``n_samples`` (K), ``n_params`` (P), ``n_dims``, ``n_kernels``, ``max_order``,
    ``domain`` [P, 2], ``normalizer``.
    """

    def __init__(self, domain: ArrayLike, n_dims: int, n_kernels: int,
                 max_order: int = 4) -> None:
        self.domain = as_domain(domain)
        self.n_params = self.domain.shape[0]
        for name, v, lo, hi in (("n_dims", n_dims, 1, 65535), ("n_kernels", n_kernels, 1, 65535),
                                ("max_order", max_order, 0, 10)):
            if not (isinstance(v, int | np.integer) and not isinstance(v, bool) and lo <= v <= hi):
                raise ValueError(f"{name} must be an integer in {lo}..{hi}, got {v!r}")
        self.n_dims, self.n_kernels, self.max_order = int(n_dims), int(n_kernels), int(max_order)
        self.normalizer = Normalizer.from_domain(self.domain)
        self.n_basis = n_basis(self.n_params, self.max_order)
        self._left, self._right = _layout(self.n_basis, self.n_dims, self.n_kernels)
        self.n_samples = 0
        self._sums: dw.DW = (np.zeros(self._left.size), np.zeros(self._left.size))
        self._cache: dict[Any, Any] = {}   # unpacked sums and factors, until the next change

    # -- updates -------------------------------------------------------------------------------

    def _rows(self, tasks: ArrayLike, weights: ArrayLike) -> np.ndarray:
        """Rows [B, J + D N] = [phi(task), weights] of a batch, checked."""
        x = np.asarray(tasks, dtype=float)
        w = np.asarray(weights, dtype=float)
        batch = w.ndim == 3
        x = x.reshape(-1, self.n_params) if batch else x.reshape(1, -1)
        w = w if batch else w[None]
        if x.shape[1] != self.n_params or w.shape[1:] != (self.n_dims, self.n_kernels) \
                or x.shape[0] != w.shape[0]:
            raise ValueError(f"need task(s) [P={self.n_params}] and weights "
                             f"[D={self.n_dims}, N={self.n_kernels}], got "
                             f"{list(np.shape(tasks))} and {list(np.shape(weights))}")
        rows = np.hstack([design_matrix(self.normalizer(x), self.max_order),
                          w.reshape(w.shape[0], -1)])
        if not np.all(np.abs(rows) < _LIMIT):   # also refuses NaN
            raise ValueError(f"tasks and weights must be finite, weights and task monomials "
                             f"below {_LIMIT:.0e} in magnitude")
        return rows

    def _accumulate(self, rows: np.ndarray, sign: float) -> None:
        prod = dw.two_prod(sign * rows[:, self._left], rows[:, self._right])
        self._sums = dw.add(self._sums, dw.sum_axis(prod, axis=0))
        self._cache = {}

    def add(self, task: ArrayLike, weights: ArrayLike) -> SufficientStats:
        """Add one primitive: task [P], weights [D, N]. O(J^2 + J D N + D N^2). Returns self."""
        self._accumulate(self._rows(task, weights), 1.0)
        self.n_samples += 1
        return self

    def remove(self, task: ArrayLike, weights: ArrayLike) -> SufficientStats:
        """Retract one primitive that was added (the same task and weights). Returns self."""
        if self.n_samples == 0:
            raise ValueError("no primitive to retract: the statistics are empty")
        before = self._sums
        self._accumulate(self._rows(task, weights), -1.0)
        self.n_samples -= 1
        diag = self._diagonal()
        # A primitive that was never added can leave a negative sum of squares (it cannot
        # always be told apart otherwise); a true retraction leaves ~1e-32 of the old sums.
        if np.any(dw.to_float(_dw_index(self._sums, diag))
                  < -1e-24 * np.abs(dw.to_float(_dw_index(before, diag)))):
            self._sums = before
            self.n_samples += 1
            self._cache = {}
            raise ValueError("this primitive is not in the statistics (a sum of squares would "
                             "become negative); nothing was changed")
        if self.n_samples == 0:
            self._sums = (np.zeros_like(self._sums[0]), np.zeros_like(self._sums[1]))
        return self

    def extend(self, tasks: ArrayLike, weights: ArrayLike) -> SufficientStats:
        """Add K' primitives at once: tasks [K', P], weights [K', D, N] (what K' `add` calls
        give, to rounding of ~1e-32, in vectorised chunks). Returns self."""
        x = np.asarray(tasks, dtype=float).reshape(-1, self.n_params)
        w = np.asarray(weights, dtype=float)
        if w.ndim != 3:
            raise ValueError(f"weights must be [K, D, N], got {list(w.shape)}")
        chunk = max(1, 2**18 // self._left.size)   # ~2 MB per array of products
        for start in range(0, x.shape[0], chunk):
            rows = self._rows(x[start:start + chunk], w[start:start + chunk])
            self._accumulate(rows, 1.0)
            self.n_samples += rows.shape[0]
        return self

    @classmethod
    def from_primitives(cls, domain: ArrayLike, tasks: ArrayLike, weights: ArrayLike,
                        max_order: int = 4) -> SufficientStats:
        """Statistics of tasks [K, P] and weights [K, D, N]."""
        w = np.asarray(weights, dtype=float)
        if w.ndim != 3:
            raise ValueError(f"weights must be [K, D, N], got {list(w.shape)}")
        return cls(domain, w.shape[1], w.shape[2], max_order).extend(tasks, w)

    def copy(self) -> SufficientStats:
        out = SufficientStats(self.domain, self.n_dims, self.n_kernels, self.max_order)
        out.n_samples = self.n_samples
        out._sums = (self._sums[0].copy(), self._sums[1].copy())
        return out

    # -- unpacking -------------------------------------------------------------------------------

    def _diagonal(self) -> np.ndarray:
        """Storage positions of the diagonals of H and of every S_d."""
        return np.flatnonzero(self._left == self._right)

    def _blocks(self) -> tuple[dw.DW, dw.DW, list[dw.DW]]:
        """H [J, J] (symmetric), B [J, D N], and S_d [N, N] (upper triangles) as double words."""
        if "blocks" not in self._cache:
            self._cache["blocks"] = self._unpack()
        return self._cache["blocks"]

    def _unpack(self) -> tuple[dw.DW, dw.DW, list[dw.DW]]:
        j, m, n = self.n_basis, self.n_dims * self.n_kernels, self.n_kernels
        nh, nb, ns = j * (j + 1) // 2, j * m, n * (n + 1) // 2
        hi, lo = self._sums
        iu = np.triu_indices(j)
        h = []
        for part in (hi, lo):
            full = np.zeros((j, j))
            full[iu] = part[:nh]
            h.append(full + np.triu(full, 1).T)
        b = (hi[nh:nh + nb].reshape(j, m), lo[nh:nh + nb].reshape(j, m))
        s = []
        iu_n = np.triu_indices(n)
        for d in range(self.n_dims):
            at = slice(nh + nb + d * ns, nh + nb + (d + 1) * ns)
            pair = []
            for part in (hi, lo):
                full = np.zeros((n, n))
                full[iu_n] = part[at]
                pair.append(full)
            s.append((pair[0], pair[1]))
        return (h[0], h[1]), b, s

    # -- selection -------------------------------------------------------------------------------

    def _eliminate(self, h: dw.DW, b: dw.DW, n_cols: int, tol: float
                   ) -> tuple[dw.DW, dw.DW, np.ndarray]:
        """Unpivoted Cholesky R of H[:n, :n] and C = R^-T B[:n] in double words, right-looking;
        a pivot r_jj^2 <= tol^2 marks column j dependent (its rows of R and C stay 0).
        Returns R [n, n], C [n, D N], independent [n] bool."""
        a = (h[0][:n_cols, :n_cols].copy(), h[1][:n_cols, :n_cols].copy())
        bm = (b[0][:n_cols].copy(), b[1][:n_cols].copy())
        r = (np.zeros((n_cols, n_cols)), np.zeros((n_cols, n_cols)))
        c = (np.zeros_like(bm[0]), np.zeros_like(bm[1]))
        independent = np.zeros(n_cols, dtype=bool)
        for j in range(n_cols):
            pivot = (a[0][j, j], a[1][j, j])
            if not pivot[0] + pivot[1] > tol * tol:
                continue
            independent[j] = True
            root = dw.sqrt((np.asarray(pivot[0]), np.asarray(pivot[1])))
            row = dw.div(_dw_index(a, (j, slice(j, None))), root)
            crow = dw.div(_dw_index(bm, j), root)
            r[0][j, j:], r[1][j, j:] = row
            c[0][j], c[1][j] = crow
            rest = _dw_index(row, slice(1, None))
            col = (rest[0][:, None], rest[1][:, None])
            trail = (slice(j + 1, None), slice(j + 1, None))
            upd = dw.sub(_dw_index(a, trail), dw.mul(col, (rest[0][None], rest[1][None])))
            a[0][trail], a[1][trail] = upd
            updb = dw.sub(_dw_index(bm, slice(j + 1, None)),
                          dw.mul(col, (crow[0][None], crow[1][None])))
            bm[0][j + 1:], bm[1][j + 1:] = updb
        return r, c, independent

    def _factors(self, h: dw.DW, b: dw.DW, orders: list[int]
                 ) -> dict[int, tuple[dw.DW, dw.DW, np.ndarray]]:
        """(R, C, independent) serving each order: one elimination per distinct rank tolerance
        (one in practice), up to the largest order that shares it; kept until the next change
        (a factor up to J columns serves every order below)."""
        norms = np.sqrt(np.maximum.accumulate(np.maximum(h[0].diagonal(), 0.0)))
        tol = {p: _RANK_TOL * max(1.0, float(norms[n_basis(self.n_params, p) - 1]))
               for p in orders}
        out = {}
        for p in orders:
            cols = n_basis(self.n_params, p)
            have = [key for key in self._cache
                    if isinstance(key, tuple) and key[0] == tol[p] and key[1] >= cols]
            if not have:
                top = max(q for q in orders if tol[q] == tol[p])
                have = [(tol[p], n_basis(self.n_params, top))]
                self._cache[have[0]] = self._eliminate(h, b, have[0][1], tol[p])
            out[p] = self._cache[have[0]]
        return out

    def _residual_gram(self, s: dw.DW, c: dw.DW, d: int, n_cols: int) -> np.ndarray:
        """E^T E [N, N] of the fit on the first n_cols basis functions, dimension d, rounded."""
        n = self.n_kernels
        cd = (c[0][:n_cols, d * n:(d + 1) * n], c[1][:n_cols, d * n:(d + 1) * n])
        outer = dw.mul((cd[0][:, :, None], cd[1][:, :, None]), (cd[0][:, None], cd[1][:, None]))
        full = (s[0] + np.triu(s[0], 1).T, s[1] + np.triu(s[1], 1).T)
        return dw.to_float(dw.sub(full, dw.sum_axis(outer, axis=0)))

    def _rss(self, s: list[dw.DW], factors: dict[int, tuple[dw.DW, dw.DW, np.ndarray]],
             orders: list[int]) -> dict[int, list[float]]:
        """RSS_p,d = tr(S_d) - sum_{i < J_p} ||C[i, d]||^2 per order and dimension."""
        n = self.n_kernels
        total = dw.sum_axis((np.stack([sd[0].diagonal() for sd in s]),
                             np.stack([sd[1].diagonal() for sd in s])), axis=1)
        running: dict[int, list[dw.DW]] = {}   # per factor: sums over its first i rows
        out = {}
        for p in orders:
            c = factors[p][1]
            if id(c) not in running:
                sq = dw.mul(c, c)
                rows = dw.sum_axis((sq[0].reshape(-1, self.n_dims, n),
                                    sq[1].reshape(-1, self.n_dims, n)), axis=2)
                acc = [(np.zeros(self.n_dims), np.zeros(self.n_dims))]
                for i in range(rows[0].shape[0]):
                    acc.append(dw.add(acc[-1], _dw_index(rows, i)))
                running[id(c)] = acc
            jp = n_basis(self.n_params, p)
            if np.sum(factors[p][2][:jp]) >= self.n_samples:
                out[p] = [0.0] * self.n_dims   # rank K: interpolates, E = 0 exactly
                continue
            out[p] = [float(v) for v in dw.to_float(dw.sub(total, running[id(c)][jp]))]
        return out

    def rss(self, order: int) -> list[float]:
        """Residual sum of squares tr(E^T E) per dimension of the order-p least-squares fit."""
        if not 0 <= order <= self.max_order or self.n_samples == 0:
            raise ValueError(f"need order in 0..{self.max_order} and primitives, got order "
                             f"{order} with K = {self.n_samples}")
        h, b, s = self._blocks()
        return self._rss(s, self._factors(h, b, [order]), [order])[order]

    def select(self, settings: SelectionSettings | None = None,
               criteria: tuple[str, ...] = STATS_CRITERIA) -> SelectionResult:
        """`select_orders`' result on the primitives these statistics hold, to float rounding.

        criteria : any of STATS_CRITERIA (the settings' criterion is always added); "loo"
        raises ValueError (module docstring). The settings' max_order must not exceed the
        statistics' own.
        """
        settings = settings or SelectionSettings()
        criteria = tuple(dict.fromkeys((*criteria, settings.criterion)))
        if "loo" in criteria:
            raise ValueError("'loo' needs every primitive's residual and leverage, which the "
                             "sufficient statistics do not hold: use "
                             "gpdmp.selection.select_orders on the primitives")
        unknown = set(criteria) - set(STATS_CRITERIA)
        if unknown:
            raise ValueError(f"unknown criteria {sorted(unknown)}; choose from {STATS_CRITERIA}")
        if settings.max_order > self.max_order:
            raise ValueError(f"settings ask for max_order {settings.max_order}, the statistics "
                             f"hold orders up to {self.max_order}")
        k, n = self.n_samples, self.n_kernels
        if k == 0:
            raise ValueError("no primitives: the statistics are empty")
        orders = admissible_orders(k, self.n_params, settings)
        linear = settings.noise_scale == "linear_mle" and n_basis(self.n_params, 1) < k
        h, b, s = self._blocks()
        factors = self._factors(h, b, sorted({*orders, 0, *([1] if linear else [])}))

        rss_by_order = self._rss(s, factors, sorted({*orders, 0}))

        def top_eig(p: int, d: int) -> float:
            jp = n_basis(self.n_params, p)
            if np.sum(factors[p][2][:jp]) >= k:
                return 0.0   # rank K: E = 0 exactly (the residue of the sums is not noise)
            gram = self._residual_gram(s[d], factors[p][1], d, jp)
            return float(np.linalg.eigvalsh(gram / k)[-1])

        scales = noise_scales(settings, self.n_dims,
                              (lambda d: top_eig(1, d)) if linear else None,
                              lambda d: top_eig(0, d))
        table: dict[str, list[dict[int, float]]] = {c: [{} for _ in range(self.n_dims)]
                                                    for c in criteria}
        for d in range(self.n_dims):
            floor = mle_variance_floor(settings, rss_by_order[0][d] / (k * n))
            for p in orders:
                costs = criterion_costs(criteria, rss_by_order[p][d], n_basis(self.n_params, p),
                                        k, n, scales[d], floor)
                for c, v in costs.items():
                    table[c][d][p] = v
        return SelectionResult(criterion=settings.criterion,
                               orders=_lowest(table[settings.criterion]), table=table,
                               noise_scale=tuple(scales), n_samples=k)

    def model(self, orders: tuple[int, ...] | list[int]) -> PolynomialModel:
        """The global model at the given orders (one per dimension), as
        `PolynomialModel(orders, domain).fit` on the primitives gives it (least squares; the
        minimum-norm solution where the design is rank-deficient, as lstsq)."""
        if len(orders) != self.n_dims or any(not 0 <= p <= self.max_order for p in orders):
            raise ValueError(f"need {self.n_dims} orders in 0..{self.max_order}, got {orders}")
        if self.n_samples == 0:
            raise ValueError("no primitives: the statistics are empty")
        h, b, _ = self._blocks()
        factors = self._factors(h, b, sorted(set(orders)))
        n = self.n_kernels
        coef = []
        for d, p in enumerate(orders):
            r, c, independent = factors[p]
            j = n_basis(self.n_params, p)
            keep = independent[:j]
            r_s = dw.to_float(_dw_index(r, (slice(0, j), slice(0, j))))[keep]
            c_s = dw.to_float(_dw_index(c, (slice(0, j), slice(d * n, (d + 1) * n))))[keep]
            coef.append(np.linalg.lstsq(r_s, c_s, rcond=None)[0])
        return PolynomialModel.from_coefficients(orders, coef, self.normalizer)

    def fit(self, settings: SelectionSettings | None = None,
            criteria: tuple[str, ...] = STATS_CRITERIA
            ) -> tuple[PolynomialModel, SelectionResult]:
        """`select`, then `model` at the chosen orders: `fit_global_model` without the data."""
        selection = self.select(settings, criteria)
        return self.model(selection.orders), selection

    # -- serialisation ---------------------------------------------------------------------------

    def to_bytes(self) -> bytes:
        """Compact little-endian form: a 21-byte header (magic, format, P, D, N, max_order, K),
        the domain [P, 2] as float64, then the sums' hi and lo parts as float64 (16 bytes per
        entry; J(J+1)/2 + J D N + D N(N+1)/2 entries). Lossless."""
        head = _HEADER.pack(_MAGIC, _FORMAT, self.n_params, self.n_dims, self.n_kernels,
                            self.max_order, self.n_samples)
        return b"".join([head, self.domain.astype("<f8").tobytes(),
                         self._sums[0].astype("<f8").tobytes(),
                         self._sums[1].astype("<f8").tobytes()])

    @classmethod
    def from_bytes(cls, data: bytes) -> SufficientStats:
        if len(data) < _HEADER.size:
            raise ValueError("not sufficient statistics: too short")
        magic, fmt, p, d, n, max_order, k = _HEADER.unpack_from(data)
        if magic != _MAGIC or fmt != _FORMAT:
            raise ValueError(f"not sufficient statistics of format {_FORMAT} "
                             f"(magic {magic!r}, format {fmt})")
        at = _HEADER.size
        domain = np.frombuffer(data, "<f8", 2 * p, at).reshape(p, 2)
        out = cls(domain, d, n, max_order)
        size = out._left.size
        if len(data) != at + 16 * p + 16 * size:
            raise ValueError(f"sufficient statistics of {len(data)} bytes, expected "
                             f"{at + 16 * p + 16 * size}")
        at += 16 * p
        hi = np.frombuffer(data, "<f8", size, at).astype(float)
        lo = np.frombuffer(data, "<f8", size, at + 8 * size).astype(float)
        if not (np.all(np.isfinite(hi)) and np.all(np.isfinite(lo))):
            raise ValueError("sufficient statistics hold non-finite sums")
        out._sums, out.n_samples = (hi, lo), int(k)
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe form: the header fields and the sums as base64 of `to_bytes`."""
        return {"format": _FORMAT, "n_params": self.n_params, "n_dims": self.n_dims,
                "n_kernels": self.n_kernels, "max_order": self.max_order,
                "n_samples": self.n_samples, "domain": self.domain.tolist(),
                "data": base64.b64encode(self.to_bytes()).decode("ascii")}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SufficientStats:
        out = cls.from_bytes(base64.b64decode(d["data"], validate=True))
        header = {"n_params": out.n_params, "n_dims": out.n_dims, "n_kernels": out.n_kernels,
                  "max_order": out.max_order, "n_samples": out.n_samples}
        mismatch = {key: d[key] for key, v in header.items() if key in d and d[key] != v}
        if mismatch:
            raise ValueError(f"sufficient statistics header {mismatch} disagrees with its data")
        return out

    def __repr__(self) -> str:
        return (f"SufficientStats(K={self.n_samples}, P={self.n_params}, D={self.n_dims}, "
                f"N={self.n_kernels}, max_order={self.max_order})")

