"""The campaign loop: after each of a campaign's jobs ends, settle the step, judge the campaign
(done, exhausted, failed) and queue its next steps, in the transaction that ended the job.

Planning reads only the database: the campaign row, its steps and their jobs, the skill's
current model version and the validity evaluations its validation jobs posted. So nothing is
lost or queued twice under a restart: `advance` is idempotent (it counts the jobs still queued
or running before it queues more), the campaign row is locked while it plans (PostgreSQL:
``FOR UPDATE``; SQLite: the write transaction's database lock), and `reconcile` runs it for
every running campaign at start-up and before each claim (a job that died by an expired lease,
or a service that stopped between a job's end and its planning, is picked up there).

One `advance`:

1. every step whose job has ended and is not yet settled gets its rollouts by kind, its model
   version, and (a validation that stored its evaluation) the coverage it measured
   (gpdmp.campaign.coverage), which becomes the campaign's when it tests a newer version than
   the campaign's coverage so far;
2. ``done`` when the coverage contains the range (its queued and running jobs are cancelled);
   ``failed`` when a job ended without spending a rollout (nothing to learn from: its retry
   would loop); ``exhausted`` when the budget is spent (once its last job has ended) or when
   the plan has nothing more to queue;
3. else up to ``workers`` minus the jobs in flight new steps from the planner
   (gpdmp.campaign.next_steps), each queued as a job: learn at the chosen task, starting from
   the model's prediction (the demonstration while the skill has no model), exploration capped
   at the campaign's ``max_rollouts`` and the budget left; or validate the current version at
   the planner's validation tasks on held-out stream 0 of the worker's environment, curtailed
   at the coverage threshold (a task's trials stop once its decision is fixed); a task whose
   prediction is outside the robot's limits is not run and counts as not valid.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import logging
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from gpdmp import campaign as planner
from gpdmp.logfmt import event
from gpdmp.model import PolynomialModel
from gpdmp.safety import peaks
from gpdmp.service import jobs
from gpdmp.service.campaigns import (
    ENDED_JOBS,
    MAX_BUDGET,
    CampaignOut,
    Suggestion,
    campaign_out,
    get_campaign,
    job_rollouts,
    parse_range,
    range_query,
    steps_of,
    total,
)
from gpdmp.service.errors import Conflict, NotFound
from gpdmp.service.fitting import Stack, StackCache, members
from gpdmp.service.prediction import PredictorCache
from gpdmp.service.repository import get_skill, skill_by_id
from gpdmp.service.skills import SkillSpec, SpecCache
from gpdmp.service.tables import (
    Campaign,
    CampaignStep,
    Job,
    ModelVersion,
    Primitive,
    Skill,
    ValidityEvaluation,
)
from gpdmp.service.types import in_db_range

log = logging.getLogger(__name__)

HELDOUT_STREAM = 0  # the environment's held-out stream every validation uses (as `validate`)
VALIDATION_POINTS = 16  # validation tasks per range axis (ball-in-cup 0.30-0.45: 1 cm apart)
SEED_SPACE = 2**32


@dataclass(frozen=True)
class Loop:
    """What planning needs beyond the session: the skills' specs, stacks and fitted models
    (the caches /predict uses) and the queue's settings."""

    specs: SpecCache
    stacks: StackCache
    predictors: PredictorCache
    max_attempts: int

    # ---- the hooks --------------------------------------------------------------------------

    def job_ended(self, session: Session, job: Job, now: dt.datetime) -> None:
        """jobs.Ended: plan the campaign the job belongs to (if any), in its transaction."""
        campaign_id = session.scalar(select(CampaignStep.campaign_id)
                                     .where(CampaignStep.job_id == job.id))
        if campaign_id is not None:
            self.advance(session, get_campaign(session, campaign_id, lock=True), now)

    def reconcile(self, session: Session, now: dt.datetime) -> int:
        """Advance every running campaign (start-up, each claim); commit. -> how many. A
        campaign another transaction is planning is skipped (PostgreSQL: SKIP LOCKED)."""
        ids = list(session.scalars(select(Campaign.id).where(Campaign.status == "running")
                                   .order_by(Campaign.id)))
        if not ids:
            session.rollback()
            return 0
        for campaign in session.scalars(select(Campaign).where(Campaign.id.in_(ids))
                                        .order_by(Campaign.id)
                                        .with_for_update(skip_locked=True)):
            self.advance(session, campaign, now)
        session.commit()
        return len(ids)

    # ---- the user's side ---------------------------------------------------------------------

    def start(self, session: Session, campaign: Campaign, now: dt.datetime) -> CampaignOut:
        """A new campaign's first planning (in its create transaction) -> its answer."""
        self.advance(session, campaign, now)
        return self.read(session, campaign, with_steps=True)

    def read(self, session: Session, campaign: Campaign, *, with_steps: bool) -> CampaignOut:
        return campaign_out(campaign, steps_of(session, campaign.id), with_steps=with_steps,
                            covered=campaign.coverage is not None
                            and planner.covers(campaign.coverage, campaign.task_range))

    def cancel(self, session: Session, campaign_id: int, now: dt.datetime) -> CampaignOut:
        """Cancel a running campaign and its queued and running jobs; commit. A cancelled one
        is answered as it is; one that ended otherwise is a Conflict (409)."""
        # An id no row can have is a 404 before any query (as every lookup by id).
        campaign_id = in_db_range(campaign_id, NotFound(f"campaign {campaign_id}"))
        # The jobs first, then the campaign: the order a job's end takes its locks in.
        session.scalars(
            select(Job).join(CampaignStep, CampaignStep.job_id == Job.id)
            .where(CampaignStep.campaign_id == campaign_id, Job.status.in_(("queued",
                                                                            "running")))
            .order_by(Job.id).with_for_update(of=Job)).all()
        campaign = get_campaign(session, campaign_id, lock=True)
        if campaign.status != "running":
            if campaign.status != "cancelled":
                raise Conflict(f"campaign {campaign_id} has already ended ({campaign.status})")
            answer = self.read(session, campaign, with_steps=True)
            session.rollback()
            return answer
        # Settle what ended before (its rollouts and coverage count), queue nothing more.
        rows = self._settled(session, self.specs.of(skill_by_id(session, campaign.skill_id)),
                             campaign, now)
        self._end(session, campaign, "cancelled", "cancelled by request",
                  [(s, j) for s, j, _ in rows if j.status not in ENDED_JOBS], now)
        answer = self.read(session, campaign, with_steps=True)
        session.commit()
        return answer

    def suggest(self, session: Session, name: str, query: dict[str, str]) -> Suggestion:
        """The active plan's next step over the range in ``query`` for the skill as it is."""
        skill = get_skill(session, name)
        spec = self.specs.of(skill)
        task_range = parse_range(spec, range_query(spec, query), ("query",))
        latest = self._latest_evaluation(session, skill)
        found = None if latest is None else coverage_of(spec, latest.results)
        state = self._state(session, spec, skill, task_range, fixed=None, rows=[], spent=0,
                            budget=MAX_BUDGET, latest=latest)
        chosen = planner.next_steps("active", state, 1, np.random.default_rng(0))
        step = chosen[0] if chosen else None
        return Suggestion(
            skill=skill.name, range=task_range, version=skill.current_version, coverage=found,
            task=None if step is None or step.kind != "learn" else step.task,
            kind="learn" if step is None else step.kind,
            score=None if step is None or step.score is None else float(step.score),
            reason="the range is covered: nothing to learn" if step is None else step.reason)

    # ---- one round of planning --------------------------------------------------------------

    def advance(self, session: Session, campaign: Campaign, now: dt.datetime) -> None:
        """Settle ended steps, judge, queue; flush, do not commit (module docstring)."""
        if campaign.status != "running":
            return
        skill = skill_by_id(session, campaign.skill_id)
        spec = self.specs.of(skill)
        unsettled = session.scalar(
            select(func.count()).select_from(CampaignStep).join(Job, Job.id == CampaignStep.job_id)
            .where(CampaignStep.campaign_id == campaign.id, CampaignStep.finished_at.is_(None),
                   Job.status.in_(ENDED_JOBS)))
        rows = self._settled(session, spec, campaign, now)
        spent = total([step.rollouts or job_rollouts(job, evaluation)
                       for step, job, evaluation in rows])["total"]
        in_flight = [(s, j) for s, j, _ in rows if j.status not in ENDED_JOBS]
        if rows and not unsettled and len(in_flight) >= campaign.workers:
            return  # nothing ended since the last round and no slot is free: nothing to decide
        state = self._state(session, spec, skill, campaign.task_range, fixed=campaign.tasks,
                            rows=rows, spent=spent, budget=campaign.budget,
                            latest=self._validated(rows))
        if planner.finished(state) == "done":
            self._end(session, campaign, "done", None, in_flight, now)
            return
        # A learn job without an exploration rollout, or a validation that failed without a
        # trial: planning again would only repeat it. (A validation whose predictions are all
        # outside the robot's limits ends done, every task not run and not valid.)
        barren = next((j for s, j, e in rows if j.status in ("failed", "dead")
                       and job_rollouts(j, e)["validation" if s.kind == "validate"
                                              else "exploration"] == 0), None)
        if barren is not None:
            self._end(session, campaign, "failed", f"job {barren.id} ended without a rollout: "
                      f"{(barren.error or '').partition(chr(10))[0][:200]}", in_flight, now)
            return
        if spent >= campaign.budget:
            if not in_flight:
                self._end(session, campaign, "exhausted", f"budget spent: {spent} of "
                          f"{campaign.budget} rollouts", [], now)
            return
        free = campaign.workers - len(in_flight)
        if free <= 0:
            return
        rng = np.random.default_rng([campaign.seed, len(rows)])
        chosen = planner.next_steps(campaign.plan, state, free, rng)[:free]
        for i, step in enumerate(chosen):
            self._queue(session, spec, skill, campaign, step, len(rows) + i + 1, spent, now)
        if not chosen and not in_flight:
            self._end(session, campaign, "exhausted", "the plan has nothing more to try",
                      [], now)
            return
        campaign.updated_at = now
        session.flush()

    def _settled(self, session: Session, spec: SkillSpec, campaign: Campaign,
                 now: dt.datetime) -> list[tuple[CampaignStep, Job, ValidityEvaluation | None]]:
        """The campaign's steps, each whose job has ended settled (rollouts, coverage)."""
        rows = steps_of(session, campaign.id)
        for step, job, evaluation in rows:
            if job.status in ENDED_JOBS and step.finished_at is None:
                self._settle(spec, campaign, step, job, evaluation, now)
        return rows

    def _settle(self, spec: SkillSpec, campaign: Campaign, step: CampaignStep, job: Job,
                evaluation: ValidityEvaluation | None, now: dt.datetime) -> None:
        step.rollouts = job_rollouts(job, evaluation)
        step.version = job.version
        step.finished_at = now
        if evaluation is not None and job.status == "done":
            found = coverage_of(spec, evaluation.results)
            if campaign.coverage_version is None or evaluation.version >= campaign.coverage_version:
                campaign.coverage, campaign.coverage_version = found, evaluation.version
        step.coverage = campaign.coverage

    def _end(self, session: Session, campaign: Campaign, status: str, why: str | None,
             in_flight: list[tuple[CampaignStep, Job]], now: dt.datetime) -> None:
        for _, job in in_flight:  # nothing of an ended campaign runs on
            jobs.cancel_in(job, now, "cancelled: its campaign ended")
        campaign.status = status  # type: ignore[assignment]
        campaign.error = why
        campaign.updated_at = campaign.finished_at = now
        session.flush()
        event(log, "campaign_end", campaign=campaign.id, status=status, why=why,
              coverage=campaign.coverage)

    def _queue(self, session: Session, spec: SkillSpec, skill: Skill, campaign: Campaign,
               step: Any, position: int, spent: int, now: dt.datetime) -> None:
        seed = _job_seed(campaign.seed, position)
        if step.kind == "validate":
            if skill.current_version == 0:  # the planner's error: nothing to validate yet
                event(log, "campaign_step_skipped", logging.WARNING, campaign=campaign.id,
                      why="validate without a model")
                return
            # Curtailed at the campaign's threshold: the coverage is the one of every trial,
            # with fewer robot trials (gpdmp.campaign, "Curtailed validation").
            params = {"version": skill.current_version, "method": "model",
                      "tasks": validation_tasks(spec, campaign.task_range),
                      "trials": campaign.trials, "heldout": HELDOUT_STREAM,
                      "curtail": [planner.VALID_RATE]}
            job = jobs.queue(session, skill.id, {}, init="model", method="model", seed=seed,
                             max_rollouts=1, max_attempts=self.max_attempts, now=now,
                             kind="validate", params=params)
            task = None
        else:
            task = spec.task_dict(np.asarray(spec.flatten(step.task), float))
            left = max(1, campaign.budget - spent)
            init = "model" if skill.current_version > 0 else "demonstration"
            unsafe = self._unsafe_prediction(session, spec, skill, task) if init == "model" else []
            if unsafe:
                # The worker would refuse this start before any rollout (the safety gate) and
                # the campaign would end failed; the nearest stored primitive is a policy the
                # robot has run. Extrapolating to the range's ends is where this happens (the
                # paper's Fig. 7).
                init = "nearest"
                step = planner.Step(step.kind, step.task, step.score, f"{step.reason}; the "
                                    f"model's prediction there is outside the robot's limits "
                                    f"({unsafe[0]}): starts from the nearest primitive")
            job = jobs.queue(session, skill.id, task, init=init, method="model", seed=seed,
                             max_rollouts=min(campaign.max_rollouts, left),
                             max_attempts=self.max_attempts, now=now)
        session.add(CampaignStep(campaign_id=campaign.id, position=position, kind=step.kind,
                                 task=task, job_id=job.id,
                                 score=None if step.score is None else float(step.score),
                                 reason=str(step.reason)[:500], created_at=now))
        session.flush()
        event(log, "campaign_step", campaign=campaign.id, step=position, kind=step.kind,
              task=task, job=job.id, score=step.score, reason=step.reason)

    # ---- the planner's view -----------------------------------------------------------------

    @staticmethod
    def _validated(rows: list[tuple[CampaignStep, Job, ValidityEvaluation | None]]
                   ) -> ValidityEvaluation | None:
        """The campaign's evaluation its coverage came from (the newest version's)."""
        done = [e for _, j, e in rows if e is not None and j.status == "done"]
        return max(done, key=lambda e: (e.version, e.id), default=None)

    @staticmethod
    def _latest_evaluation(session: Session, skill: Skill) -> ValidityEvaluation | None:
        """The skill's evaluation of its newest validated version (method model)."""
        return session.scalar(
            select(ValidityEvaluation)
            .join(ModelVersion, ModelVersion.id == ValidityEvaluation.model_version_id)
            .where(ModelVersion.skill_id == skill.id, ValidityEvaluation.method == "model")
            .order_by(ModelVersion.version.desc(), ValidityEvaluation.id.desc()).limit(1))

    def _state(self, session: Session, spec: SkillSpec, skill: Skill,
               task_range: dict[str, Any], *, fixed: list[dict[str, Any]] | None,
               rows: list[tuple[CampaignStep, Job, Any]], spent: int, budget: int,
               latest: ValidityEvaluation | None) -> Any:
        """gpdmp.campaign's state of a campaign, read from the database.

        - learned: the tasks of the current model's learned primitives (their learning cost:
          the job's exploration and stop-test rollouts, else the primitive's own count), and
          the tasks of the campaign's learn jobs that ended without a primitive (so a task
          whose learning failed is not chosen again; its rollouts count as its cost), each
          learned primitive with the version that inserted it (the active rule re-learns it
          once a validation since found it not valid; a failed job's task has none);
          anchors: the model's other primitives (demonstrations, manual ones);
        - pending: the tasks of its learn jobs in flight; validating: the version of its
          validation in flight;
        - variance: the current model's predictive variance at the candidates
          (gpdmp.campaign.model_variance over its primitives), None without a model.
        """
        version = skill.current_version
        stack, sources, costs = self._members(session, spec, skill)
        learned, anchors = [], []
        for task, source, cost, since in zip(self._dicts(spec, stack.tasks), sources, costs,
                                             self._inserted(session, skill, stack.ids),
                                             strict=True):
            if source == "learned":
                learned.append(planner.LearnedTask(task, cost, since))
            else:
                anchors.append(task)
        pending, validating = [], None
        for _, job, evaluation in rows:
            if job.status not in ENDED_JOBS:
                if job.kind == "validate":
                    validating = int((job.params or {})["version"])
                else:
                    pending.append(self._scalar_task(spec, job.task))
            elif job.kind == "learn" and job.status != "done":
                spent_here = job_rollouts(job, evaluation)
                learned.append(planner.LearnedTask(self._scalar_task(spec, job.task),
                                                   spent_here["exploration"]
                                                   + spent_here["stop_test"]))
        state = planner.CampaignState(
            task_range={k: tuple(v) for k, v in task_range.items()},
            tasks=[self._scalar_task(spec, t) for t in fixed or ()], learned=learned,
            anchors=anchors, pending=pending, validating=validating,
            evaluation=None if latest is None else planner.Evaluation(
                version=latest.version, tasks=[self._scalar_task(spec, r["task"])
                                               for r in latest.results],
                successes=[int(r["successes"]) for r in latest.results],
                trials=[int(r["trials"]) for r in latest.results]),
            model_version=version or None, budget=budget, spent=spent,
            n_per_axis=VALIDATION_POINTS)
        if version and len(stack.ids):
            state.variance = self._variance(session, spec, skill, stack, state.candidates())
        return state

    def _members(self, session: Session, spec: SkillSpec, skill: Skill
                 ) -> tuple[Stack, list[str], list[int]]:
        """The current model's primitives (stacked), their sources and learning costs."""
        ids = members(session, skill.id, skill.current_version)
        stack = self.stacks.stack(session, spec, ids)
        # The skill's primitives, not an IN list of the ids (past the bound-parameter limits
        # of SQLite and PostgreSQL at 100,000 primitives); the stack keeps the members.
        rows = {p.id: (p, j) for p, j in session.execute(
            select(Primitive, Job).outerjoin(Job, Job.id == Primitive.job_id)
            .where(Primitive.skill_id == skill.id))} if ids else {}
        sources, costs = [], []
        for i in stack.ids:
            primitive, job = rows[i]
            sources.append(primitive.source)
            spent = job_rollouts(job, None) if job is not None else None
            costs.append(spent["exploration"] + spent["stop_test"] if spent
                         else int(primitive.rollouts or 0))
        return stack, sources, costs

    @staticmethod
    def _inserted(session: Session, skill: Skill, ids: Any) -> list[int | None]:
        """The model version that inserted each primitive of ``ids`` (in that order)."""
        ids = [int(i) for i in ids]
        # Every insert of the skill, not an IN list of the ids (as in _members).
        found = {int(p): int(v) for p, v in session.execute(
            select(ModelVersion.primitive_id, ModelVersion.version)
            .where(ModelVersion.skill_id == skill.id, ModelVersion.cause == "insert"))
            } if ids else {}
        return [found.get(i) for i in ids]

    def _model(self, session: Session, spec: SkillSpec, skill: Skill) -> PolynomialModel | None:
        """The current version's global model, from the predictor cache (None: no model)."""
        try:
            predictor = self.predictors.get(session, spec, skill.current_version, "model",
                                            max_gpr=0)  # max_gpr: for the gpr baseline only
        except Conflict:  # version 0, or every primitive retracted
            return None
        return cast(PolynomialModel, predictor.estimator)

    def _variance(self, session: Session, spec: SkillSpec, skill: Skill, stack: Stack,
                  query: list[dict[str, float]]) -> np.ndarray | None:
        """The model's predictive variance [M, D] at ``query``. gpdmp.campaign.model_variance
        orders task dicts by sorted name; the model orders them as the skill declares its
        parameters: so both go in keyed by their position (the order is then the same)."""
        model = self._model(session, spec, skill)
        if model is None:
            return None
        names = [p.name for p in spec.params]

        def keyed(tasks: list[dict[str, float]]) -> list[dict[str, float]]:
            return [{f"{i:03d}": float(t[n]) for i, n in enumerate(names)} for t in tasks]

        fitted = keyed(Loop._dicts(spec, stack.tasks))
        return planner.model_variance(model, fitted, stack.weights, keyed(query))

    def _unsafe_prediction(self, session: Session, spec: SkillSpec, skill: Skill,
                           task: dict[str, Any]) -> list[str]:
        """What the current model's prediction at ``task`` exceeds of the robot's limits
        (gpdmp.safety; empty: within them, or the skill declares none)."""
        if spec.limits is None:
            return []
        model = self._model(session, spec, skill)
        if model is None:
            return []
        with np.errstate(over="ignore", invalid="ignore"):
            weights = model.predict(np.asarray(spec.flatten(task), float)[None])[0]  # [D, N]
        return peaks(spec.config, weights[None]).violations(spec.limits)

    @staticmethod
    def _dicts(spec: SkillSpec, tasks: np.ndarray) -> list[dict[str, float]]:
        names = [p.name for p in spec.params]
        return [{n: float(x) for n, x in zip(names, row, strict=True)} for row in tasks]

    @staticmethod
    def _scalar_task(spec: SkillSpec, task: dict[str, Any]) -> dict[str, float]:
        return {p.name: float(task[p.name]) for p in spec.params}


def _job_seed(seed: int, position: int) -> int:
    """A learning seed per (campaign seed, step): distinct steps learn with distinct noise."""
    digest = hashlib.sha256(f"campaign {seed} step {position}".encode()).digest()
    return int.from_bytes(digest[:8], "big") % SEED_SPACE


def validation_tasks(spec: SkillSpec, task_range: dict[str, Any]) -> list[dict[str, Any]]:
    """The tasks a validation tests: the planner's candidates over the range (those the
    active rule reads the held-out results of)."""
    return [dict(t) for t in planner.candidates(task_range, VALIDATION_POINTS)]


def coverage_of(spec: SkillSpec, results: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The coverage (gpdmp.campaign.coverage) of one evaluation's results."""
    return planner.coverage([r["task"] for r in results], [r["successes"] for r in results],
                            [r["trials"] for r in results])
