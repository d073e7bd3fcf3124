"""Predictions from stored model versions, cached (gpdmp.service.caches) and keyed by version."""

from __future__ import annotations

import math
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Iterable
from concurrent.futures import Future, ThreadPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
from sqlalchemy.orm import Session

from gpdmp.baselines import Estimator, make_estimator
from gpdmp.dmp import DMP
from gpdmp.model import PolynomialModel
from gpdmp.safety import peaks
from gpdmp.service.errors import Conflict, Invalid, Overloaded
from gpdmp.service.fitting import StackCache, members
from gpdmp.service.repository import get_version
from gpdmp.service.schemas import Method, Prediction
from gpdmp.service.skills import SkillSpec
from gpdmp.service.tables import ModelVersion


@dataclass(frozen=True)
class Predictor:
    """A fitted estimator of one model version and what a prediction reports beside it."""

    estimator: Estimator  # PolynomialModel or a baseline: predict([M, P]) -> [M, D, N]
    orders: dict[str, int] | None  # the global model's orders; None for a baseline
    bounds: np.ndarray  # [P, 2]: bounds of the primitives fitted on (task_bounds)


def approx_nbytes(obj: Any, depth: int = 4) -> int:
    """Bytes held by the numpy arrays in ``obj``, its attributes, lists and dicts (a few
    levels deep): what a cached estimator costs (V for the model; the training data, and for
    GPR a K x K Cholesky factor, for the baselines)."""
    if isinstance(obj, np.ndarray):
        return obj.nbytes
    if depth == 0:
        return 0
    items: Iterable[Any]
    if isinstance(obj, dict):
        items = obj.values()
    elif isinstance(obj, list | tuple):
        items = obj
    elif hasattr(obj, "__dict__"):
        items = vars(obj).values()
    else:
        return 0
    return sum(approx_nbytes(item, depth - 1) for item in items)


