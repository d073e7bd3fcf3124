"""Reads and the transactional writes: insert or retract + refit + new model version, atomically."""

from __future__ import annotations

import hashlib
import json
import logging
import time
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
from sqlalchemy import select, text
from sqlalchemy.orm import Session
from sqlalchemy.orm.attributes import set_committed_value

from gpdmp.constants import DEFAULT_SKILL
from gpdmp.logfmt import event
from gpdmp.service.errors import Invalid, NotFound
from gpdmp.service.fitting import (
    Stack,
    StackCache,
    load_stats,
    members,
    refit,
    refit_stats,
    save_stats,
    stats_domain,
)
from gpdmp.service.schemas import ModelVersionSummary, PrimitiveCreate, PrimitiveOut, PrimitiveWrite
from gpdmp.service.skills import SkillSpec, SpecCache
from gpdmp.service.tables import Base, IdempotencyKey, ModelVersion, Primitive, Skill, utcnow
from gpdmp.service.types import in_db_range

log = logging.getLogger(__name__)
Row = TypeVar("Row", bound=Base)
_CURRENT = text("SELECT id, current_version, created_at FROM skills WHERE name = :name").columns(
    Skill.id, Skill.current_version, Skill.created_at)  # typed: created_at as aware UTC


@dataclass(frozen=True)
class Keyed:
    """The answer of a create that honours an Idempotency-Key: ``content`` is JSON as sent the
    first time (a replay returns it exactly, old field names included: migration 0005), and
    ``replayed`` says whether this is that stored answer."""

    content: dict[str, Any]
    replayed: bool


def row_by_id(session: Session, table: type[Row], row_id: int, missing: NotFound, *,
              lock: bool = False) -> Row:
    """The row of ``table`` with this id, else ``missing`` raised; ``lock``: SELECT ... FOR
    UPDATE. An id outside the INTEGER range is no row's: refused without asking the database."""
    row = session.get(table, in_db_range(row_id, missing), with_for_update=lock or None)
    if row is None:
        raise missing
    return row


def get_skill(session: Session, name: str | None, *, lock: bool = False) -> Skill:
    """The skill by name (default skill if None); ``lock`` takes the per-skill write lock.

    PostgreSQL: SELECT ... FOR UPDATE on the skill row serialises the writers of one skill.
    SQLite: ignored; the session's BEGIN IMMEDIATE already holds the database write lock.
    """
    query = select(Skill).where(Skill.name == (name or DEFAULT_SKILL))
    if lock:
        query = query.with_for_update()
    skill = session.scalar(query)
    if skill is None:
        raise NotFound(f"skill '{name or DEFAULT_SKILL}'")
    return skill


def skill_by_id(session: Session, skill_id: int, *, lock: bool = False) -> Skill:
    """The skill a stored row refers to; ``lock`` as in `get_skill`."""
    query = select(Skill).where(Skill.id == skill_id)
    return session.execute(query.with_for_update() if lock else query).scalar_one()


def current_skill(session: Session, specs: SpecCache, name: str | None
                  ) -> tuple[SkillSpec, int]:
    """The skill's spec and current model version with one narrow indexed read (hot path)."""
    name = name or DEFAULT_SKILL
    # Plain SQL: building and cache-keying an ORM select costs more than the indexed read.
    row = session.execute(_CURRENT, {"name": name}).first()
    if row is None:
        raise NotFound(f"skill '{name}'")
    spec = (specs.cached(row.id, name, row.created_at)
            or specs.of(session.get_one(Skill, row.id)))
    return spec, row.current_version


def version_row(session: Session, skill: Skill | SkillSpec, number: int) -> ModelVersion:
    """Model version ``number`` (>= 1) of the skill, or NotFound."""
    row = session.scalar(
        select(ModelVersion).where(ModelVersion.skill_id == skill.id,
                                   ModelVersion.version == number)
    )
    if row is None:
        raise NotFound(f"model version {number} of skill '{skill.name}'")
    return row


def get_version(session: Session, skill: Skill | SkillSpec, number: int) -> ModelVersion | None:
    """Model version ``number`` of the skill (NotFound if there is none); None for version 0."""
    return None if number == 0 else version_row(session, skill, number)


def _answer(primitive: Primitive, version: ModelVersion | None) -> PrimitiveWrite:
    """The answer of an insert or a retraction: the primitive and the version it made."""
    return PrimitiveWrite(
        primitive=PrimitiveOut.model_validate(primitive, from_attributes=True),
        model_version=(None if version is None
                       else ModelVersionSummary.model_validate(version, from_attributes=True)))


def _named(skill: Skill, *rows: Primitive | ModelVersion) -> None:
    """Give flushed rows their skill's name (a column_property, expired by every flush) as
    loaded: the answer reads it, and loading it was a query per row (2 of an insert's 13)."""
    for row in rows:
        set_committed_value(row, "skill", skill.name)


