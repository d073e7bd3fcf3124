"""Refitting a skill's global model with the numerical core, with a per-process cache of weights."""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from gpdmp.selection import SelectionSettings, fit_global_model
from service.models import Primitive
from service.skills import SkillSpec


@dataclass(frozen=True)
class Stack:
    """The primitives a model version is fitted on, stacked: ids [K], tasks [K, P], W [K, D, N]."""

    ids: tuple[int, ...]
    tasks: np.ndarray
    weights: np.ndarray


@dataclass(frozen=True)
class Fit:
    orders: dict[str, int] | None
    model: dict[str, Any] | None
    fit: dict[str, Any] | None
    task_bounds: list[list[float]] | None


class StackCache:
    """Primitives are immutable, so their arrays can be cached per process by id forever.

    The last stack per skill is kept too: an insert then costs one append instead of K row loads
    (at K = 1000 loading and decoding every row's JSON costs more than the fit itself).
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._rows: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._last: dict[int, Stack] = {}

    def stack(self, session: Session, spec: SkillSpec, ids: list[int]) -> Stack:
        """The stack of exactly these primitive ids (ascending), loading missing rows."""
        key = tuple(ids)
        with self._lock:
            last = self._last.get(spec.id)
        if last is not None and last.ids == key:
            return last
        with self._lock:
            missing = [i for i in ids if i not in self._rows]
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
            with self._lock:
                self._rows.update(loaded)
        with self._lock:
            pairs = [self._rows[i] for i in ids]
        n_dims, n_kernels = len(spec.dims), spec.n_kernels
        result = Stack(
            ids=key,
            tasks=np.array([p[0] for p in pairs]).reshape(len(ids), spec.n_task),
            weights=np.array([p[1] for p in pairs]).reshape(len(ids), n_dims, n_kernels),
        )
        return result

    def remember(self, spec: SkillSpec, stack: Stack, new_rows: dict | None = None) -> None:
        """Call after the transaction that produced ``stack`` has committed."""
        with self._lock:
            if new_rows:
                self._rows.update(new_rows)
            self._last[spec.id] = stack

    def clear(self) -> None:
        with self._lock:
            self._rows.clear()
            self._last.clear()


STACKS = StackCache()


def _finite(value: float) -> float | None:
    # JSON (and PostgreSQL JSONB) has no infinity: null means "undefined for this order".
    return float(value) if math.isfinite(value) else None


def refit(spec: SkillSpec, stack: Stack) -> Fit:
    """Select the orders and fit the global model on the stack; nothing to fit when K = 0."""
    if not stack.ids:
        return Fit(orders=None, model=None, fit=None, task_bounds=None)
    settings = SelectionSettings.from_dict(spec.selection)
    model, selection = fit_global_model(stack.tasks, stack.weights, settings)
    dims = spec.dims
    table = {
        criterion: {
            dims[d]: {str(order): _finite(v) for order, v in sorted(column.items())}
            for d, column in enumerate(columns)
        }
        for criterion, columns in selection.table.items()
    }
    return Fit(
        orders={dim: int(o) for dim, o in zip(dims, selection.orders, strict=True)},
        model=model.to_dict(),
        fit={
            "criterion": selection.criterion,
            "table": table,
            "noise_scale": {d: _finite(s)
                            for d, s in zip(dims, selection.noise_scale, strict=True)},
            "n_samples": selection.n_samples,
        },
        task_bounds=[[float(lo), float(hi)] for lo, hi in
                     zip(stack.tasks.min(axis=0), stack.tasks.max(axis=0), strict=True)],
    )
