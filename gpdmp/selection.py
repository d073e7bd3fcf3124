"""Model-order selection for the global model (paper eqs. 14-24), one order per DMP dimension.

For each dimension d with targets W_d [K, N] and each admissible order p (J basis functions),
E = W_d - Phi V is the least-squares residual and RSS = tr(E^T E). Every criterion is a cost;
the lowest wins, ties go to the lower order.

- ``modified_bic`` (the paper's eq. 24, default): B_M = RSS / s + J log K, with the constant noise
  covariance Sigma = s I. ``noise_scale`` chooses s: a float fixes it; ``"linear_mle"`` (the
  paper's suggestion) re-estimates it from the data as the largest eigenvalue of the MLE residual
  covariance (eq. 20) of the linear (order-1) fit. When that fit interpolates (K <= J_1, e.g.
  K <= 2 for a scalar task parameter), or its residuals vanish, s falls back to the same
  eigenvalue of the order-0 fit, and to 1 if that is zero too (all samples identical); with the
  default admissibility only order 0 is admissible then, so s cannot change the choice.
  ``"replicates"`` uses s fixed before selection from replicate primitives (the paper: Sigma
  "needs to be determined prior to the model selection process ... with respect to the
  magnitude of the error"): ``replicate_scale`` holds one s per dimension, computed by
  `replicate_noise_scale` from R primitives learned at ONE task with different seeds
  (their spread is the learning noise, free of any model's misfit).
- ``aic`` (eq. 14 as a cost, -2 AI), ``bic`` (eq. 21), ``aicc`` (AIC + 2J(J+1)/(K-J-1)): the
  paper's MLE covariance Sigma = E^T E / K (eq. 20) is N x N of rank <= K - J < N, so its
  determinant is 0 and log det = -inf for every order (the paper notes this). We use the
  isotropic MLE Sigma = sigma^2 I, sigma^2 = RSS / (K N), for which -2 log p = K N log sigma^2
  + K N (+ const). sigma^2 is floored at `variance_floor` times the variance of W_d about its
  mean (or 1 if that is 0): an interpolating fit then scores a large but finite negative value
  instead of -inf. AICc is +inf where K - J - 1 <= 0.
- ``loo`` exact leave-one-out cross-validation: mean over k of ||w_k - w_hat_{-k}(l_k)||^2,
  computed exactly with the hat matrix (e_k / (1 - h_kk) is the residual of the refit without
  sample k for least squares); +inf where some h_kk = 1 (a left-out sample can't be predicted).

The task normalisation (``domain``) changes no residual, so no cost: by default the tasks' own
bounds, or a fixed domain [P, 2] (the skill's limits) shared with `gpdmp.stats`, whose additive
sufficient statistics give the same table without the primitives (all criteria but ``loo``).

Admissibility (``admissible``): ``"j_below_k"`` (default) allows orders with J <= K - 1, and
order 0 alone when K = 1. ``"j_at_most_k"`` allows J <= K (the paper's "K >= J"); with it the
interpolating model (J = K) has RSS = 0 and wins modified BIC for small K (K log K beats the
linear model for K <= 5, and order 0 at K = 3), so the paper's "order 0 with 3 primitives" could
not happen. Both are capped by ``max_order``.
"""

from __future__ import annotations

import dataclasses
import math
import types
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal, Union, get_args, get_origin, get_type_hints

import annotated_types as at
import numpy as np
from numpy.typing import ArrayLike

from gpdmp.model import Normalizer, PolynomialModel, as_domain, as_tasks, as_weights, design_matrix

__all__ = ["CRITERIA", "NOISE_SCALES", "Admissibility", "Criterion", "SelectionResult",
           "SelectionSettings", "admissible_orders", "criterion_costs", "fit_global_model",
           "mle_variance_floor", "noise_scales", "replicate_noise_scale", "select_orders"]

