"""Refitting a skill's global model with the numerical core: from the skill's stored sufficient
statistics (an update independent of K), or on the stacked primitives (LOO, or a skill without
a fixed task domain), with a cache of primitive weights; a version's membership."""

from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy import CursorResult, case, func, select, update
from sqlalchemy.orm import Session

from gpdmp.logfmt import event
from gpdmp.selection import fit_global_model
from gpdmp.service.skills import SkillSpec
from gpdmp.service.tables import ModelVersion, Primitive, SufficientStatsRow, utcnow
from gpdmp.stats import SufficientStats

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Stack:
    """The primitives a model version is fitted on, stacked: ids [K], tasks [K, P], W [K, D, N]."""

    ids: tuple[int, ...]
    tasks: np.ndarray
    weights: np.ndarray


@dataclass(frozen=True)
class Fit:
    """What one refit stores in its model version: the orders, the global model and the
    selection result (gpdmp.selection.SelectionResult.to_dict, keyed by the skill's DMP
    dimensions: the one JSON form, which GET /model serves as it is)."""

    orders: dict[str, int] | None
    model: dict[str, Any] | None
    selection_result: dict[str, Any] | None
    task_bounds: list[list[float]] | None


class StackCache:
    """Primitives are immutable, so their arrays can be cached by id (one cache per database:
    gpdmp.service.caches).

    The last stack per skill refitted on its primitives (not from its statistics: `stats_domain`)
    is kept too: an insert then costs one append instead of K row loads (at K = 1000 loading and
    decoding every row's JSON costs more than the fit itself). The rows serve the baselines of
    every skill (gpdmp.service.prediction) and a rebuild of a skill's statistics.
    Bounded in bytes (rows and last stacks together): least recently used rows go first, then
    the last stacks of other skills; whatever is evicted is loaded again when needed.
    """

    def __init__(self, max_bytes: int = 256 * 2**20) -> None:
        self.max_bytes = max_bytes
        self._lock = threading.Lock()
        self._rows: OrderedDict[int, tuple[np.ndarray, np.ndarray]] = OrderedDict()
        self._last: OrderedDict[int, Stack] = OrderedDict()
        self._bytes = 0

    @property
    def nbytes(self) -> int:
        return self._bytes

    def stack(self, session: Session, spec: SkillSpec, ids: list[int]) -> Stack:
        """The stack of exactly these primitive ids (ascending), loading missing rows."""
        key = tuple(ids)
        with self._lock:
            last = self._last.get(spec.id)
            if last is not None and last.ids == key:
                return last
            pairs = {i: self._rows[i] for i in ids if i in self._rows}
            for i in pairs:
                self._rows.move_to_end(i)
        missing = [i for i in ids if i not in pairs]
        if missing:
            loaded = {}
            for chunk in range(0, len(missing), 500):
                rows = session.execute(
                    select(Primitive.id, Primitive.task, Primitive.weights)
                    .where(Primitive.id.in_(missing[chunk:chunk + 500]))
                )
                for pid, task, weights in rows:
                    loaded[pid] = (np.asarray(spec.flatten(task), float),
                                   np.asarray([weights[d] for d in spec.dims], float))
            pairs.update(loaded)
            self._add_rows(loaded)
        n_dims, n_kernels = len(spec.dims), spec.n_kernels
        return Stack(
            ids=key,
            tasks=np.array([pairs[i][0] for i in ids]).reshape(len(ids), spec.n_task),
            weights=np.array([pairs[i][1] for i in ids]).reshape(len(ids), n_dims, n_kernels),
        )

    def _add_rows(self, rows: dict) -> None:
        with self._lock:
            for pid, pair in rows.items():
                if pid not in self._rows:
                    self._rows[pid] = pair
                    self._bytes += pair[0].nbytes + pair[1].nbytes
            self._evict()

    def _evict(self) -> None:  # with the lock held
        while self._bytes > self.max_bytes and self._rows:
            _, (task, weights) = self._rows.popitem(last=False)
            self._bytes -= task.nbytes + weights.nbytes
        while self._bytes > self.max_bytes and self._last:
            _, stack = self._last.popitem(last=False)
            self._bytes -= stack.tasks.nbytes + stack.weights.nbytes

    def add_rows(self, rows: dict[int, tuple[np.ndarray, np.ndarray]]) -> None:
        """Cache primitives' (task [P], weights [D, N]) by id; after their commit."""
        self._add_rows(rows)

    def remember(self, spec: SkillSpec, stack: Stack, new_rows: dict | None = None) -> None:
        """Call after the transaction that produced ``stack`` has committed."""
        if new_rows:
            self._add_rows(new_rows)
        with self._lock:
            old = self._last.pop(spec.id, None)
            if old is not None:
                self._bytes -= old.tasks.nbytes + old.weights.nbytes
            self._last[spec.id] = stack
            self._bytes += stack.tasks.nbytes + stack.weights.nbytes
            self._evict()



