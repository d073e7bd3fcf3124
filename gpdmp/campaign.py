"""Campaign planner: which task to learn next, when to validate, and when a task range is covered.

A campaign asks that a skill work over a task range (``{"length": (0.30, 0.45)}``) and spends
robot trials until held-out validity covers it. This module is the pure core of that loop (numpy
only; no service, worker or simulator): the candidate grid, the one definition of coverage, and
the choice of the next steps. The service (``gpdmp.service``) and the experiment
(``gpdmp-worker experiment campaigns``) feed it a `CampaignState` and run what it returns.

Vocabulary and shapes
---------------------
- A task is a dict ``name -> float`` (P task parameters); a range is ``name -> (lo, hi)``.
  Axes are always taken in sorted name order; arrays of tasks are [M, P] in that order.
- Normalised coordinates: u_i = (l_i - lo_i) / (hi_i - lo_i), so the range is [0, 1]^P; every
  distance here (``min_distance``, the frontier bandwidth) is Euclidean in u.
- Candidates: the grid of ``n_per_axis`` evenly spaced values per axis (`candidates`), M tasks.
  Validations evaluate the model at the candidates; learning picks among them.

Coverage (`coverage`, one definition, shared with the experiments)
------------------------------------------------------------------
A candidate is *valid* when its held-out success rate successes / trials >= ``threshold``
(``VALID_RATE`` = 0.9, the reproduction's rule). A candidate with trials = 0 was not run: the
model's predicted policy there is outside the robot's limits (gpdmp.safety), so it is *not valid* (a
policy the robot may not run does not work there) and no rollout counts for it. For one task
parameter the coverage is the widest contiguous run of valid candidates (widest = largest hi - lo;
ties: the lowest), ``{"length": [lo, hi]}``, or None when no candidate is valid. For P > 1
parameters the candidates must form a grid and the coverage is the largest axis-aligned box of grid
cells that are all valid (largest = volume prod_i (hi_i - lo_i), then number of cells, then the
first in grid order); in one dimension a box is a run, so both are the same rule. `valid_fraction`
gives the fraction of valid candidates beside it. `covers` says whether the coverage contains a
range.

Curtailed validation (`curtail_at`, `decided`)
----------------------------------------------
With n draws per candidate and a threshold t, the candidate is valid iff successes >= k =
ceil(t n). So its decision is fixed once s >= k (valid whatever follows) or f > n - k (invalid),
s and f the successes and failures of the trials run so far in draw order. A validation that
stops each candidate's trials as soon as the decision is fixed at *every* threshold it serves
gives, at each of them, exactly the decision of the n draws (the stored s / (s + f) is >= t iff
the full s_n / n is), with fewer trials. The stored successes and trials are then those of the
trials run: the rate is no longer an unbiased estimate of the success probability (it is biased
towards the decision), only the decision at those thresholds is the full one.

The loop (`next_steps`)
-----------------------
1. Nothing once the range is covered by the latest validation (of the version it tested, which
   may be older than the current one while other workers' learning goes on: that version is
   the campaign's result), or once the rollouts spent reach the budget (`finished` says which).
2. Rounds: learning and validation take turns, and each waits for the other to end.
   - A validation is pending: nothing (the next choice waits for its result).
   - The current model version is newer than the latest validation's: validate it (one step,
     ``task`` None) once no learn step is pending; while one is, nothing (the version is about
     to change again: the round's learning is validated once, as a whole).
   - Otherwise (validated, or nothing learned yet): learn on every free slot (3.).
   With one worker this is learn, validate, learn, ...; with N, up to N tasks are learned at
   once, each chosen on validated information. Measured before (benchmarks/results/
   campaigns.md): with 2 workers validating whenever a version was new, one at a time or
   not, spent 3.7-4.5x the rollouts of one worker and took 3-4x its wall time, learning
   tasks chosen on validations that were out of date.
3. Learn on the remaining free slots, by plan:
   - ``fixed``: the given tasks in order, each once;
   - ``grid``: `grid_tasks` (evenly spaced, their number from the budget), the one farthest
     from every learned and pending task next (max-min distance; ties: grid order), each once;
   - ``random``: uniform in the range;
   - ``active``: the rule below.
   In a batch (``n_free`` > 1) no two learn tasks, nor a learn task and a pending one, are closer
   than ``min_distance`` (a candidate that is too close is skipped; random redraws).

The active rule
---------------
For each candidate c (u its normalised task), with the latest validity evaluation giving the
held-out success rate q(c) at c (None: untested) and the model's predictive variance v_d(c) per
DMP dimension d (`predictive_variance`: sigma_d^2 phi_d(c)^T (Phi_d^T Phi_d + lambda I)^-1
phi_d(c)):

    score(c) = V(c) * F(c) * A(c) / C(c)

    V(c) = (1/D) sum_d v_d(c) / max_c' v_d(c')       where the model is uncertain (1 if no model)
    F(c) = 1 if q(c) is None; 1 - q(c) if q(c) < threshold; 0 if c is valid   (still to gain)
    A(c) = exp(-dist(u, B)^2 / (2 h^2))              next to the covered box B (1 if none)
    C(c) = r_bar * (1 + dist(u, L) / rho) * (1 + n(c))   expected rollouts to learn at c

with q(c) None also where the candidate was not run (trials 0: its prediction is outside the
robot's limits, so F = 1 there), dist(u, B) the distance from u to the covered box (0 inside), L
the learned tasks, r_bar the mean rollouts of the learned tasks so far (``prior_cost`` before
any), h = ``frontier_width``, rho = ``cost_scale`` (the anchors, e.g. the demonstration's task,
count in L), and n(c) the number of learned tasks within ``min_distance / 2`` of c (the times c
was learned already: 0 except for a re-learn, below). So the score is the expected gain per
robot trial: uncertain, not yet valid, next to what already works, and cheap (learning starts
from the model's prediction, and a task far from every learned one costs PoWER more).

Re-learning. Let N(c) be the learned tasks within ``min_distance / 2`` of c, each with the model
version v_l its primitive first entered (None: its learning gave no primitive). c is excluded
(score 0) when some l in N(c) has v_l None or no validation since it was learned (the latest
evaluation's version < v_l): the model has not been judged with it yet. Otherwise (every l in
N(c) validated, and q(c) < threshold) c may be chosen again: learning there again, from the
model's prediction, adds another primitive at c; its cost C(c) counts the (1 + n(c)) learning
runs the task has taken so far, so a task that keeps failing gives way to new ground. A learned
task validated valid has F = 0 and is not chosen. Valid candidates (F = 0) and those with score
0 are never chosen. The chosen step's ``score`` is score(c) and its ``reason`` names the
factors (and says when it re-learns).
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gpdmp.model import PolynomialModel, design_matrix

__all__ = ["PLANS", "VALID_RATE", "CampaignState", "Evaluation", "LearnedTask", "Step",
           "active_scores", "candidates", "coverage", "covers", "curtail_at", "decided",
           "fewest_to_decide", "finished", "grid_tasks", "model_variance", "next_steps",
           "predictive_variance", "valid_fraction", "valid_runs"]

Task = dict[str, float]
Range = Mapping[str, tuple[float, float] | Sequence[float]]
Plan = Literal["fixed", "grid", "random", "active"]
PLANS: tuple[str, ...] = ("fixed", "grid", "random", "active")

VALID_RATE = 0.9
"""A task is valid when its held-out success rate is at least this (the reproduction's rule)."""

_TOL = 1e-9


# --- candidates and coverage -------------------------------------------------------------------

def _axes(task_range: Range) -> list[str]:
    if not task_range:
        raise ValueError("a range needs at least one task parameter")
    for name, bounds in task_range.items():
        lo, hi = (float(b) for b in bounds)
        if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo):
            raise ValueError(f"range of '{name}' needs finite lo < hi, got {list(bounds)}")
    return sorted(task_range)