def _change(session: Session, stacks: StackCache, spec: SkillSpec, skill: Skill, cause: str,
            primitive_id: int, task: np.ndarray, weights: np.ndarray
            ) -> tuple[ModelVersion, float, Stack | None]:
    """The new model version (added, not flushed) for inserting or retracting one primitive
    (its task [P] and weights [D, N]) of ``skill`` (locked by the caller), how long its refit
    took (ms), and the stack it was fitted on (None when fitted from the statistics).

    With statistics (gpdmp.service.fitting.stats_domain) the refit costs O(J^2 D N + D N^2),
    whatever K is: the statistics of the current version are updated by this primitive and
    stored as the new version's, in this transaction. Otherwise the version is refitted on its
    stacked primitives."""
    started = time.perf_counter()
    insert = cause == "insert"
    before = None if skill.current_version == 0 else session.execute(
        select(ModelVersion.n_primitives, ModelVersion.task_bounds)
        .where(ModelVersion.skill_id == skill.id,
               ModelVersion.version == skill.current_version)).one()
    stack: Stack | None = None
    domain = stats_domain(spec)
    if domain is not None:
        stats = load_stats(session, stacks, spec, domain, skill.current_version,
                           0 if before is None else before.n_primitives)
        (stats.add if insert else stats.remove)(task, weights)
        bounds = _bounds_after(session, stacks, spec, skill, before, insert, primitive_id, task)
        fit = refit_stats(spec, stats, bounds)
        n_primitives = stats.n_samples
    else:
        ids = members(session, skill.id, skill.current_version)
        if insert:
            old = stacks.stack(session, spec, ids)  # [K, P], [K, D, N]
            stack = Stack(ids=(*old.ids, primitive_id),
                          tasks=np.concatenate([old.tasks, task[None]]),
                          weights=np.concatenate([old.weights, weights[None]]))
        else:
            stack = stacks.stack(session, spec, [i for i in ids if i != primitive_id])
        fit = refit(spec, stack)
        n_primitives = len(stack.ids)
    fit_ms = (time.perf_counter() - started) * 1000
    skill.current_version += 1
    row = ModelVersion(
        skill_id=skill.id, version=skill.current_version, cause=cause,
        primitive_id=primitive_id, n_primitives=n_primitives,
        orders=fit.orders, model=fit.model, selection_result=fit.selection_result,
        selection=spec.selection.to_dict(), task_bounds=fit.task_bounds,
    )
    session.add(row)
    if stack is None:
        save_stats(session, spec, skill.current_version, stats)
    return row, fit_ms, stack


def _bounds_after(session: Session, stacks: StackCache, spec: SkillSpec, skill: Skill,
                  before: Any, insert: bool, primitive_id: int, task: np.ndarray
                  ) -> list[list[float]] | None:
    """Per task component [lo, hi] of the primitives after the change: widened by an insert;
    after a retraction the same unless the retracted task lay on a bound, when they are read
    again from the remaining primitives (O(K) task rows: the one part of a retraction that
    depends on K, and only for a primitive on the edge)."""
    old = None if before is None or before.task_bounds is None else np.asarray(
        before.task_bounds, float)
    if insert:
        if old is None:
            return [[float(x), float(x)] for x in task]
        return [[float(lo), float(hi)] for lo, hi in
                zip(np.minimum(old[:, 0], task), np.maximum(old[:, 1], task), strict=True)]
    if old is not None and np.all((old[:, 0] < task) & (task < old[:, 1])):
        return old.tolist()
    rest = [i for i in members(session, skill.id, skill.current_version) if i != primitive_id]
    if not rest:
        return None
    tasks = stacks.stack(session, spec, rest).tasks
    return [[float(lo), float(hi)] for lo, hi in
            zip(tasks.min(axis=0), tasks.max(axis=0), strict=True)]


def log_version(name: str, skill_name: str, version: ModelVersion, *, started: float,
                fit_ms: float, **extra: Any) -> None:
    """The one line of a committed write that refitted (an insert, a retraction): K, the orders
    per dimension, the version, and the transaction's time (lock wait and commit included)
    beside the refit's own (``fit_ms``). Logged after the commit: a rolled-back write never
    appears."""
    event(log, name, skill=skill_name, primitive=version.primitive_id, **extra,
          K=version.n_primitives, orders=version.orders, version=version.version,
          ms=round((time.perf_counter() - started) * 1000, 1), fit_ms=round(fit_ms, 1))