Criterion = Literal["modified_bic", "aic", "bic", "aicc", "loo"]
Admissibility = Literal["j_below_k", "j_at_most_k"]
NoiseScaleRule = Literal["linear_mle", "replicates"]
CRITERIA: tuple[Criterion, ...] = get_args(Criterion)
ADMISSIBILITY: tuple[Admissibility, ...] = get_args(Admissibility)
NOISE_SCALES: tuple[NoiseScaleRule, ...] = get_args(NoiseScaleRule)
MAX_ORDER = 10
# Bounds of s and of the variance floor: far enough from 0 and from overflow that RSS / s and
# K N log(sigma^2) stay finite for any weights the service accepts (|w| <= 1e12).
NoiseScale = Annotated[float, at.Interval(ge=1e-12, le=1e12)]
REPLICATE_SCALE_MIN = 1e-12
ReplicateScale = Annotated[float, at.Interval(ge=REPLICATE_SCALE_MIN, le=1e30)]
VarianceFloor = Annotated[float, at.Interval(ge=1e-30, le=1.0)]


@dataclass(frozen=True)
class SelectionSettings:
    """How the order of each dimension is chosen; the one statement of the options' rules.

    criterion : one of CRITERIA; max_order : highest order considered (0..MAX_ORDER);
    admissible : "j_below_k" | "j_at_most_k"; noise_scale : "linear_mle", "replicates" or a
    fixed s; replicate_scale : with "replicates", s per dimension [D] (from
    `replicate_noise_scale`), else None; variance_floor : relative floor for the MLE variance
    in aic/bic/aicc.

    Every field's type and bounds are its annotation (``typing.Literal`` and annotated_types
    constraints): checked here on construction, and read by pydantic, so the service's API
    schema (gpdmp.service.schemas.SelectionDefinition) is derived from this class and states
    the same rules.
    """

    criterion: Criterion = "modified_bic"
    max_order: Annotated[int, at.Interval(ge=0, le=MAX_ORDER)] = 4
    admissible: Admissibility = "j_below_k"
    noise_scale: NoiseScaleRule | NoiseScale = field(default="linear_mle", metadata={
        "doc": "'linear_mle' (s from the linear fit), 'replicates' (s per dimension fixed "
               "beforehand: replicate_scale) or a fixed noise scale s"})
    replicate_scale: Annotated[tuple[ReplicateScale, ...], at.MinLen(1)] | None = field(
        default=None, metadata={
            "doc": "with noise_scale 'replicates': s per DMP dimension, e.g. from "
                   "gpdmp.selection.replicate_noise_scale over primitives learned at one task"})
    variance_floor: VarianceFloor = 1e-12

    def __post_init__(self) -> None:
        hints = get_type_hints(type(self), include_extras=True)
        for f in dataclasses.fields(self):
            _check(getattr(self, f.name), hints[f.name], f.name)
        if (self.noise_scale == "replicates") != (self.replicate_scale is not None):
            raise ValueError("replicate_scale goes with noise_scale 'replicates', and only "
                             f"there (got noise_scale {self.noise_scale!r}, replicate_scale "
                             f"{self.replicate_scale!r})")

    def check_dimensions(self, n_dims: int) -> None:
        """ValueError unless the settings fit D = ``n_dims`` dimensions (replicate_scale has
        one s per dimension)."""
        if self.replicate_scale is not None and len(self.replicate_scale) != n_dims:
            raise ValueError(f"replicate_scale has {len(self.replicate_scale)} values for "
                             f"{n_dims} dimensions")

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        if self.replicate_scale is not None:
            d["replicate_scale"] = list(self.replicate_scale)  # JSON has no tuples
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> SelectionSettings:
        """The inverse of to_dict; missing keys take their defaults, unknown ones are refused."""
        d = dict(d)
        unknown = sorted(set(d) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise ValueError(f"unknown selection settings {unknown}")
        if isinstance(d.get("replicate_scale"), list):
            d["replicate_scale"] = tuple(d["replicate_scale"])
        return cls(**d)


_BOUND_WORDS = {at.Ge: ">= {:g}", at.Gt: "> {:g}", at.Le: "<= {:g}", at.Lt: "< {:g}",
                at.MinLen: "of at least {} items", at.MaxLen: "of at most {} items"}


def _describe(hint: Any) -> str:
    """What an annotation allows, in words (for the messages of `_check`)."""
    origin, args = get_origin(hint), get_args(hint)
    if origin is Annotated:
        bounds = [_BOUND_WORDS[type(c)].format(getattr(c, dataclasses.fields(c)[0].name))
                  for c in _constraints(args[1:])]
        return _describe(args[0]) + (f" {' and '.join(bounds)}" if bounds else "")
    if origin is Literal:
        return " or ".join(repr(a) for a in args)
    if origin in (Union, types.UnionType):
        return " or ".join(_describe(a) for a in args)
    if origin is tuple:
        return f"a list ({_describe(args[0])})"
    return {int: "an integer", float: "a finite number", type(None): "None"}.get(hint, str(hint))


def _constraints(metadata: Sequence[Any]) -> list[Any]:
    """annotated_types constraints, groups (Interval, Len) unpacked."""
    out: list[Any] = []
    for m in metadata:
        out.extend(m if isinstance(m, at.GroupedMetadata) else [m])
    return out


def _violates(value: Any, hint: Any) -> bool:
    origin, args = get_origin(hint), get_args(hint)
    if origin is Annotated:
        if _violates(value, args[0]):
            return True
        for c in _constraints(args[1:]):
            if (isinstance(c, at.Ge) and not value >= c.ge or isinstance(c, at.Gt)
                    and not value > c.gt or isinstance(c, at.Le) and not value <= c.le
                    or isinstance(c, at.Lt) and not value < c.lt
                    or isinstance(c, at.MinLen) and len(value) < c.min_length
                    or isinstance(c, at.MaxLen) and len(value) > c.max_length):
                return True
        return False
    if origin is Literal:
        return not any(value == a and type(value) is type(a) for a in args)
    if origin in (Union, types.UnionType):
        return all(_violates(value, a) for a in args)
    if origin is tuple:
        return not isinstance(value, tuple) or any(_violates(v, args[0]) for v in value)
    if hint is int:
        return not isinstance(value, int) or isinstance(value, bool)
    if hint is float:
        return (not isinstance(value, int | float) or isinstance(value, bool)
                or not math.isfinite(value))
    if hint is type(None):
        return value is not None
    raise TypeError(f"no check for the annotation {hint!r}")  # a new field's type: add it


def _check(value: Any, hint: Any, name: str) -> None:
    """ValueError naming the field unless ``value`` fits the annotation ``hint``."""
    if _violates(value, hint):
        raise ValueError(f"{name} must be {_describe(hint)}, got {value!r}")


def replicate_noise_scale(replicates: ArrayLike) -> tuple[float, ...]:
    """s per dimension from R >= 2 primitives learned at one task, [R, D, N].

    s_d = largest eigenvalue of the replicates' sample covariance about their mean,
    E_d^T E_d / (R - 1) with E_d = W_d - mean(W_d) [R, N]: the same statistic as the
    "linear_mle" reading (largest eigenvalue of a residual covariance), but of pure learning
    noise, with R - 1 degrees of freedom (one mean estimated). Floored at the smallest s the
    settings accept (1e-12) so identical replicates still give a valid (tiny) s.
    """
    w = np.asarray(replicates, dtype=float)
    if w.ndim != 3 or w.shape[0] < 2:
        raise ValueError(f"replicates must be [R >= 2, D, N], got {list(w.shape)}")
    if not np.all(np.isfinite(w)):
        raise ValueError("replicates must be finite")
    r = w.shape[0]
    out = []
    for d in range(w.shape[1]):
        e = w[:, d] - w[:, d].mean(axis=0)
        out.append(max(_largest_mle_eig(e) * r / (r - 1), REPLICATE_SCALE_MIN))
    return tuple(float(v) for v in out)


@dataclass(frozen=True)
class SelectionResult:
    """Result of `select_orders`.

    orders : chosen order per dimension; table[criterion][d][order] : cost of every admissible
    order; noise_scale : s used by modified BIC per dimension; n_samples : K.
    """

    criterion: str
    orders: tuple[int, ...]
    table: dict[str, list[dict[int, float]]]
    noise_scale: tuple[float, ...]
    n_samples: int

    def chosen(self, criterion: str) -> tuple[int, ...]:
        """Orders another criterion of the table would pick (lowest cost; ties: lower order)."""
        return _lowest(self.table[criterion])

    def to_dict(self, dims: Sequence[str] | None = None) -> dict[str, Any]:
        """The one JSON form (the service stores and serves it), keyed by the dimensions' names
        ``dims`` (default "0", "1", ...)::

            {"criterion": "modified_bic", "orders": {"y": 2, "z": 0},
             "choices": {"modified_bic": {"y": 2, "z": 0}, "aic": {"y": 4, "z": 0}, ...},
             "table": {"modified_bic": {"y": {"0": 812.5, "1": 40.1, ...}, "z": {...}}, ...},
             "noise_scale": {"y": 0.013, "z": 0.002}, "n_samples": 5}

        ``choices`` holds every criterion's choice (`chosen`); a cost is null where it is
        infinite (the order cannot be scored: AICc with K - J - 1 <= 0, LOO with a leverage
        of 1); orders are strings (JSON object keys).
        """
        names = _names(dims, len(self.orders))

        def by_dim(values: Sequence[Any]) -> dict[str, Any]:
            return dict(zip(names, values, strict=True))

        return {
            "criterion": self.criterion,
            "orders": by_dim([int(o) for o in self.orders]),
            "choices": {c: by_dim([int(o) for o in self.chosen(c)]) for c in self.table},
            "table": {c: by_dim([{str(p): _number(v) for p, v in sorted(col.items())}
                                 for col in cols]) for c, cols in self.table.items()},
            "noise_scale": by_dim([_number(v) for v in self.noise_scale]),
            "n_samples": int(self.n_samples),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], dims: Sequence[str] | None = None
                  ) -> SelectionResult:
        """The inverse of to_dict. ``dims`` gives the dimensions' order (a JSON object's key
        order is not kept by every store: PostgreSQL's JSONB sorts keys); default: the order of
        ``noise_scale``'s keys. The orders and choices are derived from the table, so a form
        without them (the service's model versions before migration 0006) reads the same."""
        names = list(dims) if dims is not None else list(d["noise_scale"])
        table = {c: [{int(p): math.inf if v is None else float(v) for p, v in cols[n].items()}
                     for n in names] for c, cols in d["table"].items()}
        return cls(criterion=d["criterion"], orders=_lowest(table[d["criterion"]]), table=table,
                   noise_scale=tuple(math.inf if d["noise_scale"][n] is None
                                     else float(d["noise_scale"][n]) for n in names),
                   n_samples=int(d["n_samples"]))