def candidates(task_range: Range, n_per_axis: int) -> list[Task]:
    """The candidate grid: ``n_per_axis`` evenly spaced values per axis (both ends included),
    their product in grid order (the last axis, by sorted name, fastest); values rounded to 1e-6
    (so 0.30..0.45 in 16 gives 0.30, 0.31, ... exactly). n_per_axis >= 2. M = n_per_axis^P."""
    axes = _axes(task_range)
    if int(n_per_axis) < 2:
        raise ValueError(f"n_per_axis must be >= 2, got {n_per_axis}")
    values = [[round(float(v), 6) for v in np.linspace(float(task_range[a][0]),
                                                        float(task_range[a][1]),
                                                        int(n_per_axis))] for a in axes]
    return [dict(zip(axes, combo, strict=True)) for combo in itertools.product(*values)]


def valid_runs(values: Sequence[float], valid: Sequence[bool]) -> list[tuple[float, float]]:
    """The maximal runs of consecutive valid entries of a sweep ``values`` [M] (in the order
    given, normally ascending), as (first value, last value)."""
    runs: list[tuple[float, float]] = []
    i = 0
    while i < len(valid):
        if valid[i]:
            j = i
            while j + 1 < len(valid) and valid[j + 1]:
                j += 1
            runs.append((values[i], values[j]))
            i = j + 1
        else:
            i += 1
    return runs


