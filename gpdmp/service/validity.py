"""Validity evaluations: bodies of the API and the reads and writes behind /model/validity.

A worker tests a model version's predictions in its simulation (or on its robot): at each task
tried, ``trials`` perturbed rollouts of the predicted policy, ``successes`` of them succeeded.
The paper's validity test passes where every trial succeeds (``valid``).

A task whose predicted policy is outside the robot's limits (gpdmp.safety) is not run: its
result has ``trials`` 0, ``successes`` 0 and ``unsafe`` (why); it is not valid (no coverage,
gpdmp.campaign.coverage) and spends no rollout. A validation job may curtail its trials (its
``params.curtail``: thresholds; gpdmp.campaign.decided): a result then holds the trials run,
fewer than the job's where the decision at every threshold was fixed at the last of them.
Evaluations stored before either have neither field; they read the same (``unsafe`` null).
"""

from __future__ import annotations

import datetime as dt
from typing import Annotated, Any

from pydantic import BaseModel, Field, model_validator
from sqlalchemy import select
from sqlalchemy.orm import Session

from gpdmp import streams
from gpdmp.campaign import decided
from gpdmp.service.errors import Invalid, NotFound
from gpdmp.service.pages import Page, keyset
from gpdmp.service.repository import get_skill, row_by_id, version_row
from gpdmp.service.schemas import Finite, LeaseToken, Method, Strict, TaskValue
from gpdmp.service.skills import SkillSpec, SpecCache
from gpdmp.service.tables import Job, ModelVersion, ValidityEvaluation
from gpdmp.service.types import DbInt, ParameterName, SkillName, VersionNumber

MAX_TRIALS = 10_000
MAX_RESULTS = 1_000
MAX_SEED = 2**63  # BIGINT


class ValidityResult(Strict):
    """The test at one task: ``successes`` of ``trials`` perturbed rollouts succeeded."""

    task: dict[ParameterName, TaskValue | list[TaskValue]] = Field(
        examples=[{"length": 0.40}], max_length=8)
    trials: int = Field(ge=0, le=MAX_TRIALS, strict=True,
                        description="perturbed rollouts tried (perturbations 0..trials-1); 0 "
                        "only for a task not run (unsafe)")
    successes: int = Field(ge=0, strict=True)
    mean_return: Finite | None = Field(default=None, description="mean return of the trials")
    unsafe: str | None = Field(
        default=None, min_length=1, max_length=500,
        description="not run: why the predicted policy is outside the robot's limits (then "
        "trials and successes are 0 and the task is not valid)")

    @model_validator(mode="after")
    def _at_most_trials(self) -> ValidityResult:
        if self.successes > self.trials:
            raise ValueError("successes cannot exceed trials")
        if (self.trials == 0) != (self.unsafe is not None):
            raise ValueError("trials is 0 exactly when the task was not run (unsafe, with why)")
        if self.unsafe is not None and self.mean_return is not None:
            raise ValueError("a task not run (unsafe) has no mean_return")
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
    job_id: Annotated[DbInt, Field(strict=True)] | None = Field(
        default=None, description="the validation job this evaluation ends (with its "
        "lease_token): stored, the job done and its campaign's next step queued, atomically")
    lease_token: LeaseToken | None = None

    @model_validator(mode="after")
    def _lease_with_job(self) -> ValidityCreate:
        if (self.job_id is None) != (self.lease_token is None):
            raise ValueError("job_id and lease_token go together")
        return self


class ValidityResultOut(BaseModel):
    task: dict[str, Any]
    trials: int
    successes: int
    mean_return: float | None
    unsafe: str | None = Field(default=None, description="not run: the predicted policy is "
                               "outside the robot's limits (why); null: run")
    valid: bool = Field(description="every trial succeeded (the paper's validity test); "
                        "false for a task not run")

    @model_validator(mode="before")
    @classmethod
    def _valid(cls, stored: Any) -> Any:
        # Stored without it: it follows from the counts (a task not run is not valid).
        if isinstance(stored, dict) and "valid" not in stored:
            return {**stored, "valid": stored["trials"] > 0
                    and stored["successes"] == stored["trials"]}
        return stored


class ValidityOut(BaseModel):
    id: int
    skill: str
    version: int
    method: Method
    seed: int
    job_id: int | None = Field(default=None, description="the validation job that posted it")
    results: list[ValidityResultOut]
    created_at: dt.datetime


class ValidityPage(BaseModel):
    items: list[ValidityOut]
    next_after: int | None = Field(description="pass as ?after= for the next page; null at end")


def add_evaluation(session: Session, specs: SpecCache, body: ValidityCreate) -> ValidityOut:
    """Store one evaluation of an existing model version; commit. NotFound for an unknown
    version, Invalid for a task the skill refuses or one tried twice in the same evaluation."""
    answer = stage_evaluation(session, specs, body)
    session.commit()
    return answer


