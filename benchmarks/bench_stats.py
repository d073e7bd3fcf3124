"""Sufficient statistics (gpdmp.stats): accuracy of three candidate forms against the full fit,
and the cost of an insert + refit against the full refit at K = 10 ... 100,000.

Candidates, each updated one primitive at a time (an insert adds, a retraction subtracts):
- "float64 Gram": H, B, S summed in float64, RSS_p as the Schur complement tr(S) - ||C_p||^2
  from a float64 Cholesky (least squares on the eigen-factor where H_p is singular);
- "float64 R factor": the upper-triangular factor of [Phi, W_d] per dimension, Givens rotations
  for an insert and hyperbolic rotations (the mixed form of Bojanczyk et al.) for a retraction,
  RSS_p = ||R[J_p:, J:]||_F^2;
- "double-word Gram": gpdmp.stats.SufficientStats (the sums and the factor in ~106-bit
  double words).
The reference is the full path on the remaining primitives (gpdmp.selection with the same
fixed domain; its RSS from the same QR/SVD projection select_orders uses).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from gpdmp.model import Normalizer, design_matrix
from gpdmp.power import CorrelatedNoise
from gpdmp.selection import (
    SelectionSettings,
    _fits,
    fit_global_model,
    n_basis,
    select_orders,
)
from gpdmp.stats import STATS_CRITERIA, SufficientStats

N = 55
DOMAINS = {1: np.array([[0.2, 0.6]]), 2: np.array([[0.2, 0.6], [0.0, 0.1]])}


def realistic(rng: np.random.Generator, k: int, n_params: int,
              tasks: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Tasks [K, P] clustered in 0.33-0.37 m (and 0.02-0.05 for a second component), weights
    [K, 2, N] of magnitude 1e3-1e4 varying smoothly with the task, plus PoWER-like correlated
    noise (std ~10 mid-way)."""
    if tasks is None:
        tasks = rng.uniform(0.33, 0.37, (k, n_params))
        if n_params == 2:
            tasks[:, 1] = rng.uniform(0.02, 0.05, k)
    grid = np.linspace(0, 1, N)
    base = np.stack([6000 * np.sin(np.pi * grid) + 2000, -4000 * np.cos(2 * np.pi * grid) + 1000])
    t = tasks[:, 0] - 0.35
    trend = 1 + 3 * t + 20 * t**2 + 40 * t**3
    if n_params == 2:
        trend = trend * (1 + 2 * (tasks[:, 1] - 0.035))
    noise = CorrelatedNoise(N)
    w = base[None] * trend[:, None, None] + np.stack(
        [noise.sample(rng, tasks.shape[0], 0.1) for _ in range(2)], axis=1)
    return tasks, w


class GramF64:
    """Candidate 1: the sums in float64."""

    def __init__(self, domain: np.ndarray, max_order: int = 4) -> None:
        self.normalizer, self.max_order = Normalizer.from_domain(domain), max_order
        self.g: np.ndarray | None = None

    def _row(self, task: np.ndarray, w: np.ndarray) -> np.ndarray:
        phi = design_matrix(self.normalizer(np.atleast_2d(task)), self.max_order)[0]
        return np.stack([np.concatenate([phi, wd]) for wd in w])       # [D, J + N]

    def update(self, task: np.ndarray, w: np.ndarray, sign: float) -> None:
        a = self._row(task, w)
        outer = sign * a[:, :, None] * a[:, None, :]
        self.g = outer if self.g is None else self.g + outer

    def rss(self, jp: int, j: int) -> np.ndarray:
        assert self.g is not None
        out = []
        for g in self.g:
            h, b, s = g[:jp, :jp], g[:jp, j:], g[j:, j:]
            try:
                v = np.linalg.solve(h, b) if np.linalg.cholesky(h) is not None else b
            except np.linalg.LinAlgError:   # singular in float64: the eigen-factor's range
                vals, vecs = np.linalg.eigh(h)
                keep = vals > 1e-14 * max(vals[-1], 1.0)
                v = vecs[:, keep] @ ((vecs[:, keep].T @ b) / vals[keep, None])
            out.append(np.trace(s) - np.sum(b * v))
        return np.array(out)