def _is_valid(successes: Sequence[int], trials: Sequence[int], threshold: float) -> list[bool]:
    """Per task: valid (module docstring); trials 0 (not run: unsafe) is not valid."""
    if len(successes) != len(trials):
        raise ValueError("one successes and one trials count per task")
    if any(int(t) < 0 or not 0 <= int(s) <= int(t) for s, t in zip(successes, trials,
                                                                   strict=True)):
        raise ValueError("each task needs 0 <= successes <= trials")
    return [int(t) > 0 and int(s) / int(t) >= threshold
            for s, t in zip(successes, trials, strict=True)]


def _needed(threshold: float, n: int) -> int:
    """k = ceil(t n): the successes of n draws a valid task needs (1e-9: 0.9 * 20 is 18)."""
    return int(np.ceil(float(threshold) * int(n) - 1e-9))


def decided(successes: int, trials: int, n: int, thresholds: Sequence[float]) -> bool:
    """Whether ``successes`` of the first ``trials`` of n draws fix the valid / not valid
    decision of the n draws at every threshold (module docstring, "Curtailed validation")."""
    return fewest_to_decide(successes, trials, n, thresholds) == 0


def fewest_to_decide(successes: int, trials: int, n: int, thresholds: Sequence[float]) -> int:
    """The fewest further draws after which `decided` can hold (0: it holds already).

    Per threshold t (k = ceil(t n), f the failures so far): 0 when decided, else
    min(k - s, (n - k + 1) - f), all successes or all failures from here; every threshold
    must be decided, so the most of those (0 exactly when `decided`: undecided means s < k
    and f <= n - k, so a draw is left). A robot can run that many draws as one batch and never
    run a draw the curtailed count (`curtail_at`) leaves out (tested)."""
    failures = int(trials) - int(successes)
    need = 0
    for t in thresholds:
        k = _needed(t, n)
        if not (successes >= k or failures > int(n) - k):
            need = max(need, min(k - int(successes), int(n) - k + 1 - failures))
    return min(need, int(n) - int(trials))


def curtail_at(outcomes: Sequence[bool], thresholds: Sequence[float]) -> int:
    """The trials a curtailed validation runs of n = len(outcomes) draws [n] (in draw order):
    the first m after which `decided` holds at every threshold (n if never earlier)."""
    n, s = len(outcomes), 0
    for m, ok in enumerate(outcomes, start=1):
        s += bool(ok)
        if decided(s, m, n, thresholds):
            return m
    return n


def coverage(tasks: Sequence[Mapping[str, float]], successes: Sequence[int],
             trials: Sequence[int], threshold: float = VALID_RATE
             ) -> dict[str, list[float]] | None:
    """The coverage of held-out results (module docstring): ``{name: [lo, hi]}`` per task
    parameter, or None when no task is valid.

    tasks [M] (for P > 1 they must be a full grid: every combination of the values present),
    successes [M], trials [M] (>= 0; 0: not run, its prediction is unsafe: not valid) per task."""
    if not tasks:
        return None
    axes = sorted(tasks[0])
    valid = _is_valid(successes, trials, threshold)
    if len(valid) != len(tasks):
        raise ValueError("one successes and one trials count per task")
    if len(axes) == 1:
        (a,) = axes
        order = sorted(range(len(tasks)), key=lambda k: float(tasks[k][a]))
        runs = valid_runs([float(tasks[k][a]) for k in order], [valid[k] for k in order])
        if not runs:
            return None
        lo, hi = max(runs, key=lambda r: r[1] - r[0])
        return {a: [lo, hi]}
    return _box_coverage(tasks, valid, axes)


