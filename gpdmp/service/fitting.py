"""Refitting a skill's global model with the numerical core, with a cache of primitive weights."""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from gpdmp.selection import fit_global_model
from gpdmp.service.skills import SkillSpec
from gpdmp.service.tables import Primitive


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

    The last stack per skill is kept too: an insert then costs one append instead of K row loads
    (at K = 1000 loading and decoding every row's JSON costs more than the fit itself).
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