class FactorF64:
    """Candidate 2: R of [Phi, W_d] per dimension, Givens in, hyperbolic out."""

    def __init__(self, domain: np.ndarray, max_order: int = 4) -> None:
        self.normalizer, self.max_order = Normalizer.from_domain(domain), max_order
        self.r: np.ndarray | None = None
        self.breakdowns = 0

    def insert_many(self, tasks: np.ndarray, w: np.ndarray) -> None:
        """Inserts by Householder QR of [R; rows] (orthogonal like the Givens path, faster)."""
        phi = design_matrix(self.normalizer(tasks), self.max_order)
        rows = [np.hstack([phi, w[:, d]]) for d in range(w.shape[1])]
        if self.r is None:
            self.r = np.zeros((len(rows), rows[0].shape[1], rows[0].shape[1]))
        for d, a in enumerate(rows):
            r = np.asarray(np.linalg.qr(np.vstack([self.r[d], a]), mode="r"))
            self.r[d] = np.zeros_like(self.r[d])
            self.r[d][:r.shape[0]] = r

    def update(self, task: np.ndarray, w: np.ndarray, sign: float) -> None:
        phi = design_matrix(self.normalizer(np.atleast_2d(task)), self.max_order)[0]
        a = np.stack([np.concatenate([phi, wd]) for wd in w])
        if self.r is None:
            self.r = np.zeros((a.shape[0], a.shape[1], a.shape[1]))
        r = self.r
        for i in range(a.shape[1]):
            ri, ai = r[:, i, i], a[:, i]
            if sign > 0:
                rad = np.hypot(ri, ai)
                c = np.where(rad > 0, ri / np.where(rad > 0, rad, 1), 1.0)
                s = np.where(rad > 0, ai / np.where(rad > 0, rad, 1), 0.0)
                row = r[:, i, i:].copy()
                r[:, i, i:] = c[:, None] * row + s[:, None] * a[:, i:]
                a[:, i:] = -s[:, None] * row + c[:, None] * a[:, i:]
            else:
                with np.errstate(divide="ignore", invalid="ignore"):
                    rho = np.where(ri != 0, ai / ri, 0.0)
                c2 = (1 - rho) * (1 + rho)
                self.breakdowns += int(np.sum(c2 <= 0))
                c = np.sqrt(np.maximum(c2, 0.0))
                with np.errstate(divide="ignore", invalid="ignore"):
                    r[:, i, i] = c * ri
                    r[:, i, i + 1:] = np.where(c[:, None] > 0, (r[:, i, i + 1:] - rho[:, None]
                                                               * a[:, i + 1:]) / c[:, None], 0.0)
                    a[:, i + 1:] = c[:, None] * a[:, i + 1:] - rho[:, None] * r[:, i, i + 1:]

    def rss(self, jp: int, j: int) -> np.ndarray:
        """||R[J_p:, J:]||^2, or least squares on the rows of R (a pseudo-data set with the
        same Gram matrix) where R[:J_p, :J_p] is singular (repeated tasks)."""
        assert self.r is not None
        out = []
        for r in self.r:
            diag = np.abs(np.diag(r)[:jp])
            if np.all(diag > 1e-10 * max(1.0, np.abs(r[:jp, :jp]).max())):
                out.append(np.sum(r[jp:, j:] ** 2))
            else:
                coef = np.linalg.lstsq(r[:, :jp], r[:, j:], rcond=1e-10)[0]
                out.append(np.sum((r[:, j:] - r[:, :jp] @ coef) ** 2))
        return np.array(out)


def reference_rss(tasks: np.ndarray, w: np.ndarray, domain: np.ndarray, order: int
                  ) -> np.ndarray:
    """RSS per dimension of the full path's fit (select_orders' projection)."""
    resid, _ = _fits(Normalizer.from_domain(domain)(tasks), w, order)
    return np.sum(resid**2, axis=(0, 2))


def _orders(k: int, n_params: int, max_order: int = 4) -> list[int]:
    return [p for p in range(max_order + 1) if n_basis(n_params, p) <= k]


