"""Campaigns: bodies of the API and the user's side (create, read, list, cancel, suggest).

A campaign names a task range a skill must cover (``{"length": [0.30, 0.45]}``), a plan
(``active``, ``grid``, ``fixed``), a budget of rollouts and how many jobs may run at once. The
service then chooses each step with the planner (gpdmp.campaign), queues it as a job (learn at a
task, or validate the current model version on held-out draws) and plans again whenever one
ends (gpdmp.service.campaign_loop). Its coverage is the latest validation's (gpdmp.campaign
.coverage): ``done`` once it contains the range, ``exhausted`` when the budget is spent first.

Rollouts are counted from the campaign's jobs: a learn job's ``progress.rollouts``
(exploration) and ``progress.check_rollouts`` (stop tests), a validation's trials (the results
of the evaluation it posted). A running job counts what its last heartbeat reported.
"""

from __future__ import annotations

import datetime as dt
import math
from typing import Annotated, Any

from pydantic import BaseModel, Field, model_validator
from sqlalchemy import select
from sqlalchemy.orm import Session

from gpdmp.constants import (
    ENDED_STATUSES,
    MAX_JOB_ROLLOUTS,
    MAX_ROLLOUTS,
    N_VALIDITY,
    CampaignStatus,
    JobKind,
    JobStatus,
    Plan,
)
from gpdmp.service.errors import Invalid, NotFound
from gpdmp.service.pages import Page, keyset
from gpdmp.service.repository import Keyed, get_skill, remember_key, replay, row_by_id
from gpdmp.service.schemas import Bounds, Strict, TaskValue
from gpdmp.service.skills import SkillSpec, SpecCache
from gpdmp.service.tables import Campaign, CampaignStep, Job, ValidityEvaluation
from gpdmp.service.types import ParameterName, SkillName

MAX_BUDGET = 10_000_000
MAX_WORKERS = 64
MAX_TRIALS = 1_000
MAX_FIXED_TASKS = 200
DEFAULT_BUDGET = 3_000
ENDED_JOBS = frozenset(ENDED_STATUSES)

TaskBody = dict[ParameterName, TaskValue | list[TaskValue]]


class CampaignCreate(Strict):
    skill: SkillName | None = Field(default=None,
                                    description="default: the service's default skill")
    range: dict[ParameterName, Bounds] = Field(
        examples=[{"length": [0.30, 0.45]}], min_length=1, max_length=16,
        description="per task parameter [lo, hi] to cover: every (scalar) parameter of the "
        "skill, inside its limits, lo < hi")
    plan: Plan = Field(default="active", description="how the next task is chosen")
    tasks: list[TaskBody] | None = Field(
        default=None, max_length=MAX_FIXED_TASKS,
        description="the fixed plan's tasks, learned in this order (fixed only)")
    budget: int = Field(default=DEFAULT_BUDGET, ge=1, le=MAX_BUDGET, strict=True,
                        description="rollouts of every kind (exploration, stop tests, "
                        "validation) the campaign may spend")
    seed: Annotated[int, Field(ge=0, lt=2**32, strict=True)] = 0
    workers: int = Field(default=1, ge=1, le=MAX_WORKERS, strict=True,
                         description="how many of its jobs may run at once")
    max_rollouts: int = Field(default=MAX_ROLLOUTS, ge=1, le=MAX_JOB_ROLLOUTS, strict=True,
                              description="cap on the exploration rollouts of each learn job")
    trials: int = Field(default=N_VALIDITY, ge=1, le=MAX_TRIALS, strict=True,
                        description="held-out rollouts per task of each validation")

    @model_validator(mode="after")
    def _tasks_for_fixed(self) -> CampaignCreate:
        if self.plan == "fixed" and not self.tasks:
            raise ValueError("a fixed plan needs its tasks")
        if self.plan != "fixed" and self.tasks is not None:
            raise ValueError("tasks apply to the fixed plan only")
        return self


class Rollouts(BaseModel):
    exploration: int = Field(description="PoWER's exploration rollouts")
    stop_test: int = Field(description="rollouts of the learners' stopping tests")
    validation: int = Field(description="held-out rollouts of the validations")
    total: int = Field(description="every trial a robot would run")


class CampaignStepOut(BaseModel):
    position: int = Field(description="1, 2, ... in the order chosen")
    kind: JobKind
    task: dict[str, Any] | None = Field(description="the task learned (learn), null (validate)")
    job_id: int
    job_status: JobStatus
    score: float | None
    reason: str = Field(description="why the planner chose it, one line")
    rollouts: Rollouts = Field(description="what its job spent (so far, while it runs)")
    version: int | None = Field(description="model version it made (learn) or tested "
                                "(validate)")
    coverage: dict[str, Any] | None = Field(description="the campaign's coverage after it "
                                            "(set once its job has ended)")