def _names(dims: Sequence[str] | None, n_dims: int) -> list[str]:
    names = [str(d) for d in range(n_dims)] if dims is None else list(dims)
    if len(names) != n_dims:
        raise ValueError(f"{len(names)} dimension names for {n_dims} dimensions")
    return names


def _number(value: float) -> float | None:
    # JSON (and PostgreSQL's JSONB) has no infinity: null is an infinite cost.
    return float(value) if math.isfinite(value) else None


def _lowest(columns: list[dict[int, float]]) -> tuple[int, ...]:
    """Per dimension, the order of lowest cost (ties: the lower order)."""
    return tuple(min(col, key=lambda p: (col[p], p)) for col in columns)


def n_basis(n_params: int, order: int) -> int:
    """J: monomials of total degree <= order in n_params variables."""
    return math.comb(order + n_params, n_params)


def admissible_orders(n_samples: int, n_params: int, settings: SelectionSettings) -> list[int]:
    """Orders allowed for K samples (module docstring)."""
    limit = max(1, n_samples - 1) if settings.admissible == "j_below_k" else n_samples
    return [p for p in range(settings.max_order + 1) if n_basis(n_params, p) <= limit]


def _largest_mle_eig(resid: np.ndarray) -> float:
    """Largest eigenvalue of E^T E / K (eq. 20); E E^T has the same nonzero spectrum, so the
    smaller of the two Gram matrices is decomposed."""
    k, n = resid.shape
    gram = resid @ resid.T if k <= n else resid.T @ resid
    return float(np.linalg.eigvalsh(gram / k)[-1])