def _box_coverage(tasks: Sequence[Mapping[str, float]], valid: list[bool],
                  axes: list[str]) -> dict[str, list[float]] | None:
    values = [sorted({float(t[a]) for t in tasks}) for a in axes]
    shape = tuple(len(v) for v in values)
    if int(np.prod(shape)) != len(tasks):
        raise ValueError(f"tasks over {len(axes)} parameters must form a full grid "
                         f"({' x '.join(map(str, shape))} = {int(np.prod(shape))} tasks), "
                         f"got {len(tasks)}")
    grid = np.zeros(shape, dtype=int)
    seen = np.zeros(shape, dtype=bool)
    for t, ok in zip(tasks, valid, strict=True):
        idx = tuple(v.index(float(t[a])) for v, a in zip(values, axes, strict=True))
        seen[idx] = True
        grid[idx] = int(ok)
    if not seen.all():
        raise ValueError("tasks over several parameters must form a full grid (a cell repeats)")
    # Summed-area table: a box is all valid iff its sum equals its number of cells.
    sat = np.pad(grid, [(1, 0)] * len(shape)).cumsum(axis=0)
    for ax in range(1, len(shape)):
        sat = sat.cumsum(axis=ax)
    best: tuple[float, int] | None = None
    best_box: list[tuple[int, int]] = []
    spans = [[(i, j) for i in range(n) for j in range(i, n)] for n in shape]
    for box in itertools.product(*spans):
        cells = int(np.prod([j - i + 1 for i, j in box]))
        total = 0
        for corner in itertools.product((0, 1), repeat=len(box)):
            idx = tuple(j + 1 if c else i for (i, j), c in zip(box, corner, strict=True))
            sign = (-1) ** (len(box) - sum(corner))
            total += sign * int(sat[idx])
        if total != cells:
            continue
        volume = float(np.prod([values[d][j] - values[d][i] for d, (i, j) in enumerate(box)]))
        key = (round(volume, 12), cells)
        if best is None or key > best:
            best, best_box = key, list(box)
    if best is None:
        return None
    return {a: [values[d][i], values[d][j]] for d, (a, (i, j)) in enumerate(zip(axes, best_box,
                                                                                strict=True))}


def valid_fraction(successes: Sequence[int], trials: Sequence[int],
                   threshold: float = VALID_RATE) -> float:
    """Fraction of the evaluated tasks that are valid (0 for none)."""
    valid = _is_valid(successes, trials, threshold)
    return float(np.mean(valid)) if valid else 0.0


def covers(cov: Mapping[str, Sequence[float]] | None, task_range: Range) -> bool:
    """Whether a coverage (`coverage`) contains the whole range (to 1e-9)."""
    if cov is None:
        return False
    for a in _axes(task_range):
        if a not in cov:
            return False
        lo, hi = (float(b) for b in task_range[a])
        if not (float(cov[a][0]) <= lo + _TOL and float(cov[a][1]) >= hi - _TOL):
            return False
    return True


# --- the model's predictive variance -----------------------------------------------------------