class CampaignOut(BaseModel):
    id: int
    skill: str
    range: dict[str, Any]
    plan: Plan
    tasks: list[dict[str, Any]] | None
    budget: int
    seed: int
    workers: int
    max_rollouts: int
    trials: int
    status: CampaignStatus
    error: str | None = Field(description="why it ended as it did (exhausted, failed)")
    coverage: dict[str, Any] | None = Field(
        description="the validity range of the latest validated model version on held-out "
        "draws, per task parameter (gpdmp.campaign.coverage), or null")
    coverage_version: int | None
    covered: bool = Field(description="the coverage contains the range")
    rollouts: Rollouts
    steps: list[CampaignStepOut] | None = Field(description="in order; null in lists")
    created_at: dt.datetime
    updated_at: dt.datetime
    finished_at: dt.datetime | None


class CampaignPage(BaseModel):
    items: list[CampaignOut]
    next_after: int | None = Field(description="pass as ?after= for the next page; null at end")


class Suggestion(BaseModel):
    """The next task the active plan would learn, for a user learning by hand."""

    skill: str
    range: dict[str, Any]
    task: dict[str, Any] | None = Field(description="null: the plan would validate next")
    kind: JobKind
    score: float | None
    reason: str
    version: int = Field(description="the model version it was computed from")
    coverage: dict[str, Any] | None


# ---- checking a request ------------------------------------------------------------------------

def parse_range(spec: SkillSpec, raw: dict[str, Any], loc: tuple[str | int, ...]
                ) -> dict[str, list[float]]:
    """The range as stored ({name: [lo, hi]}): every parameter of the skill given, each inside
    its limits, lo < hi; else Invalid naming the field. Scalar task parameters only (the
    planner's candidate grid is one axis per parameter, gpdmp.campaign)."""
    extra = sorted(set(raw) - {p.name for p in spec.params})
    if extra:
        raise Invalid((*loc, extra[0]), f"unknown task parameter of skill '{spec.name}'")
    out: dict[str, list[float]] = {}
    for p in spec.params:
        if p.name not in raw:
            raise Invalid((*loc, p.name), "task parameter is required (the range to cover)")
        value = raw[p.name]
        if p.size > 1:
            raise Invalid((*loc, p.name), "campaigns cover scalar task parameters only; this "
                          f"one has {p.size} components")
        if len(value) != 2 or isinstance(value[0], list):
            raise Invalid((*loc, p.name), "expected [lo, hi]", value)
        lo, hi = (float(v) for v in value)
        if not lo < hi:
            raise Invalid((*loc, p.name), f"empty range: lo {lo} is not below hi {hi}", value)
        if p.limits and not (p.limits[0] <= lo and hi <= p.limits[1]):
            where = f"[{p.limits[0]}, {p.limits[1]}] {p.unit}".rstrip()
            raise Invalid((*loc, p.name), f"outside the skill's limits {where}", value)
        out[p.name] = [lo, hi]
    return out


def range_query(spec: SkillSpec, query: dict[str, str]) -> dict[str, Any]:
    """A range given as query parameters, ``{param}_min`` and ``{param}_max``, as the body's
    range (checked by `parse_range`); Invalid naming the query parameter."""
    out: dict[str, Any] = {}
    names = {f"{p.name}_{end}" for p in spec.params for end in ("min", "max")}
    extra = sorted(set(query) - names)
    if extra:
        raise Invalid(("query", extra[0]), "unknown query parameter: the range is given as "
                      "{param}_min and {param}_max per task parameter")
    for p in spec.params:
        ends = []
        for end in ("min", "max"):
            raw = query.get(f"{p.name}_{end}")
            if raw is None:
                raise Invalid(("query", f"{p.name}_{end}"), "required (the range to cover)")
            try:
                value = float(raw)
            except ValueError:
                value = math.nan
            if not math.isfinite(value):
                raise Invalid(("query", f"{p.name}_{end}"), "must be a finite number", raw)
            ends.append(value)
        out[p.name] = ends
    return out


def range_bounds(spec: SkillSpec, task_range: dict[str, Any]) -> list[tuple[float, float]]:
    """The stored range per task parameter, in the skill's order."""
    return [(float(task_range[p.name][0]), float(task_range[p.name][1])) for p in spec.params]


def _fixed_tasks(spec: SkillSpec, tasks: list[dict[str, Any]],
                 bounds: list[tuple[float, float]]) -> list[dict[str, Any]]:
    out = []
    for i, task in enumerate(tasks):
        loc = ("body", "tasks", i)
        vector = spec.parse_task(task, loc)
        for x, (lo, hi), name in zip(vector, bounds, [p.name for p in spec.params],
                                     strict=True):
            if not lo <= x <= hi:
                raise Invalid((*loc, name), f"outside the campaign's range [{lo}, {hi}]",
                              float(x))
        out.append(spec.task_dict(vector))
    return out


# ---- reading -----------------------------------------------------------------------------------