def _fits(xn: np.ndarray, w: np.ndarray, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Residuals [K, D, N] and hat-matrix diagonal [K] of the order-p least-squares fit."""
    phi = design_matrix(xn, order)
    q, r = np.linalg.qr(phi)
    rank = int(np.sum(np.abs(np.diag(r)) > 1e-10 * max(1.0, np.abs(r).max())))
    if rank < phi.shape[1]:
        # Rank-deficient design (repeated tasks): fall back to an SVD-based fit.
        u, sv, _ = np.linalg.svd(phi, full_matrices=False)
        q = u[:, sv > 1e-10 * sv[0]]
    flat = w.reshape(w.shape[0], -1)
    resid = flat - q @ (q.T @ flat)
    return resid.reshape(w.shape), np.sum(q**2, axis=1)


def criterion_costs(criteria: list[str] | tuple[str, ...], rss: float, j: int, k: int,
                    n_kernels: int, scale: float, floor: float) -> dict[str, float]:
    """Cost of one order of one dimension under each criterion but ``loo`` (module docstring).

    rss : RSS = tr(E^T E) of the order's fit; j : J; k : K; n_kernels : N; scale : s of the
    modified BIC; floor : the floor of the isotropic MLE variance sigma^2 = RSS / (K N).
    B_M = RSS / s + J log K; -2 log p = K N log max(sigma^2, floor) + K N; AIC = -2 log p + 2J;
    BIC = -2 log p + J log K; AICc = AIC + 2J(J + 1) / (K - J - 1) (+inf where K - J - 1 <= 0).
    """
    kn = k * n_kernels
    nll2 = kn * math.log(max(rss / kn, floor)) + kn   # -2 log p, isotropic MLE
    formulas = {
        "modified_bic": lambda: rss / scale + j * math.log(k),
        "aic": lambda: nll2 + 2 * j,
        "bic": lambda: nll2 + j * math.log(k),
        "aicc": lambda: nll2 + 2 * j + (2 * j * (j + 1) / (k - j - 1) if k - j - 1 > 0
                                        else math.inf),
    }
    return {c: formulas[c]() for c in criteria}


def mle_variance_floor(settings: SelectionSettings, spread: float) -> float:
    """Floor of sigma^2 for aic/bic/aicc: variance_floor times the spread of W_d about its mean,
    spread = RSS_0 / (K N) (or times 1 where the spread is 0)."""
    return settings.variance_floor * (spread if spread > 0 else 1.0)


def noise_scales(settings: SelectionSettings, n_dims: int,
                 linear_eig: Callable[[int], float] | None,
                 constant_eig: Callable[[int], float]) -> list[float]:
    """s per dimension for the modified BIC (module docstring).

    linear_eig(d) / constant_eig(d) : largest eigenvalue of E^T E / K of the order-1 / order-0
    fit of dimension d (linear_eig None when the linear fit interpolates, K <= J_1); called only
    for noise_scale "linear_mle", constant_eig only where the linear value is not > 0.
    """
    settings.check_dimensions(n_dims)
    if settings.replicate_scale is not None:  # noise_scale "replicates" (SelectionSettings)
        return [float(v) for v in settings.replicate_scale]
    if isinstance(settings.noise_scale, str):
        scales = []
        for d in range(n_dims):
            s = linear_eig(d) if linear_eig is not None else 0.0
            if not s > 0:
                s = constant_eig(d)
            scales.append(s if s > 0 else 1.0)
        return scales
    return [float(settings.noise_scale)] * n_dims


def select_orders(tasks: ArrayLike, weights: ArrayLike, settings: SelectionSettings | None = None,
                  criteria: tuple[str, ...] = CRITERIA, *,
                  domain: ArrayLike | None = None) -> SelectionResult:
    """Score every admissible order of every dimension with every criterion in `criteria`.

    Parameters
    ----------
    tasks : [K, P] tasks (a 1-D array is K scalar tasks).
    weights : [K, D, N] DMP weights of the K primitives.
    criteria : which criteria to compute (the settings' criterion is always added).
    domain : fixed task domain [P, 2] for the normalisation (module docstring), or None for the
        tasks' own bounds.

    Returns
    -------
    SelectionResult with the settings' criterion's choice per dimension and the full table.
    """
    settings = settings or SelectionSettings()
    x = as_tasks(tasks)
    w = as_weights(weights, x.shape[0])
    k, n_dims, n_kernels = w.shape
    criteria = tuple(dict.fromkeys((*criteria, settings.criterion)))
    unknown = set(criteria) - set(CRITERIA)
    if unknown:
        raise ValueError(f"unknown criteria {sorted(unknown)}; choose from {CRITERIA}")
    normalizer = (Normalizer.fit(x) if domain is None
                  else Normalizer.from_domain(as_domain(domain, x.shape[1])))
    xn = normalizer(x)
    orders = admissible_orders(k, x.shape[1], settings)
    fits = {p: _fits(xn, w, p) for p in orders}

    # Noise scale s per dimension for the modified BIC. The linear fit is needed even when
    # order 1 itself is not admissible or not scored.
    lin = None
    if settings.noise_scale == "linear_mle" and n_basis(x.shape[1], 1) < k:
        lin = fits.get(1) or _fits(xn, w, 1)
    scales = noise_scales(
        settings, n_dims, None if lin is None else lambda d: _largest_mle_eig(lin[0][:, d]),
        lambda d: _largest_mle_eig(fits[0][0][:, d]))

    table: dict[str, list[dict[int, float]]] = {c: [{} for _ in range(n_dims)] for c in criteria}
    kn = k * n_kernels
    for d in range(n_dims):
        floor = mle_variance_floor(settings, float(np.sum((w[:, d] - w[:, d].mean(axis=0)) ** 2))
                                   / kn)
        for p in orders:
            resid, hat = fits[p]
            e = resid[:, d]
            rss = float(np.sum(e**2))
            j = n_basis(x.shape[1], p)
            costs = criterion_costs([c for c in criteria if c != "loo"], rss, j, k, n_kernels,
                                    scales[d], floor)
            for c in criteria:
                if c == "loo":
                    lev = 1.0 - hat
                    v = (float(np.mean(np.sum((e / lev[:, None]) ** 2, axis=1)))
                         if np.all(lev > 1e-9) else math.inf)
                else:
                    v = costs[c]
                table[c][d][p] = v
    return SelectionResult(criterion=settings.criterion, orders=_lowest(table[settings.criterion]),
                     table=table,
                     noise_scale=tuple(scales), n_samples=k)


def fit_global_model(
        tasks: ArrayLike, weights: ArrayLike, settings: SelectionSettings | None = None,
        criteria: tuple[str, ...] = CRITERIA, *,
        domain: ArrayLike | None = None) -> tuple[PolynomialModel, SelectionResult]:
    """Select the order per dimension, then fit the global model at those orders (both with
    the same normalisation: `domain`, or the tasks' bounds when None)."""
    selection = select_orders(tasks, weights, settings, criteria, domain=domain)
    model = PolynomialModel(selection.orders, domain=domain).fit(tasks, weights)
    return model, selection