def predictive_variance(phi_train: ArrayLike, phi_query: ArrayLike, sigma2: float = 1.0,
                        ridge: float = 1e-6) -> NDArray[np.float64]:
    """Predictive variance of one DMP dimension's w(l) = V^T phi(l) at query tasks:

        v(l) = sigma^2 phi(l)^T (Phi^T Phi + lambda I)^-1 phi(l)

    phi_train [K, J] (Phi, eq. 11, of the learned tasks), phi_query [M, J] -> [M]. sigma^2 is the
    dimension's noise variance (e.g. RSS / (K - J) of its fit, or a prior when K <= J); lambda =
    ``ridge`` (> 0) keeps it finite with fewer tasks than basis functions (a Gaussian prior on V;
    with lambda -> 0 and K >= J it is the least-squares formula). Solved by Cholesky, no inverse.
    """
    phi = np.atleast_2d(np.asarray(phi_train, dtype=float))
    q = np.atleast_2d(np.asarray(phi_query, dtype=float))
    if phi.shape[1] != q.shape[1]:
        raise ValueError(f"Phi has {phi.shape[1]} basis functions, the queries {q.shape[1]}")
    if ridge <= 0:
        raise ValueError("ridge must be > 0")
    gram = phi.T @ phi + ridge * np.eye(phi.shape[1])
    chol = np.linalg.cholesky(gram)
    z = np.linalg.solve(chol, q.T)  # [J, M]: L^-1 phi, so phi^T G^-1 phi = |z|^2
    return float(sigma2) * np.sum(z * z, axis=0)


def model_variance(model: PolynomialModel, tasks: Sequence[Mapping[str, float]],
                   weights: ArrayLike, query: Sequence[Mapping[str, float]],
                   prior_sigma2: float = 1.0, ridge: float = 1e-6) -> NDArray[np.float64]:
    """The fitted global model's predictive variance [M, D] at ``query`` tasks [M], per DMP
    dimension d (`predictive_variance` with d's order and basis): sigma_d^2 = RSS_d / (N (K -
    J_d)) from its fit to the learned ``tasks`` [K] and ``weights`` [K, D, N] when K > J_d, else
    ``prior_sigma2``. Task dicts are ordered by sorted name, as the model was fitted."""
    axes = sorted(tasks[0])
    x = np.array([[float(t[a]) for a in axes] for t in tasks])
    xq = np.array([[float(t[a]) for a in axes] for t in query])
    w = np.asarray(weights, dtype=float)
    resid = w - model.predict(x)
    xn, xqn = model.normalizer_(x), model.normalizer_(xq)
    out = []
    for d, p in enumerate(model.orders):
        phi = design_matrix(xn, p)
        k, j = phi.shape
        n = w.shape[2]
        sigma2 = (float((resid[:, d, :] ** 2).sum()) / (n * (k - j)) if k > j
                  else float(prior_sigma2))
        out.append(predictive_variance(phi, design_matrix(xqn, p), sigma2, ridge))
    return np.stack(out, axis=1)


# --- the loop ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class Step:
    """One chosen step: ``kind`` learn (at ``task``) or validate (``task`` None); ``score`` of the
    choice (the active score; 0 where a plan has none) and a one-line ``reason``."""

    kind: Literal["learn", "validate"]
    task: Task | None
    score: float
    reason: str


@dataclass(frozen=True)
class LearnedTask:
    """A task learned so far and the rollouts its learning cost (exploration + stop tests);
    ``version``: the model version its primitive first entered (None: its learning gave no
    primitive, e.g. it did not converge). The active rule may re-learn it once a validation of
    that version or a later one found it not valid (module docstring)."""

    task: Task
    rollouts: int
    version: int | None = None


@dataclass(frozen=True)
class Evaluation:
    """A validity evaluation of model ``version``: ``successes`` of ``trials`` held-out rollouts
    at each of ``tasks`` [M] (trials 0: not run, the prediction there is unsafe)."""

    version: int
    tasks: list[Task]
    successes: list[int]
    trials: list[int]

    def coverage(self, threshold: float = VALID_RATE) -> dict[str, list[float]] | None:
        return coverage(self.tasks, self.successes, self.trials, threshold)


