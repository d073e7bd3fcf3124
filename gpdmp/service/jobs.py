"""The learning-job queue: its rules (``TRANSITIONS``) and every state change of a job as one
function over a write session.

A job is submitted ``queued``; a worker claims it (``running``, with a lease: a random token
and an expiry); while it learns it heartbeats (extending the lease, reporting progress, hearing
of a cancellation); it completes (the primitive is stored, the model refitted and the job
``done``, all in the caller's single transaction) or fails. A retryable failure or an expired
lease queues the job again until it has been claimed ``max_attempts`` times, then it is
``dead``; a failure that is not retryable makes it ``failed``; a cancellation ends it
``cancelled`` wherever it is.

``TRANSITIONS`` holds every (state, event) pair: allowed with its target (the first whose guard
holds), answered without a change (a repeat, or news for the caller), or refused with its error
(gpdmp.service.errors: NotAllowed, LeaseLost); a worker's event without the current lease is
LeaseLost in any state. `decide` reads it; the functions below only gather the facts (is this
the current lease, was the failure retryable, are attempts left) and apply its answer.

Fencing: the service keeps only the SHA-256 of a lease token. A claim, an expiry and a
failure replace or clear it, so a worker holding an old lease is refused (LeaseLost) and changes
nothing; the holder of the current lease may repeat a complete (network retry) and gets the
same answer without a second primitive.

Claiming: PostgreSQL locks the chosen row with ``FOR UPDATE SKIP LOCKED`` (concurrent claimers
take different jobs without waiting for each other); SQLite's write transaction begins
IMMEDIATE (gpdmp.service.db), which serialises claimers on the database lock.

Each function takes ``now`` so that tests can drive the clock; the routes pass the wall clock.

``ended``: the functions that can end a job take a hook called with the job, in the same
transaction, once it has ended (a campaign plans its next step there: gpdmp.service
.campaign_loop); None for none.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import logging
import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal, get_args

from sqlalchemy import select
from sqlalchemy.orm import Session

from gpdmp.constants import ENDED_STATUSES, JOB_STATUSES, JobInit, JobKind, JobStatus
from gpdmp.logfmt import event as log_event
from gpdmp.service.errors import Invalid, JobNotFound, LeaseLost, NotAllowed, NotFound
from gpdmp.service.fitting import StackCache
from gpdmp.service.pages import Page, keyset
from gpdmp.service.repository import (
    Keyed,
    add_primitive,
    get_skill,
    get_version,
    remember_key,
    replay,
    row_by_id,
    skill_by_id,
    version_row,
)
from gpdmp.service.schemas import (
    HeartbeatAnswer,
    JobComplete,
    JobCreate,
    JobDone,
    JobFail,
    JobHeartbeat,
    JobOut,
    JobPage,
    JobProgress,
    ModelVersionSummary,
    PrimitiveOut,
)
from gpdmp.service.skills import SpecCache
from gpdmp.service.tables import Job, ModelAlias, ModelVersion, Primitive, Skill

log = logging.getLogger(__name__)

QUEUED, RUNNING, DONE, FAILED, DEAD, CANCELLED = JOB_STATUSES
ENDED = frozenset(ENDED_STATUSES)
Event = Literal["submit", "claim", "heartbeat", "complete", "fail", "release", "expire",
                "cancel"]
EVENTS: tuple[Event, ...] = get_args(Event)
# The worker's events: only the holder of the job's current lease may send them (a token that
# is not the current one is LeaseLost in every state, before the table is read).
LEASED: frozenset[Event] = frozenset({"heartbeat", "complete", "fail", "release"})
EXPIRED_ERROR = "lease expired: the worker stopped heartbeating"
# Called with a job that has just ended, inside the transaction that ended it.
Ended = Callable[[Session, Job, dt.datetime], None] | None


# ---- the rules ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class Facts:
    """What the rules may ask about a move: does the caller hold the job's current lease (the
    worker's events need it), was the failure retryable, are attempts left."""

    lease_held: bool = True
    retryable: bool = True
    attempts_left: bool = True


@dataclass(frozen=True)
class Guard:
    name: str
    holds: Callable[[Facts], bool]


RETRY = Guard("retryable, attempts left", lambda f: f.retryable and f.attempts_left)
RETRYABLE = Guard("retryable, no attempt left", lambda f: f.retryable)
ATTEMPTS_LEFT = Guard("attempts left", lambda f: f.attempts_left)


