"""Reads and the transactional writes: insert or retract + refit + new model version, atomically."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import Any

import numpy as np
from gpdmp.service.errors import invalid, not_found
from gpdmp.service.fitting import STACKS, Stack, refit
from gpdmp.service.schemas import ModelVersionSummary, PrimitiveCreate, PrimitiveOut, PrimitiveWrite
from gpdmp.service.skills import DEFAULT_SKILL, SkillSpec
from gpdmp.service.tables import IdempotencyKey, ModelVersion, Primitive, Skill, utcnow
from sqlalchemy import select, text
from sqlalchemy.orm import Session

_SPECS: dict[int, SkillSpec] = {}
_CURRENT = text("SELECT id, current_version, created_at FROM skills WHERE name = :name").columns(
    Skill.id, Skill.current_version, Skill.created_at)  # typed: created_at as aware UTC


def clear_specs() -> None:
    _SPECS.clear()


def _cached_spec(skill_id: int, name: str, created_at: object) -> SkillSpec | None:
    # A deleted skill's id can be reused on SQLite (by a skill of the same name, even): the
    # creation time tells the two apart.
    spec = _SPECS.get(skill_id)
    if spec is not None and spec.name == name and spec.created_at == created_at:
        return spec
    return None


def spec_of(skill: Skill) -> SkillSpec:
    """Skills never change after creation, so their parsed spec is cached per process."""
    spec = _cached_spec(skill.id, skill.name, skill.created_at)
    if spec is None:
        spec = _SPECS[skill.id] = SkillSpec.of(skill)
    return spec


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
        raise not_found(f"skill '{name or DEFAULT_SKILL}'")
    return skill


def skill_by_id(session: Session, skill_id: int, *, lock: bool = False) -> Skill:
    """The skill a stored row refers to; ``lock`` as in `get_skill`."""
    query = select(Skill).where(Skill.id == skill_id)
    return session.scalar(query.with_for_update() if lock else query)


def current_skill(session: Session, name: str | None) -> tuple[SkillSpec, int]:
    """The skill's spec and current model version with one narrow indexed read (hot path)."""
    name = name or DEFAULT_SKILL
    # Plain SQL: building and cache-keying an ORM select costs more than the indexed read.
    row = session.execute(_CURRENT, {"name": name}).first()
    if row is None:
        raise not_found(f"skill '{name}'")
    spec = _cached_spec(row.id, name, row.created_at) or spec_of(session.get(Skill, row.id))
    return spec, row.current_version


def get_version(session: Session, skill: Skill | SkillSpec, number: int) -> ModelVersion | None:
    """Model version ``number`` of the skill (404 if there is none); None for version 0."""
    if number == 0:
        return None
    row = session.scalar(
        select(ModelVersion).where(ModelVersion.skill_id == skill.id,
                                   ModelVersion.version == number)
    )
    if row is None:
        raise not_found(f"model version {number} of skill '{skill.name}'")
    return row


def primitive_out(primitive: Primitive, skill_name: str) -> PrimitiveOut:
    return PrimitiveOut(
        id=primitive.id, skill=skill_name, task=primitive.task, weights=primitive.weights,
        source=primitive.source, reward=primitive.reward, rollouts=primitive.rollouts,
        job_id=primitive.job_id, client_ref=primitive.client_ref,
        created_at=primitive.created_at,
        retracted=primitive.retracted_at is not None, retracted_at=primitive.retracted_at,
        retracted_reason=primitive.retracted_reason,
    )


def version_summary(row: ModelVersion, skill_name: str) -> ModelVersionSummary:
    return ModelVersionSummary(
        skill=skill_name, version=row.version, cause=row.cause, primitive_id=row.primitive_id,
        n_primitives=row.n_primitives, orders=row.orders, created_at=row.created_at,
    )


def _answer(primitive: Primitive, version: ModelVersion | None, skill_name: str) -> dict[str, Any]:
    """The JSON answer of an insert or a retraction: the primitive and the version it made."""
    return PrimitiveWrite(
        primitive=primitive_out(primitive, skill_name),
        model_version=version_summary(version, skill_name) if version else None,
    ).model_dump(mode="json")


def _current_ids(session: Session, skill: Skill) -> list[int]:
    if skill.current_version == 0:
        return []
    return list(session.scalar(
        select(ModelVersion.primitive_ids).where(ModelVersion.skill_id == skill.id,
                                                 ModelVersion.version == skill.current_version)
    ))