def _rel(a: np.ndarray, b: np.ndarray, scale: np.ndarray) -> float:
    with np.errstate(divide="ignore", invalid="ignore"):
        return float(np.max(np.abs(a - b) / scale))


def table_error(stats: SufficientStats, tasks: np.ndarray, w: np.ndarray,
                settings: SelectionSettings) -> tuple[float, bool]:
    """Largest |cost - cost_full| / max(|cost_full|, 1) over the table's finite entries, and
    whether every criterion's chosen orders are the same."""
    ours = stats.select(settings)
    full = select_orders(tasks, w, settings, STATS_CRITERIA, domain=stats.domain)
    err = 0.0
    for c, cols in full.table.items():
        for d, col in enumerate(cols):
            for p, v in col.items():
                if math.isfinite(v):
                    err = max(err, abs(ours.table[c][d][p] - v) / max(abs(v), 1.0))
                elif ours.table[c][d][p] != v:
                    err = math.inf
    same = all(ours.chosen(c) == full.chosen(c) for c in full.table)
    return err, same


def run_case(rng: np.random.Generator, tasks: np.ndarray, w: np.ndarray,
             ops: list[tuple[int, int]], checkpoints: set[int] | None,
             settings: SelectionSettings, candidates: bool = True,
             bulk_factor: bool = False) -> list[dict]:
    """Apply ops (sign, index) one at a time to every candidate; the first time K is in
    checkpoints after a retraction or at the end of a run of inserts (None: after the last op),
    compare with the full path on the primitives then held. bulk_factor: the R factor takes
    each run of inserts in one Householder QR (orthogonal like Givens, faster; retractions stay
    one at a time)."""
    n_params = tasks.shape[1]
    domain = DOMAINS[n_params]
    j = n_basis(n_params, 4)
    stats = SufficientStats(domain, 2, N)
    gram, factor = GramF64(domain), FactorF64(domain)
    held: list[int] = []
    rows = []
    for step, (sign, i) in enumerate(ops):
        if sign > 0:
            stats.add(tasks[i], w[i])
            held.append(i)
        else:
            stats.remove(tasks[i], w[i])
            held.remove(i)
        if candidates:
            gram.update(tasks[i], w[i], sign)
            if sign < 0 or not bulk_factor:
                factor.update(tasks[i], w[i], sign)
            elif step + 1 == len(ops) or ops[step + 1][0] < 0:   # the end of a run of inserts
                start = step
                while start > 0 and ops[start - 1][0] > 0:
                    start -= 1
                run = np.array([j for _, j in ops[start:step + 1]])
                factor.insert_many(tasks[run], w[run])
        k = len(held)
        last = step + 1 == len(ops)
        settled = sign < 0 or last or ops[step + 1][0] < 0   # not in the middle of inserts
        if checkpoints is None and last or checkpoints and k in checkpoints and settled:
            checkpoints = checkpoints and checkpoints - {k}
            sub = np.array(held)
            errs = {"gram": 0.0, "factor": 0.0, "dw": 0.0}
            # RSS errors relative to RSS_0 where the order interpolates (RSS_p ~ 0).
            ref0 = reference_rss(tasks[sub], w[sub], domain, 0)
            for p in _orders(k, n_params):
                jp = n_basis(n_params, p)
                ref = reference_rss(tasks[sub], w[sub], domain, p)
                scale = np.where(ref > 1e-12 * ref0, ref, np.maximum(ref0, 1e-300))
                sel_rss = np.array(stats.rss(p))
                errs["dw"] = max(errs["dw"], _rel(sel_rss, ref, scale))
                if candidates:
                    errs["gram"] = max(errs["gram"], _rel(gram.rss(jp, j), ref, scale))
                    errs["factor"] = max(errs["factor"], _rel(factor.rss(jp, j), ref, scale))
            cost, same = table_error(stats, tasks[sub], w[sub], settings)
            rows.append(dict(k=k, cost=cost, same=same, breakdowns=factor.breakdowns, **errs))
    return rows