@dataclass(frozen=True)
class Go:
    """Allowed: the job moves to ``to`` (the same state for a heartbeat) if ``when`` holds."""

    to: JobStatus
    when: Guard | None = None


@dataclass(frozen=True)
class Stay:
    """Answered, nothing changes: a repeat, or news the caller must hear."""

    reason: str


@dataclass(frozen=True)
class Refuse:
    error: type[NotAllowed] | type[LeaseLost]
    reason: str


Rule = tuple[Go, ...] | Stay | Refuse
State = JobStatus | None  # None: the job does not exist yet (only "submit" applies)


def _rules() -> dict[tuple[State, Event], Rule]:
    no_lease = "no lease: the job is {} (its lease expired, was handed back or has ended)"
    table: dict[tuple[State, Event], Rule] = {}
    for state in (None, *JOB_STATUSES):
        for ev in EVENTS:  # the defaults, overridden below where something else applies
            if state is None:
                rule: Rule = Refuse(NotAllowed, "a job is submitted before anything else")
            elif ev == "submit":
                rule = Refuse(NotAllowed, "the job has been submitted already")
            elif state in ENDED:
                rule = Refuse(NotAllowed, f"the job has ended ({state})")
            elif ev == "claim":
                rule = Refuse(NotAllowed, f"only a queued job can be claimed; it is {state}")
            elif ev == "expire":
                rule = Refuse(NotAllowed, f"only a running job's lease expires; it is {state}")
            else:
                rule = Refuse(NotAllowed, f"{ev} is not possible while the job is {state}")
            table[state, ev] = rule
    for state in (QUEUED, FAILED, DEAD):  # a claim, an expiry and a failure clear the lease
        for ev in LEASED:
            table[state, ev] = Refuse(LeaseLost, no_lease.format(state))
    table.update({
        (None, "submit"): (Go(QUEUED),),
        (QUEUED, "claim"): (Go(RUNNING),),
        (QUEUED, "cancel"): (Go(CANCELLED),),
        (RUNNING, "heartbeat"): (Go(RUNNING),),
        (RUNNING, "complete"): (Go(DONE),),
        (RUNNING, "fail"): (Go(QUEUED, RETRY), Go(DEAD, RETRYABLE), Go(FAILED)),
        (RUNNING, "release"): (Go(QUEUED),),  # the attempt does not count
        (RUNNING, "expire"): (Go(QUEUED, ATTEMPTS_LEFT), Go(DEAD)),
        (RUNNING, "cancel"): (Go(CANCELLED),),
        (DONE, "complete"): Stay("a repeated complete: the first answer, nothing stored again"),
        (DONE, "cancel"): Refuse(NotAllowed, "the job has already ended (done)"),
        (FAILED, "cancel"): Refuse(NotAllowed, "the job has already ended (failed)"),
        (DEAD, "cancel"): Refuse(NotAllowed, "the job has already ended (dead)"),
        (CANCELLED, "heartbeat"): Stay("cancelled: the worker hears it and stops"),
        (CANCELLED, "complete"): Refuse(NotAllowed,
                                        "the job is cancelled: its result is not stored"),
        (CANCELLED, "fail"): Stay("cancelled: a failure changes nothing"),
        (CANCELLED, "release"): Stay("cancelled: a hand-back changes nothing"),
        (CANCELLED, "cancel"): Stay("cancelled already"),
    })
    return table


# Every (state, event) pair: the moves allowed (the first whose guard holds), or Stay, or Refuse.
# Nothing leaves an ended state except to answer a repeat.
TRANSITIONS: dict[tuple[State, Event], Rule] = _rules()


def decide(job_id: int, state: State, ev: Event, facts: Facts = Facts()) -> JobStatus | None:
    """The table's answer for ``ev`` on a job in ``state``: the state to move to, or None to
    answer without a change; raises the table's refusal (NotAllowed, LeaseLost). A worker's
    event (LEASED) without the job's current lease is LeaseLost in every state."""
    if ev in LEASED and not facts.lease_held:
        raise LeaseLost(job_id, "not the current lease (stale or wrong lease_token)",
                        state=state, event=ev)
    rule = TRANSITIONS[state, ev]
    if isinstance(rule, Refuse):
        raise rule.error(job_id, rule.reason, state=state, event=ev)
    if isinstance(rule, Stay):
        return None
    return next(go.to for go in rule if go.when is None or go.when.holds(facts))