def stage_evaluation(session: Session, specs: SpecCache, body: ValidityCreate,
                     job: Job | None = None) -> ValidityOut:
    """`add_evaluation` without the commit; ``job``: the validation job it ends, whose skill,
    version, method, tasks and trials it must match (Invalid naming the field otherwise), and
    whose held-out purpose its stream must have."""
    skill = get_skill(session, body.skill)
    version = version_row(session, skill, body.version)
    spec = specs.of(skill)
    results, seen = [], set()
    for i, result in enumerate(body.results):
        loc = ("body", "results", i, "task")
        task = spec.task_dict(spec.parse_task(result.task, loc))
        key = tuple(spec.flatten(task))
        if key in seen:
            raise Invalid(loc, "task tried twice in one evaluation")
        seen.add(key)
        # "unsafe" only where a task was not run: stored results of run tasks keep the shape
        # they always had.
        dumped = result.model_dump(exclude=set() if result.unsafe is not None else {"unsafe"})
        results.append({**dumped, "task": task})
    if job is not None:
        _matches_job(spec, job, skill.id, body, results)
    row = ValidityEvaluation(model_version_id=version.id, method=body.method, seed=body.seed,
                             results=results, job_id=None if job is None else job.id)
    session.add(row)
    session.flush()
    return ValidityOut.model_validate(row, from_attributes=True)  # read in the transaction


def _matches_job(spec: SkillSpec, job: Job, skill_id: int, body: ValidityCreate,
                 results: list[dict[str, Any]]) -> None:
    """A validation job's evaluation is the one it asked for: its skill, version, method,
    tasks, trials, on a held-out stream (gpdmp.streams: never the learner's draws)."""
    params = job.params or {}
    checks = [("skill", skill_id == job.skill_id, "the job's skill"),
              ("version", body.version == params.get("version"), "the job's version"),
              ("method", body.method == params.get("method"), "the job's method")]
    for field, ok, what in checks:
        if not ok:
            raise Invalid(("body", field), f"must be {what}")
    try:
        purpose, _ = streams.split(body.seed)
    except ValueError:
        purpose = None
    if purpose is not streams.Purpose.HELDOUT:
        raise Invalid(("body", "seed"), "a validation job's stream must be held out "
                      "(gpdmp.streams.Purpose.HELDOUT)", body.seed)
    asked = sorted(tuple(spec.flatten(t)) for t in params.get("tasks", []))
    if sorted(tuple(spec.flatten(r["task"])) for r in results) != asked:
        raise Invalid(("body", "results"), "must hold exactly the job's tasks")
    n, curtail = params.get("trials"), params.get("curtail")
    for i, r in enumerate(results):
        if r["trials"] == n or r.get("unsafe") is not None:
            continue
        # Curtailed: fewer trials only where the decision was fixed at the last of them.
        if (curtail and isinstance(n, int) and 0 < r["trials"] < n
                and _curtailed_here(r["successes"], r["trials"], n, curtail)):
            continue
        raise Invalid(("body", "results", i, "trials"), f"must be the job's {n} trials"
                      + (" or where its decision at the thresholds "
                         f"{', '.join(map(str, curtail))} was fixed" if curtail else "")
                      + " (0 only for a task not run: unsafe)", r["trials"])


def _curtailed_here(successes: int, trials: int, n: int, thresholds: list[float]) -> bool:
    """Decided after ``trials`` and not after the one before (whichever its outcome was)."""
    before = [(successes - 1, trials - 1)] if successes > 0 else []
    if trials - successes > 0:
        before.append((successes, trials - 1))
    return (decided(successes, trials, n, thresholds)
            and any(not decided(s, t, n, thresholds) for s, t in before))


def list_evaluations(session: Session, skill_name: str | None, version: int | None,
                     method: str | None, page: Page) -> ValidityPage:
    """A skill's evaluations in id order (of one version, or of all), one keyset page."""
    skill = get_skill(session, skill_name)
    query = (select(ValidityEvaluation)
             .join(ModelVersion, ModelVersion.id == ValidityEvaluation.model_version_id)
             .where(ModelVersion.skill_id == skill.id))
    if version is not None:
        version_row(session, skill, version)  # NotFound for a version that does not exist
        query = query.where(ModelVersion.version == version)
    if method is not None:
        query = query.where(ValidityEvaluation.method == method)
    rows, next_after = keyset(session, query, ValidityEvaluation.id, page)
    return ValidityPage(items=[ValidityOut.model_validate(r, from_attributes=True) for r in rows],
                        next_after=next_after)


def read_evaluation(session: Session, evaluation_id: int) -> ValidityOut:
    row = row_by_id(session, ValidityEvaluation, evaluation_id,
                    NotFound(f"validity evaluation {evaluation_id}"))
    return ValidityOut.model_validate(row, from_attributes=True)
