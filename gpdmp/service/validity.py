"""Validity evaluations: bodies of the API and the reads and writes behind /model/validity.

A worker tests a model version's predictions in its simulation (or on its robot): at each task
tried, ``trials`` perturbed rollouts of the predicted policy, ``successes`` of them succeeded.
The paper's validity test passes where every trial succeeds (``valid``).
"""

from __future__ import annotations

import datetime as dt
from typing import TYPE_CHECKING, Annotated, Any

from pydantic import BaseModel, Field, model_validator
from sqlalchemy import select
from sqlalchemy.orm import Session

from gpdmp.service.errors import invalid, not_found
from gpdmp.service.repository import get_skill, get_version, spec_of
from gpdmp.service.schemas import Finite, Method, Strict, TaskValue
from gpdmp.service.tables import ModelVersion, Skill, ValidityEvaluation
from gpdmp.service.types import ParameterName, SkillName, VersionNumber

if TYPE_CHECKING:
    from gpdmp.service.caches import Caches

MAX_TRIALS = 10_000
MAX_RESULTS = 1_000
MAX_SEED = 2**63  # BIGINT


class ValidityResult(Strict):
    """The test at one task: ``successes`` of ``trials`` perturbed rollouts succeeded."""

    task: dict[ParameterName, TaskValue | list[TaskValue]] = Field(
        examples=[{"length": 0.40}], max_length=8)
    trials: int = Field(ge=1, le=MAX_TRIALS, strict=True,
                        description="perturbed rollouts tried (perturbations 0..trials-1)")
    successes: int = Field(ge=0, strict=True)
    mean_return: Finite | None = Field(default=None, description="mean return of the trials")

    @model_validator(mode="after")
    def _at_most_trials(self) -> ValidityResult:
        if self.successes > self.trials:
            raise ValueError("successes cannot exceed trials")
        return self


class ValidityCreate(Strict):
    skill: SkillName | None = Field(default=None,
                                    description="default: the service's default skill")
    version: Annotated[VersionNumber, Field(strict=True)] = Field(
        description="the model version tested")
    method: Method = Field(default="model", description="how the tested policies were predicted")
    seed: int = Field(ge=0, lt=MAX_SEED, strict=True,
                      description="perturbation stream of the trials (held out from learning)")
    results: list[ValidityResult] = Field(min_length=1, max_length=MAX_RESULTS)


class ValidityResultOut(BaseModel):
    task: dict[str, Any]
    trials: int
    successes: int
    mean_return: float | None
    valid: bool = Field(description="every trial succeeded (the paper's validity test)")


class ValidityOut(BaseModel):
    id: int
    skill: str
    version: int
    method: Method
    seed: int
    results: list[ValidityResultOut]
    created_at: dt.datetime


class ValidityPage(BaseModel):
    items: list[ValidityOut]
    next_after: int | None = Field(description="pass as ?after= for the next page; null at end")


def validity_out(row: ValidityEvaluation, version: int, skill_name: str) -> ValidityOut:
    results = [ValidityResultOut(**r, valid=r["successes"] == r["trials"]) for r in row.results]
    return ValidityOut(id=row.id, skill=skill_name, version=version, method=row.method,
                       seed=row.seed, results=results, created_at=row.created_at)


def add_evaluation(session: Session, caches: Caches, body: ValidityCreate) -> ValidityOut:
    """Store one evaluation of an existing model version; commit. 404 for an unknown version,
    422 for a task the skill refuses or one tried twice in the same evaluation."""
    skill = get_skill(session, body.skill)
    version = get_version(session, skill, body.version)
    assert version is not None  # body.version >= 1 (VersionNumber)
    spec = spec_of(caches, skill)
    results, seen = [], set()
    for i, result in enumerate(body.results):
        loc = ("body", "results", i, "task")
        task = spec.task_dict(spec.parse_task(result.task, loc))
        key = tuple(spec.flatten(task))
        if key in seen:
            raise invalid(loc, "task tried twice in one evaluation")
        seen.add(key)
        results.append({**result.model_dump(), "task": task})
    row = ValidityEvaluation(model_version_id=version.id, method=body.method, seed=body.seed,
                             results=results)
    session.add(row)
    session.commit()
    return validity_out(row, version.version, skill.name)


_WITH_VERSION = (select(ValidityEvaluation, ModelVersion.version, Skill.name)
                 .join(ModelVersion, ModelVersion.id == ValidityEvaluation.model_version_id)
                 .join(Skill, Skill.id == ModelVersion.skill_id))


def list_evaluations(session: Session, skill_name: str | None, version: int | None,
                     method: str | None, after: int | None, limit: int) -> ValidityPage:
    """A skill's evaluations in id order (of one version, or of all), one keyset page."""
    skill = get_skill(session, skill_name)
    query = _WITH_VERSION.where(ModelVersion.skill_id == skill.id)
    if version is not None:
        get_version(session, skill, version)  # 404 for a version that does not exist
        query = query.where(ModelVersion.version == version)
    if method is not None:
        query = query.where(ValidityEvaluation.method == method)
    if after is not None:
        query = query.where(ValidityEvaluation.id > after)
    rows = session.execute(query.order_by(ValidityEvaluation.id).limit(limit + 1)).all()
    items = [validity_out(*row) for row in rows[:limit]]
    return ValidityPage(items=items, next_after=items[-1].id if len(rows) > limit else None)


def read_evaluation(session: Session, evaluation_id: int) -> ValidityOut:
    row = session.execute(_WITH_VERSION.where(ValidityEvaluation.id == evaluation_id)).first()
    if row is None:
        raise not_found(f"validity evaluation {evaluation_id}")
    return validity_out(*row)