# ---- applying them ------------------------------------------------------------------------------

def _log(name: str, job: Job, level: int = logging.INFO, **pairs: Any) -> None:
    """One line per transition (``job_<event>``), with the state the job is left in."""
    log_event(log, f"job_{name}", level, job=job.id, skill=job.skill, status=job.status,
              **pairs)


def _first_line(error: str | None, limit: int = 200) -> str | None:
    return None if error is None else error.partition("\n")[0][:limit]


def _step(job: Job, ev: Event, now: dt.datetime, facts: Facts = Facts()) -> bool:
    """Apply the table's answer to ``job``: True if it moved (status and times set), False if
    nothing changes; raises its refusal."""
    to = decide(job.id, job.status, ev, facts)
    if to is None:
        return False
    job.status = to
    job.updated_at = now
    if to in ENDED:
        job.finished_at = now
    return True


def token_hash(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


@dataclass(frozen=True)
class Claimed:
    job: JobOut
    token: str


LIST_CURVE_POINTS = 100


def thinned(progress: dict[str, Any] | None, points: int = LIST_CURVE_POINTS
            ) -> dict[str, Any] | None:
    """``progress`` with its learning curve thinned to at most ``points`` evenly spaced points
    (the last one kept): a page of 500 jobs with 10,000-rollout curves would be 250 MB."""
    if not progress or len(progress.get("curve", ())) <= points:
        return progress
    curve = progress["curve"]
    step = len(curve) / points
    keep = sorted({min(len(curve) - 1, int(i * step)) for i in range(points)} | {len(curve) - 1})
    return {**progress, "curve": [curve[i] for i in keep]}


def job_out(job: Job) -> JobOut:
    return JobOut.model_validate(job, from_attributes=True)


# ---- the user's side ----------------------------------------------------------------------------

def _start(session: Session, skill: Skill, body: JobCreate) -> JobInit:
    """The job's starting policy, resolved and checked at submit: ``auto`` is the model when
    the skill has primitives (or a method or alias asks for a prediction), else the
    demonstration; a start that needs primitives on a skill without any, or an unknown alias,
    is a 422 with the fix (it would fail at claim otherwise, after a wait)."""
    version = get_version(session, skill, skill.current_version)
    has_model = version is not None and version.n_primitives > 0
    init = body.init
    if init == "auto":
        wants_prediction = body.method != "model" or body.alias is not None
        init = "model" if has_model or wants_prediction else "demonstration"
    if init in ("model", "nearest") and not has_model:
        raise Invalid(("body", "init"), f"skill '{skill.name}' has no primitives yet, so there "
                      f"is no {'model' if init == 'model' else 'stored primitive'} to start "
                      "from: POST /primitives first, or use init 'demonstration' (or 'auto', "
                      "which picks it)", init)
    if body.alias is not None and session.scalar(select(ModelAlias.id).where(
            ModelAlias.skill_id == skill.id, ModelAlias.name == body.alias)) is None:
        raise Invalid(("body", "alias"), f"skill '{skill.name}' has no alias '{body.alias}': "
                      f"PUT /skills/{skill.name}/aliases/{body.alias} first", body.alias)
    return init


def submit(session: Session, specs: SpecCache, body: JobCreate, idempotency_key: str | None, *,
           max_attempts: int, now: dt.datetime) -> Keyed:
    """Queue a job; commit. The task is checked against the skill here, so a job that cannot
    be stored later is never queued."""
    skill = get_skill(session, body.skill)
    stored, digest = replay(session, idempotency_key, "POST /jobs",
                            {**body.model_dump(mode="json"), "skill": skill.name})
    if stored is not None:
        return Keyed(stored, replayed=True)
    spec = specs.of(skill)
    vector = spec.parse_task(body.task, ("body", "task"))
    init = _start(session, skill, body)
    job = queue(session, skill.id, spec.task_dict(vector), init=init, method=body.method,
                alias=body.alias, seed=body.seed, max_rollouts=body.max_rollouts,
                max_attempts=max_attempts, now=now)
    answer = job_out(job).model_dump(mode="json")
    remember_key(session, idempotency_key, "POST /jobs", digest, 202, answer)
    session.commit()
    _log("submit", job, init=job.init, method=job.method, seed=job.seed)
    return Keyed(answer, replayed=False)


def queue(session: Session, skill_id: int, task: dict[str, Any], *, init: str, method: str,
          seed: int, max_rollouts: int, max_attempts: int, now: dt.datetime,
          kind: JobKind = "learn", params: dict[str, Any] | None = None,
          alias: str | None = None) -> Job:
    """A new queued job (checked by the caller), added and flushed; not committed. Also the
    campaigns' way in (gpdmp.service.campaign_loop)."""
    job = Job(skill_id=skill_id, task=task, kind=kind, params=params, init=init, method=method,
              alias=alias, seed=seed, max_rollouts=max_rollouts, status=None, attempts=0,
              max_attempts=max_attempts, created_at=now)
    _step(job, "submit", now)
    session.add(job)
    session.flush()
    return job


def read(session: Session, job_id: int) -> JobOut:
    return job_out(row_by_id(session, Job, job_id, JobNotFound(job_id)))


def list_jobs(session: Session, skill: str | None, status: JobStatus | None, where: Page
              ) -> JobPage:
    """Jobs in id order, one keyset page; each learning curve thinned (`thinned`)."""
    query = select(Job)
    if skill:
        query = query.where(Job.skill_id == get_skill(session, skill).id)
    if status:
        query = query.where(Job.status == status)
    rows, next_after = keyset(session, query, Job.id, where)
    return JobPage(items=[job_out(j).model_copy(update={"progress": thinned(j.progress)})
                          for j in rows], next_after=next_after)


def cancel(session: Session, job_id: int, *, now: dt.datetime, ended: Ended = None) -> JobOut:
    """Cancel a queued or running job; commit. Its worker hears of it on its next heartbeat,
    and its complete is refused. Cancelling a cancelled job changes nothing."""
    job = _locked(session, job_id)
    if not _step(job, "cancel", now):
        answer = job_out(job)
        session.rollback()
        return answer
    job.error = "cancelled"
    answer = job_out(job)
    if ended is not None:
        ended(session, job, now)
    session.commit()
    _log("cancel", job, worker=job.worker)
    return answer


def cancel_in(job: Job, now: dt.datetime, why: str) -> bool:
    """Cancel a queued or running job in the caller's transaction (locked by the caller; not
    committed), e.g. when its campaign ends. -> whether it was cancelled (False: ended)."""
    if job.status in ENDED:
        return False
    _step(job, "cancel", now)
    job.error = why
    _log("cancel", job, worker=job.worker, why=why)
    return True


# ---- the worker's side --------------------------------------------------------------------------

def reap(session: Session, *, now: dt.datetime) -> int:
    """Expire every lease past its expiry; commit. -> how many (the service's reaper task)."""
    count = expire(session, now)
    session.commit()
    return count


def expire(session: Session, now: dt.datetime, job_id: int | None = None) -> int:
    """Requeue (or bury, when its attempts are used up) every running job whose lease expired;
    flush, do not commit. -> how many. Called inside claims, heartbeats and the reaper."""
    query = select(Job).where(Job.status == RUNNING, Job.lease_expires_at < now)
    if job_id is not None:
        query = query.where(Job.id == job_id)
    count = 0
    for job in session.scalars(query.order_by(Job.id).with_for_update(skip_locked=True, of=Job)):
        _end_attempt(job, "expire", EXPIRED_ERROR, retryable=True, now=now)
        # Logged at the flush: every caller commits right after it.
        _log("expire", job, logging.WARNING, worker=job.worker, attempts=job.attempts,
             max_attempts=job.max_attempts)
        count += 1
    session.flush()
    return count


def _end_attempt(job: Job, ev: Event, error: str, *, retryable: bool,
                 now: dt.datetime) -> None:
    # The lease, where the event needs it, was checked by the caller's `decide`.
    _step(job, ev, now, Facts(retryable=retryable,
                              attempts_left=job.attempts < job.max_attempts))
    job.error = error
    job.lease_token_hash = None
    job.lease_expires_at = None


def claim(session: Session, worker: str, skills: list[str] | None, *, lease_seconds: float,
          now: dt.datetime, kinds: list[JobKind] | None = None) -> Claimed | None:
    """Hand the oldest queued job (of ``skills``, if given; of ``kinds``, default learn only:
    a worker from before validation jobs runs none) to ``worker``; commit.
    None when nothing is queued. Invalid for a filter naming a skill that does not exist (a
    typo would idle forever)."""
    for i, name in enumerate(skills or ()):
        if session.scalar(select(Skill.id).where(Skill.name == name)) is None:
            raise Invalid(("body", "skills", i), f"unknown skill '{name}'", name)
    expire(session, now)
    query = select(Job).where(Job.status == QUEUED, Job.kind.in_(kinds or ["learn"]))
    if skills:
        query = query.join(Skill, Skill.id == Job.skill_id).where(Skill.name.in_(skills))
    job = session.scalar(query.order_by(Job.id).limit(1).with_for_update(skip_locked=True,
                                                                          of=Job))
    if job is None:
        session.commit()  # the expiries above
        return None
    token = secrets.token_urlsafe(32)
    _step(job, "claim", now)
    job.attempts += 1
    job.worker = worker
    job.lease_token_hash = token_hash(token)
    job.lease_expires_at = now + dt.timedelta(seconds=lease_seconds)
    job.error = None
    # A new attempt learns from scratch; what the last one rolled out still counts (a robot ran
    # it), up to its last report: rollouts after its last heartbeat are not known here.
    earlier = job.progress or {}
    job.earlier_rollouts = (job.earlier_rollouts or 0) + int(earlier.get("rollouts") or 0)
    job.earlier_check_rollouts = ((job.earlier_check_rollouts or 0)
                                  + int(earlier.get("check_rollouts") or 0))
    job.progress = None
    job.start_version = None
    answer = job_out(job)
    session.commit()
    _log("claim", job, worker=worker, attempts=job.attempts, max_attempts=job.max_attempts)
    return Claimed(answer, token)


def _locked(session: Session, job_id: int) -> Job:
    return row_by_id(session, Job, job_id, JobNotFound(job_id), lock=True)


def _leased(session: Session, job_id: int, token: str, now: dt.datetime) -> tuple[Job, Facts]:
    """The job, locked, and whether ``token`` is its current lease (for `decide`). A lease past
    its expiry is expired here first (committed), so the outcome never depends on the reaper's
    timing: the caller's event is then LeaseLost."""
    job = _locked(session, job_id)
    if expire(session, now, job_id):
        session.commit()
        raise LeaseLost(job_id, "the lease expired; the job was "
                        f"{'queued again' if job.status == QUEUED else job.status}")
    held = job.lease_token_hash is not None and secrets.compare_digest(
        job.lease_token_hash, token_hash(token))
    return job, Facts(lease_held=held)


def _progress(progress: JobProgress | None) -> dict[str, Any] | None:
    if progress is None:
        return None
    out = progress.model_dump(mode="json", by_alias=True)
    # "skipped" only where the worker reported it (a worker before the safety gate does not).
    if out["skipped"] is None:
        del out["skipped"]
    for point in out["curve"]:
        if point["skipped"] is None:
            del point["skipped"]
    return out


def heartbeat(session: Session, job_id: int, body: JobHeartbeat, *, lease_seconds: float,
              now: dt.datetime) -> HeartbeatAnswer:
    """Extend the lease and record progress; commit. A cancelled job answers ``cancelled``
    (the worker stops)."""
    job, facts = _leased(session, job_id, body.lease_token, now)
    if not _step(job, "heartbeat", now, facts):  # cancelled
        session.rollback()
        return HeartbeatAnswer(cancelled=True, lease_expires_at=None)
    job.lease_expires_at = now + dt.timedelta(seconds=lease_seconds)
    if body.progress is not None:
        job.progress = _progress(body.progress)
    if body.start_version is not None:
        job.start_version = body.start_version
    answer = HeartbeatAnswer(cancelled=False, lease_expires_at=job.lease_expires_at)
    session.commit()
    if log.isEnabledFor(logging.DEBUG):  # a line per heartbeat only when asked for
        rollouts = (job.progress or {}).get("rollouts")
        _log("heartbeat", job, logging.DEBUG, rollouts=rollouts)
    return answer


def complete(session: Session, specs: SpecCache, stacks: StackCache, job_id: int,
             body: JobComplete, *, now: dt.datetime, ended: Ended = None) -> JobDone:
    """Store the learned primitive with ``job_id``, refit, mark the job done: one transaction.

    Repeated with the same lease (a retry after a lost answer) it returns the first answer and
    stores nothing. A cancelled job's late complete is refused and stores nothing.
    """
    started = time.perf_counter()
    job, facts = _leased(session, job_id, body.lease_token, now)
    if decide(job.id, job.status, "complete", facts) is None:  # done: a repeat
        answer = _done_answer(session, job)
        session.rollback()
        return answer
    if job.kind != "learn":
        raise NotAllowed(job.id, "a validation job completes by posting its evaluation "
                         "(POST /model/validity with job_id)", state=job.status,
                         event="complete")
    skill = skill_by_id(session, job.skill_id, lock=True)
    added = add_primitive(session, stacks, specs.of(skill), skill, job.task, body.weights,
                          source="learned", reward=body.reward,
                          rollouts=body.progress.rollouts, job_id=job.id)
    _step(job, "complete", now, facts)
    job.progress = _progress(body.progress)
    job.primitive_id = added.primitive.id
    job.version = added.version.version
    job.lease_expires_at = None  # the lease hash stays: it identifies a repeated complete
    job.error = None
    session.flush()
    done = _done(job, added.primitive, added.version)
    if ended is not None:
        ended(session, job, now)
    session.commit()
    added.committed(stacks, started, source="learned", job=job.id)
    _log("complete", job, worker=job.worker, primitive=added.primitive.id,
         version=added.version.version, rollouts=body.progress.rollouts, reward=body.reward)
    return done


def _done_answer(session: Session, job: Job) -> JobDone:
    """The answer of a done job's complete, from what it stored."""
    if job.primitive_id is None or job.version is None:  # set with its status in `complete`
        raise NotAllowed(job.id, "the job is done but its primitive is missing",
                         state=job.status, event="complete")
    primitive = row_by_id(session, Primitive, job.primitive_id,
                          NotFound(f"primitive {job.primitive_id}"))
    return _done(job, primitive, version_row(session, skill_by_id(session, job.skill_id),
                                             job.version))


def _done(job: Job, primitive: Primitive, version: ModelVersion) -> JobDone:
    return JobDone(job=job_out(job),
                   primitive=PrimitiveOut.model_validate(primitive, from_attributes=True),
                   model_version=ModelVersionSummary.model_validate(version,
                                                                    from_attributes=True))


def fail(session: Session, job_id: int, body: JobFail, *, now: dt.datetime,
         ended: Ended = None) -> JobOut:
    """Record a failure of the current attempt; commit. Retryable: queued again (or dead when
    its attempts are used up); not retryable: failed; ``release``: queued again and the attempt
    not counted. On a cancelled job it changes nothing."""
    job, facts = _leased(session, job_id, body.lease_token, now)
    ev: Event = "release" if body.release else "fail"
    if decide(job.id, job.status, ev, facts) is None:  # cancelled
        answer = job_out(job)
        session.rollback()
        return answer
    if body.progress is not None:
        job.progress = _progress(body.progress)
    if body.release:
        job.attempts -= 1
    _end_attempt(job, ev, body.error, retryable=body.retryable, now=now)
    answer = job_out(job)
    if ended is not None and job.status in ENDED:
        ended(session, job, now)
    session.commit()
    _log(ev, job, logging.INFO if body.release else logging.WARNING, worker=job.worker,
         retryable=body.retryable, attempts=job.attempts, max_attempts=job.max_attempts,
         error=_first_line(body.error))
    return answer


def complete_validation(session: Session, job_id: int, lease_token: str,
                        store: Callable[[Job], Any], *, now: dt.datetime,
                        ended: Ended = None) -> Any:
    """End a validation job with its evaluation: ``store(job)`` adds the evaluation (flushed,
    not committed), the job is done, ``ended`` plans: one transaction; commit. -> what
    ``store`` returned. Invalid for a learn job (it completes with its primitive)."""
    job, facts = _leased(session, job_id, lease_token, now)
    if job.kind != "validate":
        raise Invalid(("body", "job_id"), "not a validation job: a learn job completes with "
                      "its primitive (POST /jobs/{id}/complete)", job_id)
    if decide(job.id, job.status, "complete", facts) is None:  # done: a repeat
        raise NotAllowed(job.id, "the validation has been stored already", state=job.status,
                         event="complete")
    answer = store(job)
    _step(job, "complete", now, facts)
    job.version = int((job.params or {})["version"])
    job.lease_expires_at = None
    job.error = None
    session.flush()
    if ended is not None:
        ended(session, job, now)
    session.commit()
    _log("complete", job, worker=job.worker, version=job.version)
    return answer