@dataclass
class CampaignState:
    """Everything `next_steps` needs to know about a campaign.

    task_range : the range to cover.
    tasks : the ``fixed`` plan's tasks in order (for ``grid``, optional: its tasks, default
        `grid_tasks` of the range and budget).
    learned : tasks learned so far with their rollouts, in order.
    anchors : tasks where a start policy exists before any learning (e.g. the demonstration's
        task): the active rule's cost and the grid's first choice count them as learned.
    pending : tasks of learn jobs queued or running.
    validating : model version of a validation queued or running (None: none).
    evaluation : the latest validity evaluation (None: none yet); its ``version`` is the model
        version it judged.
    model_version : the current model version (None: no model yet).
    budget : total rollouts allowed (None: no limit); spent : rollouts spent so far, every kind.
    variance : for ``active``, the model's predictive variance [M, D] at each candidate
        (`predictive_variance` per DMP dimension); None: no model (V = 1).
    n_per_axis : candidate grid size per axis (`candidates`).
    min_distance : smallest distance (normalised units) between two tasks chosen or pending at
        once.
    threshold : held-out success rate for a valid task.
    frontier_width, cost_scale, prior_cost : h, rho and r_bar before any learning, of the active
        rule (module docstring).
    """

    task_range: Range
    tasks: list[Task] = field(default_factory=list)
    learned: list[LearnedTask] = field(default_factory=list)
    anchors: list[Task] = field(default_factory=list)
    pending: list[Task] = field(default_factory=list)
    validating: int | None = None
    evaluation: Evaluation | None = None
    model_version: int | None = None
    budget: int | None = None
    spent: int = 0
    variance: ArrayLike | None = None
    n_per_axis: int = 16
    min_distance: float = 0.1
    threshold: float = VALID_RATE
    frontier_width: float = 0.2
    cost_scale: float = 0.5
    prior_cost: float = 50.0

    def candidates(self) -> list[Task]:
        return candidates(self.task_range, self.n_per_axis)

    def coverage(self) -> dict[str, list[float]] | None:
        """Coverage of the latest evaluation (whatever version it judged)."""
        return None if self.evaluation is None else self.evaluation.coverage(self.threshold)


def _unit(task_range: Range, tasks: Sequence[Mapping[str, float]]) -> NDArray[np.float64]:
    """Tasks [M] in normalised coordinates [M, P] (module docstring)."""
    axes = _axes(task_range)
    lo = np.array([float(task_range[a][0]) for a in axes])
    hi = np.array([float(task_range[a][1]) for a in axes])
    if not tasks:
        return np.zeros((0, len(axes)))
    x = np.array([[float(t[a]) for a in axes] for t in tasks])
    return (x - lo) / (hi - lo)


def _min_dist(u: NDArray[np.float64], others: NDArray[np.float64]) -> NDArray[np.float64]:
    """Distance [M] from each row of u [M, P] to the nearest row of others [K, P] (inf if K = 0)."""
    if len(others) == 0:
        return np.full(len(u), np.inf)
    return np.sqrt(((u[:, None, :] - others[None, :, :]) ** 2).sum(axis=2)).min(axis=1)