def _new_version(session: Session, skill: Skill, stack: Stack, cause: str,
                 primitive_id: int) -> ModelVersion:
    spec = spec_of(skill)
    fit = refit(spec, stack)
    skill.current_version += 1
    row = ModelVersion(
        skill_id=skill.id, version=skill.current_version, cause=cause,
        primitive_id=primitive_id, primitive_ids=list(stack.ids), n_primitives=len(stack.ids),
        orders=fit.orders, model=fit.model, selection_result=fit.selection_result,
        selection=spec.selection,
        task_bounds=fit.task_bounds,
    )
    session.add(row)
    return row


def _request_hash(payload: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def _replay(session: Session, key: str, endpoint: str, digest: str) -> IdempotencyKey | None:
    stored = session.get(IdempotencyKey, key)
    if stored is not None and (stored.endpoint != endpoint or stored.request_hash != digest):
        raise invalid(("header", "Idempotency-Key"),
                      "key was already used with a different request")
    return stored


@dataclass(frozen=True)
class Added:
    """A primitive added in an open transaction and the model version it made; call
    ``remember()`` once the transaction has committed."""

    primitive: Primitive
    version: ModelVersion
    spec: SkillSpec
    stack: Stack
    row: tuple[np.ndarray, np.ndarray]  # its task [P] and weights [D, N]

    def answer(self, skill_name: str) -> dict[str, Any]:
        return _answer(self.primitive, self.version, skill_name)

    def remember(self) -> None:
        STACKS.remember(self.spec, self.stack, {self.primitive.id: self.row})


def add_primitive(session: Session, skill: Skill, task: dict[str, Any],
                  weights: dict[str, list[float]], *, loc: tuple[str, ...] = ("body",),
                  source: str, reward: float | None, rollouts: int | None,
                  client_ref: str | None = None, job_id: int | None = None) -> Added:
    """Check and store a primitive of ``skill`` (locked by the caller), refit, add the new model
    version; flush, do not commit. The one insert path of POST /primitives and of a completed
    job, so both store, refit and version alike."""
    spec = spec_of(skill)
    vector = spec.parse_task(task, (*loc, "task"))
    matrix = spec.parse_weights(weights, (*loc, "weights"))
    primitive = Primitive(
        skill_id=skill.id, task=spec.task_dict(vector), weights=spec.by_dim(matrix),
        source=source, reward=reward, rollouts=rollouts, client_ref=client_ref, job_id=job_id,
    )
    session.add(primitive)
    session.flush()
    before = STACKS.stack(session, spec, _current_ids(session, skill))  # [K, P], [K, D, N]
    stack = Stack(ids=(*before.ids, primitive.id),
                  tasks=np.concatenate([before.tasks, vector[None]]),
                  weights=np.concatenate([before.weights, matrix[None]]))
    version = _new_version(session, skill, stack, "insert", primitive.id)
    session.flush()
    return Added(primitive, version, spec, stack, (vector, matrix))


def insert_primitive(session: Session, body: PrimitiveCreate,
                     idempotency_key: str | None) -> tuple[dict[str, Any], bool]:
    """Store a primitive, refit, record the new model version; commit. -> (answer, replayed).

    ``session`` must be a write session (gpdmp.service.db.write_session); everything happens in its
    single transaction, so a version is fitted on exactly the primitives committed before it.
    """
    skill = get_skill(session, body.skill, lock=True)
    stored, digest = replay(session, idempotency_key, "POST /primitives",
                            {**body.model_dump(mode="json"), "skill": skill.name})
    if stored is not None:
        return stored, True
    added = add_primitive(session, skill, body.task, body.weights, source=body.source,
                          reward=body.reward, rollouts=body.rollouts, client_ref=body.client_ref)
    response = added.answer(skill.name)
    remember_key(session, idempotency_key, "POST /primitives", digest, 201, response)
    session.commit()
    added.remember()
    return response, False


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


def retract_primitive(session: Session, primitive_id: int, reason: str | None) -> dict[str, Any]:
    """Retract (never delete) a primitive and refit without it; commit. Idempotent."""
    primitive = session.get(Primitive, primitive_id)
    if primitive is None:
        raise not_found(f"primitive {primitive_id}")
    skill = skill_by_id(session, primitive.skill_id, lock=True)
    session.refresh(primitive)  # re-read under the lock
    if primitive.retracted_at is not None:
        answer = _answer(primitive, get_version(session, skill, skill.current_version),
                         skill.name)
        session.rollback()
        return answer
    spec = spec_of(skill)
    primitive.retracted_at = utcnow()
    primitive.retracted_reason = reason
    ids = [i for i in _current_ids(session, skill) if i != primitive_id]
    stack = STACKS.stack(session, spec, ids)
    version = _new_version(session, skill, stack, "retract", primitive_id)
    session.flush()
    answer = _answer(primitive, version, skill.name)
    session.commit()
    STACKS.remember(spec, stack)
    return answer