def accuracy_study(seed: int = 0, big: int = 100_000) -> str:
    rng = np.random.default_rng(seed)
    default = SelectionSettings()
    loose = SelectionSettings(admissible="j_at_most_k")
    cases: list[tuple[str, list[dict]]] = []

    def inserts(n_params: int, k: int, settings: SelectionSettings = default,
                tasks: np.ndarray | None = None) -> list[dict]:
        t, w = realistic(rng, k, n_params, tasks)
        return run_case(rng, t, w, [(1, i) for i in range(k)], {k}, settings)

    for n_params in (1, 2):
        for k in (10, 1000):
            cases.append((f"P = {n_params}, K = {k}, inserts only", inserts(n_params, k)))
    cases.append(("K = 1 (P = 1)", inserts(1, 1)))
    cases.append(("K = 2 (P = 1)", inserts(1, 2)))
    cases.append(("K = 2 (P = 2)", inserts(2, 2)))
    cases.append(("interpolating: K = J = 5, j_at_most_k (P = 1)", inserts(1, 5, loose)))
    cases.append(("interpolating: K = J = 6, j_at_most_k (P = 2)", inserts(2, 6, loose)))
    repeated = np.repeat([[0.33], [0.34], [0.37]], 4, axis=0)
    cases.append(("repeated tasks: 12 primitives at 3 lengths (P = 1)",
                  inserts(1, 12, tasks=repeated)))
    line = np.column_stack([np.linspace(0.33, 0.37, 12), np.full(12, 0.03)])
    cases.append(("repeated component: 12 tasks on a line (P = 2)", inserts(2, 12, tasks=line)))
    same_task = np.full((6, 1), 0.35)
    cases.append(("one task repeated 6 times (P = 1)", inserts(1, 6, tasks=same_task)))

    # A high-leverage primitive (a length far from the cluster) added among 500, retracted.
    t, w = realistic(rng, 500, 1)
    far, w_far = realistic(rng, 1, 1, tasks=np.array([[0.55]]))
    t, w = np.vstack([t, far]), np.concatenate([w, w_far])
    ops = [(1, i) for i in range(250)] + [(1, 500)] + [(1, i) for i in range(250, 500)]
    ops += [(-1, 500)]
    cases.append(("one far task (0.55 m) among 500, then retracted (P = 1)",
                  run_case(rng, t, w, ops, None, default)))
    # Retraction down to K = 0 from 200 (random order).
    t, w = realistic(rng, 200, 1)
    ops = [(1, i) for i in range(200)] + [(-1, int(i)) for i in rng.permutation(200)]
    for row in run_case(rng, t, w, ops, {100, 60, 59, 30, 10, 5, 3, 2, 1}, default):
        cases.append((f"200 inserts, retractions down to K = {row['k']} (P = 1)", [row]))
    # A large K: inserts, then retractions down to a few.
    t, w = realistic(rng, big, 1)
    ops = [(1, i) for i in range(big)] + [(-1, int(i)) for i in rng.permutation(big)[:big - 3]]
    for row in run_case(rng, t, w, ops, {big, 1000, 100, 10, 3}, default, bulk_factor=True):
        label = "inserts" if row["k"] == big else f"then retractions down to K = {row['k']}"
        cases.append((f"{big:,} {label} (P = 1)", [row]))

    def fmt(v: float) -> str:
        return "breaks down" if not math.isfinite(v) or v > 1 else f"{v:.1e}"

    lines = ["## Sufficient statistics: accuracy against the full fit", "",
             "Realistic data: lengths uniform in 0.33-0.37 m normalised by the skill's limits "
             "0.2-0.6 m (second component 0.02-0.05 in limits 0-0.1 for P = 2), weights "
             "[K, 2, 55] of magnitude 1e3-1e4 varying smoothly with the task plus PoWER-like "
             "correlated noise (std ~10), orders 0-4. RSS error: max over dimensions and "
             "admissible orders of |RSS - RSS_full| / RSS_full (/ RSS_0 where the fit "
             "interpolates, RSS_full < 1e-12 RSS_0). Cost error (double-word Gram = "
             "`gpdmp.stats`, against `select_orders` with the same domain): max over the "
             "table (modified_bic, aic, bic, aicc; default settings, j_at_most_k where said) "
             "of |cost - cost_full| / max(|cost_full|, 1). 'Orders' = every criterion's "
             "chosen orders identical. 'breaks down' = error above 1 (the hyperbolic downdate "
             "met c^2 <= 0: below K = J + N every sample has leverage one).", "",
             "| case | RSS err float64 Gram | RSS err float64 R factor (downdate breakdowns "
             "so far) | RSS err double-word Gram | cost err (double-word) | orders identical |",
             "|---|---|---|---|---|---|"]
    for name, rows in cases:
        for r in rows:
            lines.append(f"| {name} | {fmt(r['gram'])} | {fmt(r['factor'])} ({r['breakdowns']}) "
                         f"| {fmt(r['dw'])} | {fmt(r['cost'])} | {'yes' if r['same'] else 'NO'} |")
    lines.append("")
    return "\n".join(lines)