class PredictorCache:
    """LRU of predictors keyed by (skill id, model version, method), bounded in bytes; of a
    baseline method only the newest version's predictor per skill is kept (`_put`).

    A version never changes once written, so an entry never goes stale: a new version is a new
    key. The current version is looked up per request (one indexed row), so every process serves
    the newest model as soon as it is committed, whoever wrote it. An entry larger than the
    whole budget is used for its request and not kept. The baselines are fitted on ``stacks``
    (the stack cache of the same database).

    A baseline is fitted off the request path, once per version, in a thread of its method's
    own (`_fitted`; so a cheap nearest or LWR fit never queues behind a GPR fit of seconds): a
    request waits for it at most ``wait_s`` and then gets Overloaded (503, Retry-After) while
    the fit goes on for the next one. A GPR fit on a new version took 7.8 s at K = 218, and
    every write makes a version: under writes, requests holding worker threads for such fits
    timed out (issue 19). A request does not wait at all when the fit cannot end in time by
    the last fit of that skill and method (it took longer than ``wait_s``): it is answered
    Overloaded at once, with that duration as Retry-After, instead of holding a worker thread
    and a place (gpdmp.service.limits.Admission) for nothing (measured: under 200 clients
    with writes, such waits held most of the places and other requests were shed). At most
    FIT_QUEUE fits wait to start (more are refused at once), and a queued fit of an older
    version that nobody waits for any more is skipped once a newer version of the same skill
    and method is asked for.

    Each method's thread fits at most ``fit_share`` of the time: after a fit of d seconds it
    rests d (1 / fit_share - 1) before the next one starts (a wait that `_expected_left` and
    so Retry-After include). Under writes a baseline is asked for on a new version all the
    time, and fitting without rest kept the GPR thread busy for good: 19 % of the process's
    samples under the 200-client mix (py-spy), the largest share after the requests, for fits
    that a newer version superseded before most requests could use them. Without writes
    nothing changes: each version is fitted once, and a fit long after the last one starts at
    once.
    """

    FIT_QUEUE = 8

    def __init__(self, stacks: StackCache, max_bytes: int = 256 * 2**20,
                 fit_share: float = 1.0) -> None:
        if not 0.0 < fit_share <= 1.0:
            raise ValueError(f"fit_share must be in (0, 1], got {fit_share}")
        self.stacks = stacks
        self.max_bytes = max_bytes
        self.fit_share = fit_share
        self._closed = threading.Event()
        self._rest_until: dict[str, float] = {}  # per method: its thread's next fit not before
        self._lock = threading.Lock()
        self._entries: OrderedDict[tuple[int, int, str], tuple[Predictor, int]] = OrderedDict()
        self._bytes = 0
        self._building: dict[tuple[int, int, str], threading.Lock] = {}
        self._fits: dict[tuple[int, int, str], Future[Predictor | None]] = {}
        self._waiting: dict[tuple[int, int, str], int] = {}
        self._executors: dict[str, ThreadPoolExecutor] = {}  # one thread per baseline method
        self._durations: dict[tuple[int, str], float] = {}  # the last fit's seconds
        self._started: dict[tuple[int, int, str], float] = {}  # fits running, since when

    @property
    def nbytes(self) -> int:
        return self._bytes

    def _lookup(self, key: tuple[int, int, str]) -> Predictor | None:
        with self._lock:
            hit = self._entries.get(key)
            if hit is not None:
                self._entries.move_to_end(key)
                return hit[0]
            return None

    def get(self, session: Session, skill: SkillSpec, version: int, method: str, *,
            max_gpr: int, wait_s: float | None = None,
            open_session: Callable[[], Session] | None = None) -> Predictor:
        """The predictor of ``version``; a baseline's is fitted in the background when
        ``open_session`` is given (a fresh session for the fit's thread) and waited for at most
        ``wait_s`` (None: as long as it takes)."""
        key = (skill.id, version, method)
        hit = self._lookup(key)
        if hit is not None:
            return hit
        if method != "model" and open_session is not None:
            return self._fitted(key, skill, max_gpr, wait_s, open_session)
        # One build per key: concurrent first requests for a baseline wait for it instead of
        # each fitting it again (a GPR fit takes seconds).
        with self._lock:
            building = self._building.setdefault(key, threading.Lock())
        with building:
            hit = self._lookup(key)
            if hit is not None:
                return hit
            try:
                predictor = self._build(session, skill, version, method, max_gpr)
            finally:
                with self._lock:
                    self._building.pop(key, None)
            self._put(key, predictor)
        return predictor

    def _fitted(self, key: tuple[int, int, str], skill: SkillSpec, max_gpr: int,
                wait_s: float | None, open_session: Callable[[], Session]) -> Predictor:
        with self._lock:
            future = self._fits.get(key)
            if future is None:
                queued = sum(1 for f in self._fits.values() if not f.running())
                if queued >= self.FIT_QUEUE:
                    raise Overloaded(f"{queued} baseline fits are queued already")
                executor = self._executors.get(key[2])
                if executor is None:
                    executor = self._executors[key[2]] = ThreadPoolExecutor(
                        1, thread_name_prefix=f"baseline-fit-{key[2]}")
                future = executor.submit(self._fit, key, skill, max_gpr, open_session)
                self._fits[key] = future
                future.add_done_callback(lambda _f: self._fit_done(key))
            left = self._expected_left(key)
            if not future.done() and wait_s is not None and left is not None and left > wait_s:
                raise Overloaded(f"the {key[2]} baseline of model version {key[1]} is being "
                                 f"fitted (about {left:.1f} s more, by the last fit)",
                                 retry_after_s=max(1, math.ceil(left)))
            self._waiting[key] = self._waiting.get(key, 0) + 1
        try:
            predictor = future.result(timeout=wait_s)
        except FutureTimeout:
            raise Overloaded(f"the {key[2]} baseline of model version {key[1]} is being "
                             "fitted") from None
        finally:
            with self._lock:
                self._waiting[key] -= 1
                if not self._waiting[key]:
                    del self._waiting[key]
        if predictor is None:  # skipped (see _fit); asked for again: fitted now
            return self._fitted(key, skill, max_gpr, wait_s, open_session)
        return predictor

    def _expected_left(self, key: tuple[int, int, str]) -> float | None:
        """Seconds until the fit of ``key`` ends, by the last fit of its skill and method (None:
        none yet): that duration less the time it has run (a queued fit has not started)."""
        last = self._durations.get((key[0], key[2]))
        if last is None:
            return None
        started = self._started.get(key)
        if started is None:  # not started: the thread's rest first
            return last + max(0.0, self._rest_until.get(key[2], 0.0) - time.monotonic())
        return max(0.0, last - (time.monotonic() - started))

    def _fit_done(self, key: tuple[int, int, str]) -> None:
        with self._lock:
            self._fits.pop(key, None)
            self._started.pop(key, None)

    def _fit(self, key: tuple[int, int, str], skill: SkillSpec, max_gpr: int,
             open_session: Callable[[], Session]) -> Predictor | None:
        rest = self._rest_until.get(key[2], 0.0) - time.monotonic()
        if rest > 0 and self._closed.wait(rest):
            return None  # closing
        with self._lock:
            superseded = any(k[0] == key[0] and k[2] == key[2] and k[1] > key[1]
                             for k in self._fits)
            if superseded and not self._waiting.get(key):
                return None  # nobody waits for it, and a newer version's fit is asked for
        hit = self._lookup(key)
        if hit is not None:
            return hit
        began = time.monotonic()
        with self._lock:
            self._started[key] = began
        try:
            with open_session() as session:
                predictor = self._build(session, skill, key[1], key[2], max_gpr)
        finally:
            ended = time.monotonic()
            self._rest_until[key[2]] = ended + (ended - began) * (1.0 / self.fit_share - 1.0)
        with self._lock:
            self._durations[(key[0], key[2])] = ended - began
        self._put(key, predictor)
        return predictor

    def close(self) -> None:
        """Stop the fitting threads (fits in progress finish; queued ones are dropped)."""
        self._closed.set()
        for executor in self._executors.values():
            executor.shutdown(wait=False, cancel_futures=True)

    def _put(self, key: tuple[int, int, str], predictor: Predictor) -> None:
        size = approx_nbytes(predictor)
        if size > self.max_bytes:
            return
        with self._lock:
            if key[2] != "model":
                # A baseline holds its version's training data (GPR a K x K factor too), and
                # every write makes a version: kept per version they filled the whole budget
                # under load (issue 19: RSS 3x the start's after the load ended). Older
                # versions' baselines of the skill go; asked for again, they are refitted.
                for old in [k for k in self._entries
                            if k[0] == key[0] and k[2] == key[2] and k[1] < key[1]]:
                    self._bytes -= self._entries.pop(old)[1]
            self._entries[key] = (predictor, size)
            self._bytes += size
            while self._bytes > self.max_bytes:
                _, (_, dropped) = self._entries.popitem(last=False)
                self._bytes -= dropped

    def _build(self, session: Session, skill: SkillSpec, version: int, method: str,
               max_gpr: int) -> Predictor:
        row: ModelVersion | None = get_version(session, skill, version)
        if row is None or row.n_primitives == 0 or row.model is None:
            where = "" if row is None else f" in model version {version}"
            raise Conflict(f"skill '{skill.name}' has no primitives{where}: nothing to predict "
                           "from yet; POST /primitives first")
        if method == "gpr" and row.n_primitives > max_gpr:
            # Measured: the GPR baseline's fit (marginal-likelihood restarts, O(K^3)) took 0.5 s
            # at K = 100 and 141 s at K = 1000.
            raise Conflict(f"the gpr baseline is limited to {max_gpr} primitives "
                           f"(GPDMP_MAX_GPR_PRIMITIVES); model version {version} has "
                           f"{row.n_primitives}")
        estimator: Estimator
        if method == "model":
            estimator = PolynomialModel.from_dict(row.model)
        else:
            stack = self.stacks.stack(session, skill, members(session, skill.id, version))
            estimator = make_estimator(method).fit(stack.tasks, stack.weights)
        return Predictor(estimator=estimator, orders=row.orders if method == "model" else None,
                         bounds=np.asarray(row.task_bounds, float))