def grid_tasks(task_range: Range, budget: int | None, cost: float = 50.0,
               validation_cost: float = 0.0, n_max: int = 16) -> list[Task]:
    """The ``grid`` plan's tasks: evenly spaced over the range, n per axis with n^P the number of
    learn-and-validate rounds the budget pays for, floor(budget / (cost + validation_cost)),
    clipped to [2, n_max] per axis (n_max without a budget)."""
    p = len(_axes(task_range))
    if budget is None:
        n = n_max
    else:
        rounds = int(budget // max(cost + validation_cost, 1.0))
        n = int(np.floor(max(rounds, 1) ** (1.0 / p) + 1e-9))
    return candidates(task_range, int(np.clip(n, 2, n_max)))


def finished(state: CampaignState) -> Literal["done", "exhausted"] | None:
    """``done`` when the latest validation covers the range, ``exhausted`` when the rollouts
    spent reach the budget first, None while the campaign runs. (A plan that has no task left
    returns no step from `next_steps`; its caller ends it as exhausted.)

    The validation need not be of the current version: with several workers, learning at other
    tasks goes on while a version is validated, and waiting for a validation of the newest one
    chased versions (with 2 workers one campaign took 2-4x the wall time and 2.7-3.5x the
    rollouts of 1 worker, ``benchmarks/results/campaigns.md``). The version that covered the
    range is the result (``evaluation.version``); with one worker it is always the current one.
    """
    ev = state.evaluation
    if ev is not None and covers(ev.coverage(state.threshold), state.task_range):
        return "done"
    if state.budget is not None and state.spent >= state.budget:
        return "exhausted"
    return None


def next_steps(plan: str, state: CampaignState, n_free: int,
               rng: np.random.Generator | None = None) -> list[Step]:
    """Up to ``n_free`` next steps of a campaign (module docstring, "The loop"); [] when it is
    finished or its plan has nothing left to learn and nothing to validate."""
    if plan not in PLANS:
        raise ValueError(f"plan must be one of {', '.join(PLANS)}, got '{plan}'")
    if n_free <= 0 or finished(state) is not None:
        return []
    if state.validating is not None:
        return []  # its result decides what comes next
    ev = state.evaluation
    if state.model_version is not None and (ev is None or ev.version < state.model_version):
        if state.pending:
            return []  # the round's learning goes on: validated once it has ended
        last = "none" if ev is None else f"version {ev.version}"
        return [Step("validate", None, 0.0,
                     f"model version {state.model_version} not validated yet (last: {last})")]
    if plan == "fixed":
        return _ordered(state, state.tasks, n_free, "fixed plan task")
    if plan == "grid":
        return _grid(state, n_free)
    if plan == "random":
        return _random(state, n_free, rng if rng is not None else np.random.default_rng())
    return _active(state, n_free)


def _same(a: Mapping[str, float], b: Mapping[str, float]) -> bool:
    return set(a) == set(b) and all(abs(float(a[k]) - float(b[k])) <= _TOL for k in a)


def _ordered(state: CampaignState, tasks: Sequence[Task], n: int, what: str) -> list[Step]:
    """The first n of ``tasks`` neither learned nor pending, at least min_distance apart from
    pending tasks and each other."""
    taken = [lt.task for lt in state.learned] + list(state.pending)
    busy = list(state.pending)
    out: list[Step] = []
    for i, t in enumerate(tasks):
        if len(out) >= n:
            break
        if any(_same(t, s) for s in taken):
            continue
        if len(busy) and _min_dist(_unit(state.task_range, [t]),
                                   _unit(state.task_range, busy))[0] < state.min_distance:
            continue
        out.append(Step("learn", dict(t), 0.0, f"{what} {i + 1} of {len(tasks)}"))
        busy.append(t)
    return out


def _grid(state: CampaignState, n: int) -> list[Step]:
    tasks = state.tasks or grid_tasks(state.task_range, state.budget)
    taken = [lt.task for lt in state.learned] + list(state.pending)
    todo = [t for t in tasks if not any(_same(t, s) for s in taken)]
    busy = list(state.pending)
    out: list[Step] = []
    while todo and len(out) < n:
        u = _unit(state.task_range, todo)
        if taken:
            key = _min_dist(u, _unit(state.task_range, taken))   # farthest from the learned
            why = "from the nearest learned or pending task"
        elif state.anchors:  # the first: nearest where a start policy exists
            key = -_min_dist(u, _unit(state.task_range, state.anchors))
            why = "from the nearest anchor"
        else:
            key, why = np.zeros(len(todo)), ""
        free = _min_dist(u, _unit(state.task_range, busy)) >= state.min_distance
        if not free.any():
            break
        # first of the ties (to rounding): grid order
        k = int(np.argmax(np.where(free, np.round(key, 9), -np.inf)))
        t = todo.pop(k)
        i = next(j for j, s in enumerate(tasks) if _same(s, t))
        d = f", {abs(float(key[k])):.2f} {why}" if why else ""
        out.append(Step("learn", dict(t), 0.0, f"grid task {i + 1} of {len(tasks)}{d}"))
        taken.append(t)
        busy.append(t)
    return out


def _random(state: CampaignState, n: int, rng: np.random.Generator) -> list[Step]:
    axes = _axes(state.task_range)
    busy = _unit(state.task_range, state.pending)
    out: list[Step] = []
    for _ in range(n):
        for _attempt in range(100):
            u = rng.uniform(size=len(axes))
            if len(busy) == 0 or _min_dist(u[None], busy)[0] >= state.min_distance:
                break
        else:
            break  # the range is full of pending tasks
        task = {a: round(float(state.task_range[a][0])
                         + u[i] * (float(state.task_range[a][1]) - float(state.task_range[a][0])),
                         6)
                for i, a in enumerate(axes)}
        out.append(Step("learn", task, 0.0, "random task, uniform over the range"))
        busy = np.vstack([busy, _unit(state.task_range, [task])])
    return out


def active_scores(state: CampaignState) -> tuple[list[Task], dict[str, NDArray[np.float64]]]:
    """The active rule's factors at every candidate (module docstring): the candidates [M] and
    ``{"score", "V", "F", "A", "C", "relearn"}`` each [M] (relearn: n(c)); excluded
    candidates score 0. Before any learning
    C counts the distance to the anchors (none: C = r_bar)."""
    cands = state.candidates()
    u = _unit(state.task_range, cands)
    m = len(cands)
    # V: normalised predictive variance, averaged over DMP dimensions.
    if state.variance is None:
        v = np.ones(m)
    else:
        var = np.asarray(state.variance, dtype=float).reshape(m, -1)
        top = var.max(axis=0)
        v = np.mean(np.where(top > 0, var / np.where(top > 0, top, 1.0), 1.0), axis=1)
    # F: still to gain, from the latest evaluation at the same task (not run: q None, F = 1).
    f = np.ones(m)
    ev = state.evaluation
    if ev is not None:
        for t, s, n in zip(ev.tasks, ev.successes, ev.trials, strict=True):
            for k, cand in enumerate(cands):
                if _same(t, cand) and int(n) > 0:
                    q = int(s) / int(n)
                    f[k] = 0.0 if q >= state.threshold else 1.0 - q
    # A: next to the covered box.
    cov = state.coverage()
    if cov is None:
        a = np.ones(m)
    else:
        box = _unit(state.task_range, [{k: v[0] for k, v in cov.items()},
                                       {k: v[1] for k, v in cov.items()}])
        gap = np.maximum(np.maximum(box[0] - u, u - box[1]), 0.0)
        a = np.exp(-(gap ** 2).sum(axis=1) / (2 * state.frontier_width ** 2))
    # C: expected rollouts of learning there.
    learned_u = _unit(state.task_range, [lt.task for lt in state.learned] + state.anchors)
    r_bar = (float(np.mean([lt.rollouts for lt in state.learned])) if state.learned
             else state.prior_cost)
    d_learned = _min_dist(u, learned_u)
    # Re-learning: n(c) learned tasks near c; c is out while any of them is not yet judged.
    near = np.zeros((m, len(state.learned)), dtype=bool)
    if state.learned:
        lu = _unit(state.task_range, [lt.task for lt in state.learned])
        near = np.sqrt(((u[:, None, :] - lu[None, :, :]) ** 2).sum(axis=2)) < (
            state.min_distance / 2)
    judged = np.array([lt.version is not None and ev is not None and ev.version >= lt.version
                       for lt in state.learned], dtype=bool)
    n_near = near.sum(axis=1)
    blocked = (near & ~judged[None, :]).any(axis=1)
    c = (r_bar * (1.0 + np.where(np.isfinite(d_learned), d_learned, 0.0) / state.cost_scale)
         * (1.0 + n_near))
    score = np.where(blocked, 0.0, v * f * a / c)
    return cands, {"score": score, "V": v, "F": f, "A": a, "C": c,
                   "relearn": n_near.astype(float)}


def _active(state: CampaignState, n: int) -> list[Step]:
    cands, parts = active_scores(state)
    score = parts["score"].copy()
    u = _unit(state.task_range, cands)
    busy = _unit(state.task_range, state.pending)
    score = np.where(_min_dist(u, busy) < state.min_distance, 0.0, score)
    out: list[Step] = []
    while len(out) < n:
        k = int(np.argmax(score))  # ties: the first candidate in grid order
        if score[k] <= 0:
            break
        again = int(parts["relearn"][k])
        reason = (f"active: variance {parts['V'][k]:.2f}, to gain {parts['F'][k]:.2f}, "
                  f"frontier {parts['A'][k]:.2f}, expected cost {parts['C'][k]:.0f} rollouts"
                  + (f"; re-learns a task that failed validation (learned {again}x)"
                     if again else ""))
        out.append(Step("learn", dict(cands[k]), float(score[k]), reason))
        score = np.where(_min_dist(u, u[k][None]) < state.min_distance, 0.0, score)
    return out