def _round_robin(fns: dict[str, Callable[[], object]], repeats: int) -> dict[str, float]:
    for fn in fns.values():
        fn()
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {name: float(np.min(v)) for name, v in times.items()}


def _refit_times(rng: np.random.Generator, k: int, settings: SelectionSettings
                 ) -> dict[str, float]:
    """Least seconds (the least disturbed call on a shared machine) at K primitives of: the
    full refit on K + 1 (4 criteria; with LOO), an add + remove pair, and add + fit + remove
    (so K stays fixed between calls)."""
    tasks, w = realistic(rng, k + 1, 1)
    stats = SufficientStats.from_primitives(DOMAINS[1], tasks[:k], w[:k])
    new_t, new_w = tasks[k], w[k]

    def full4() -> object:
        return fit_global_model(tasks, w, settings, STATS_CRITERIA, domain=DOMAINS[1])

    def full_loo() -> object:
        return fit_global_model(tasks, w, settings, domain=DOMAINS[1])

    def add_remove() -> object:
        stats.add(new_t, new_w)
        return stats.remove(new_t, new_w)

    def add_fit_remove() -> object:
        stats.add(new_t, new_w)
        out = stats.fit(settings)
        stats.remove(new_t, new_w)
        return out

    return _round_robin({"full4": full4, "loo": full_loo, "pair": add_remove,
                         "inc": add_fit_remove}, 7 if k >= 100_000 else 21)


def bench_refit(ks: tuple[int, ...] = (10, 1_000, 10_000, 100_000)) -> str:
    """Per insert: the full refit (select_orders + PolynomialModel.fit over all K, the four
    criteria the statistics give; and with LOO as the service runs it today) against
    SufficientStats.add + fit (select + model), best of calls in turn."""
    rng = np.random.default_rng(1)
    settings = SelectionSettings()
    lines = ["## Insert + refit: full refit against the sufficient statistics (P = 1, D = 2, "
             "N = 55, orders 0-4)", "",
             "| K | full refit ms (4 criteria) | full refit ms (with LOO) | statistics: add ms "
             "| statistics: add + select + model ms | full (4 criteria) / statistics |",
             "|---|---|---|---|---|---|"]
    for k in ks:
        t = _refit_times(rng, k, settings)
        add = t["pair"] / 2             # an add costs what a remove does
        inc = t["inc"] - add            # add + fit, without the remove that restores K
        lines.append(f"| {k:,} | {1e3 * t['full4']:.2f} | {1e3 * t['loo']:.2f} | "
                     f"{1e3 * add:.3f} | {1e3 * inc:.2f} | {t['full4'] / inc:.1f}x |")
    size1 = len(SufficientStats(DOMAINS[1], 2, N).to_bytes())
    size2 = len(SufficientStats(DOMAINS[2], 2, N).to_bytes())
    lines += ["", "Best of calls in turn (7 rounds at K = 100,000, 21 below), one BLAS "
              "thread; 'add' is half an add + retraction pair. The statistics' columns do not "
              "depend on K; the full refit grows linearly. Serialised statistics (`to_bytes`, "
              f"max order 4, N = 55, D = 2): {size1:,} bytes for P = 1, {size2:,} bytes for "
              "P = 2 (`to_dict`: base64 of the same, 4/3 of it).", ""]
    return "\n".join(lines)


def main() -> None:
    print(bench_refit())
    print(accuracy_study(big=2000))


if __name__ == "__main__":
    main()