def _check_finite(values: np.ndarray, spec: SkillSpec) -> None:
    # Far outside the fitted bounds the polynomial's powers can overflow: JSON has no infinity,
    # and the caller asked for a task the model cannot answer.
    if not np.all(np.isfinite(values)):
        raise Invalid(("query", spec.params[0].name), "the prediction for this task is not "
                      "finite (too far outside the bounds of the fitted primitives)")


def predict(session: Session, predictors: PredictorCache, spec: SkillSpec, version: int,
            task: np.ndarray, *, method: str, trajectory: bool, max_gpr: int,
            alias: str | None = None, wait_s: float | None = None,
            open_session: Callable[[], Session] | None = None) -> Prediction:
    """Weights [D, N] for ``task`` [P] from model version ``version`` (Conflict while it is 0),
    with the safety gate's verdict on the trajectory they imply (gpdmp.safety) when the skill
    declares its robot's limits; a baseline not fitted yet is waited for at most ``wait_s``
    (`PredictorCache.get`)."""
    predictor = predictors.get(session, spec, version, method, max_gpr=max_gpr, wait_s=wait_s,
                               open_session=open_session)
    with np.errstate(over="ignore", invalid="ignore"):  # checked: _check_finite
        weights = predictor.estimator.predict(task[None])[0]  # [D, N]
    _check_finite(weights, spec)
    lo, hi = predictor.bounds[:, 0], predictor.bounds[:, 1]
    # model_construct: every field is built here from validated data; skipping validation of
    # 110 floats per request is a measurable share of /predict's cost.
    result = Prediction.model_construct(
        skill=spec.name,
        task=spec.task_dict(task),
        weights=spec.by_dim(weights),
        orders=predictor.orders,
        version=version,
        extrapolation=bool(np.any(task < lo) or np.any(task > hi)),
        in_nominal_range=spec.in_nominal_range(task),
        method=cast(Method, method),  # checked against METHODS by the route
        alias=alias,
        within_limits=None,
        peaks=None,
        violations=[],
    )
    if spec.limits is not None:
        found = peaks(spec.config, weights[None])
        result.within_limits = bool(found.within(spec.limits)[0])
        result.peaks = found.to_dict()
        result.violations = found.violations(spec.limits)
    if trajectory:
        with np.errstate(over="ignore", invalid="ignore"):
            rollout = DMP(spec.config, weights).rollout()
        _check_finite(rollout.pos, spec)
        result.trajectory = {"t": rollout.t.tolist(), **spec.by_dim(rollout.pos.T)}
    return result