def job_rollouts(job: Job, evaluation: ValidityEvaluation | None) -> dict[str, int]:
    """What one job spent, by kind: a learn job's reported progress over all its attempts, a
    validation's trials (those of the attempt that posted them: a validation reports its trials
    only at its end, so an attempt that died before is not counted)."""
    if job.kind == "validate":
        trials = sum(int(r["trials"]) for r in evaluation.results) if evaluation else 0
        return {"exploration": 0, "stop_test": 0, "validation": trials}
    progress = job.progress or {}
    # Every attempt's: a reclaimed job's earlier attempts ran on the robot too.
    return {"exploration": int(progress.get("rollouts") or 0) + (job.earlier_rollouts or 0),
            "stop_test": (int(progress.get("check_rollouts") or 0)
                          + (job.earlier_check_rollouts or 0)),
            "validation": 0}


def total(parts: list[dict[str, int]]) -> dict[str, int]:
    out = {kind: sum(p[kind] for p in parts) for kind in ("exploration", "stop_test",
                                                          "validation")}
    return {**out, "total": sum(out.values())}


def steps_of(session: Session, campaign_id: int
             ) -> list[tuple[CampaignStep, Job, ValidityEvaluation | None]]:
    """A campaign's steps in order, each with its job and the evaluation that job posted."""
    query = (select(CampaignStep, Job, ValidityEvaluation)
             .join(Job, Job.id == CampaignStep.job_id)
             .outerjoin(ValidityEvaluation, ValidityEvaluation.job_id == Job.id)
             .where(CampaignStep.campaign_id == campaign_id)
             .order_by(CampaignStep.position))
    return [(s, j, e) for s, j, e in session.execute(query)]


def campaign_out(campaign: Campaign, rows: list[tuple[CampaignStep, Job, Any]], *,
                 with_steps: bool, covered: bool) -> CampaignOut:
    steps = []
    parts = []
    for step, job, evaluation in rows:
        spent = step.rollouts or job_rollouts(job, evaluation)
        parts.append(spent)
        steps.append(CampaignStepOut(
            position=step.position, kind=step.kind, task=step.task, job_id=job.id,
            job_status=job.status, score=step.score, reason=step.reason,
            rollouts=Rollouts(**total([spent])), version=step.version,
            coverage=step.coverage))
    return CampaignOut(
        id=campaign.id, skill=campaign.skill, range=campaign.task_range, plan=campaign.plan,
        tasks=campaign.tasks, budget=campaign.budget, seed=campaign.seed,
        workers=campaign.workers, max_rollouts=campaign.max_rollouts, trials=campaign.trials,
        status=campaign.status, error=campaign.error, coverage=campaign.coverage,
        coverage_version=campaign.coverage_version, covered=covered,
        rollouts=Rollouts(**total(parts)), steps=steps if with_steps else None,
        created_at=campaign.created_at, updated_at=campaign.updated_at,
        finished_at=campaign.finished_at)


def get_campaign(session: Session, campaign_id: int, *, lock: bool = False) -> Campaign:
    return row_by_id(session, Campaign, campaign_id, NotFound(f"campaign {campaign_id}"),
                     lock=lock)


def list_campaigns(session: Session, skill: str | None, status: CampaignStatus | None,
                   where: Page, covered) -> CampaignPage:
    """Campaigns in id order, one keyset page, without their steps."""
    query = select(Campaign)
    if skill:
        query = query.where(Campaign.skill_id == get_skill(session, skill).id)
    if status:
        query = query.where(Campaign.status == status)
    rows, next_after = keyset(session, query, Campaign.id, where)
    return CampaignPage(items=[covered(session, c, with_steps=False) for c in rows],
                        next_after=next_after)


# ---- creating ----------------------------------------------------------------------------------

def create(session: Session, specs: SpecCache, body: CampaignCreate,
           idempotency_key: str | None, *, now: dt.datetime, start) -> Keyed:
    """Store the campaign and queue its first steps (``start``: the loop's first planning, in
    the same transaction); commit. Checked here: the range against the skill, the fixed
    tasks against the range."""
    skill = get_skill(session, body.skill, lock=True)
    stored, digest = replay(session, idempotency_key, "POST /campaigns",
                            {**body.model_dump(mode="json"), "skill": skill.name})
    if stored is not None:
        return Keyed(stored, replayed=True)
    spec = specs.of(skill)
    task_range = parse_range(spec, body.range, ("body", "range"))
    tasks = (None if body.tasks is None
             else _fixed_tasks(spec, body.tasks, range_bounds(spec, task_range)))
    campaign = Campaign(skill_id=skill.id, task_range=task_range, plan=body.plan, tasks=tasks,
                        budget=body.budget, seed=body.seed, workers=body.workers,
                        max_rollouts=body.max_rollouts, trials=body.trials, status="running",
                        created_at=now, updated_at=now)
    session.add(campaign)
    session.flush()
    answer = start(session, campaign).model_dump(mode="json")
    remember_key(session, idempotency_key, "POST /campaigns", digest, 202, answer)
    session.commit()
    return Keyed(answer, replayed=False)