def refit(spec: SkillSpec, stack: Stack) -> Fit:
    """Select the orders and fit the global model on the stack; nothing to fit when K = 0."""
    if not stack.ids:
        return Fit(orders=None, model=None, selection_result=None, task_bounds=None)
    model, result = fit_global_model(stack.tasks, stack.weights, spec.selection)
    selection_result = result.to_dict(spec.dims)
    return Fit(
        orders=selection_result["orders"],
        model=model.to_dict(),
        selection_result=selection_result,
        task_bounds=[[float(lo), float(hi)] for lo, hi in
                     zip(stack.tasks.min(axis=0), stack.tasks.max(axis=0), strict=True)],
    )


def members(session: Session, skill_id: int, version: int) -> list[int]:
    """The ids of the primitives model version ``version`` of the skill was fitted on,
    ascending: those its versions 1..version inserted, less those they retracted (a primitive
    is inserted once and retracted at most once). Versions store only their change (migration
    0007); this is one indexed scan of the skill's versions up to ``version``."""
    if version == 0:
        return []
    change = case((ModelVersion.cause == "insert", 1), else_=-1)
    return list(session.scalars(
        select(ModelVersion.primitive_id)
        .where(ModelVersion.skill_id == skill_id, ModelVersion.version <= version)
        .group_by(ModelVersion.primitive_id).having(func.sum(change) > 0)
        .order_by(ModelVersion.primitive_id)))


def stats_domain(spec: SkillSpec) -> np.ndarray | None:
    """The fixed task domain [P, 2] the skill's refits use sufficient statistics over, or None
    when they take the full path on the stacked primitives: LOO needs each primitive's residual
    and leverage (gpdmp.stats), and the statistics need a fixed domain (SkillSpec.domain)."""
    return None if spec.selection.criterion == "loo" else spec.domain


def _empty_stats(spec: SkillSpec, domain: np.ndarray) -> SufficientStats:
    return SufficientStats(domain, len(spec.dims), spec.n_kernels, spec.selection.max_order)


def _fits_spec(stats: SufficientStats, spec: SkillSpec, domain: np.ndarray) -> bool:
    return (stats.n_dims == len(spec.dims) and stats.n_kernels == spec.n_kernels
            and stats.max_order == spec.selection.max_order
            and stats.domain.shape == domain.shape and bool(np.all(stats.domain == domain)))


def load_stats(session: Session, stacks: StackCache, spec: SkillSpec, domain: np.ndarray,
               version: int, n_primitives: int) -> SufficientStats:
    """The skill's statistics (over ``domain``, `stats_domain`) as of its model version
    ``version`` (``n_primitives`` = K), in the caller's write transaction (the skill locked, so
    no other writer changes them before the caller's commit). The stored row if it describes
    that version, else rebuilt from the version's primitives: O(K) once, e.g. after migration
    0007 or for a skill whose versions were made before its statistics were kept."""
    if version == 0:  # a skill's first primitive: nothing to rebuild
        return _empty_stats(spec, domain)
    row = session.get(SufficientStatsRow, spec.id)
    if row is not None and row.version == version:
        stats = SufficientStats.from_bytes(row.data)
        if stats.n_samples == n_primitives and _fits_spec(stats, spec, domain):
            return stats
    started = time.perf_counter()
    stack = stacks.stack(session, spec, members(session, spec.id, version))
    stats = _empty_stats(spec, domain)
    if stack.ids:
        stats.extend(stack.tasks, stack.weights)
    event(log, "stats_rebuilt", skill=spec.name, version=version, K=len(stack.ids),
          stored=None if row is None else row.version,
          ms=round((time.perf_counter() - started) * 1000, 1))
    return stats


def save_stats(session: Session, spec: SkillSpec, version: int, stats: SufficientStats) -> None:
    """Store the statistics as those of model version ``version`` (one row per skill).

    One UPDATE, not a load and a change: `load_stats`'s row is gone from the identity map by
    now (it holds its rows weakly), so the ORM read it again, a query and a flush per write."""
    data = stats.to_bytes()
    updated: CursorResult[Any] = session.execute(  # type: ignore[assignment]
        update(SufficientStatsRow).where(SufficientStatsRow.skill_id == spec.id)
        .values(version=version, data=data, updated_at=utcnow())
        .execution_options(synchronize_session=False))
    if updated.rowcount == 0:
        session.add(SufficientStatsRow(skill_id=spec.id, version=version, data=data))


def refit_stats(spec: SkillSpec, stats: SufficientStats,
                task_bounds: list[list[float]] | None) -> Fit:
    """`refit` from the statistics: the same orders and model to float rounding (the model in
    the skill's fixed domain), the table without LOO; ``task_bounds`` [P][lo, hi] of the
    primitives the statistics hold."""
    if stats.n_samples == 0:
        return Fit(orders=None, model=None, selection_result=None, task_bounds=None)
    model, result = stats.fit(spec.selection)
    selection_result = result.to_dict(spec.dims)
    return Fit(orders=selection_result["orders"], model=model.to_dict(),
               selection_result=selection_result, task_bounds=task_bounds)