def _request_hash(payload: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def _replay(session: Session, key: str, endpoint: str, digest: str) -> IdempotencyKey | None:
    stored = session.get(IdempotencyKey, key)
    if stored is not None and (stored.endpoint != endpoint or stored.request_hash != digest):
        raise Invalid(("header", "Idempotency-Key"),
                      "key was already used with a different request")
    return stored


@dataclass(frozen=True)
class Added:
    """A primitive added in an open transaction and the model version it made; call
    ``remember()`` once the transaction has committed."""

    primitive: Primitive
    version: ModelVersion
    spec: SkillSpec
    stack: Stack | None  # fitted on (None: from the statistics)
    row: tuple[np.ndarray, np.ndarray]  # its task [P] and weights [D, N]
    fit_ms: float  # the refit's time

    def answer(self) -> PrimitiveWrite:
        return _answer(self.primitive, self.version)

    def committed(self, stacks: StackCache, started: float, **extra: Any) -> None:
        """After the commit (both insert paths): cache the new row (and stack), log the line."""
        if self.stack is None:
            stacks.add_rows({self.primitive.id: self.row})
        else:
            stacks.remember(self.spec, self.stack, {self.primitive.id: self.row})
        log_version("insert", self.spec.name, self.version, started=started,
                    fit_ms=self.fit_ms, **extra)


def add_primitive(session: Session, stacks: StackCache, spec: SkillSpec, skill: Skill,
                  task: dict[str, Any], weights: dict[str, list[float]], *,
                  loc: tuple[str, ...] = ("body",), source: str, reward: float | None,
                  rollouts: int | None, client_ref: str | None = None,
                  job_id: int | None = None) -> Added:
    """Check and store a primitive of ``skill`` (locked by the caller; ``spec`` its parsed
    spec), refit, add the new model version; flush, do not commit. The one insert path of
    POST /primitives and of a completed job, so both store, refit and version alike."""
    vector = spec.parse_task(task, (*loc, "task"))
    matrix = spec.parse_weights(weights, (*loc, "weights"))
    primitive = Primitive(
        skill_id=skill.id, task=spec.task_dict(vector), weights=spec.by_dim(matrix),
        source=source, reward=reward, rollouts=rollouts, client_ref=client_ref, job_id=job_id,
    )
    session.add(primitive)
    session.flush()
    version, fit_ms, stack = _change(session, stacks, spec, skill, "insert", primitive.id,
                                     vector, matrix)
    session.flush()
    _named(skill, primitive, version)
    return Added(primitive, version, spec, stack, (vector, matrix), fit_ms)


def insert_primitive(session: Session, specs: SpecCache, stacks: StackCache,
                     body: PrimitiveCreate, idempotency_key: str | None) -> Keyed:
    """Store a primitive, refit, record the new model version; commit.

    ``session`` must be a write session (gpdmp.service.db.write_session); everything happens in its
    single transaction, so a version is fitted on exactly the primitives committed before it.
    """
    started = time.perf_counter()
    skill = get_skill(session, body.skill, lock=True)
    stored, digest = replay(session, idempotency_key, "POST /primitives",
                            {**body.model_dump(mode="json"), "skill": skill.name})
    if stored is not None:
        return Keyed(stored, replayed=True)
    added = add_primitive(session, stacks, specs.of(skill), skill, body.task, body.weights,
                          source=body.source, reward=body.reward, rollouts=body.rollouts,
                          client_ref=body.client_ref)
    response = added.answer().model_dump(mode="json")
    remember_key(session, idempotency_key, "POST /primitives", digest, 201, response)
    session.commit()
    added.committed(stacks, started, source=body.source)
    return Keyed(response, replayed=False)


def replay(session: Session, key: str | None, endpoint: str, request: dict[str, Any]
           ) -> tuple[dict[str, Any] | None, str | None]:
    """(stored answer or None, request digest) of an Idempotency-Key; a stored answer ends the
    transaction (rolled back: nothing to write). The same key with another request is a 422."""
    if not key:  # hashing the request is only needed to recognise a repeat
        return None, None
    digest = _request_hash(request)
    stored = _replay(session, key, endpoint, digest)
    if stored is None:
        return None, digest
    session.rollback()
    return stored.response, digest


def remember_key(session: Session, key: str | None, endpoint: str, digest: str | None,
                 status_code: int, response: dict[str, Any]) -> None:
    """Store the answer of a keyed request in the caller's transaction."""
    if key:
        session.add(IdempotencyKey(key=key, endpoint=endpoint, request_hash=digest,
                                   status_code=status_code, response=response))


def retract_primitive(session: Session, specs: SpecCache, stacks: StackCache,
                      primitive_id: int, reason: str | None) -> PrimitiveWrite:
    """Retract (never delete) a primitive and refit without it; commit. Idempotent."""
    started = time.perf_counter()
    primitive = row_by_id(session, Primitive, primitive_id, NotFound(f"primitive {primitive_id}"))
    skill = skill_by_id(session, primitive.skill_id, lock=True)
    session.refresh(primitive)  # re-read under the lock
    if primitive.retracted_at is not None:
        answer = _answer(primitive, get_version(session, skill, skill.current_version))
        session.rollback()
        return answer
    spec = specs.of(skill)
    primitive.retracted_at = utcnow()
    primitive.retracted_reason = reason
    version, fit_ms, stack = _change(
        session, stacks, spec, skill, "retract", primitive_id,
        np.asarray(spec.flatten(primitive.task), float),
        np.asarray([primitive.weights[d] for d in spec.dims], float))
    session.flush()
    _named(skill, version)
    answer = _answer(primitive, version)
    session.commit()
    if stack is not None:
        stacks.remember(spec, stack)
    log_version("retract", skill.name, version, started=started, fit_ms=fit_ms)
    return answer
