"""The learning-job queue: every state change of a job as one function over a write session.

A job is submitted ``queued``; a worker claims it (``running``, with a lease: a random token
and an expiry); while it learns it heartbeats (extending the lease, reporting progress, hearing
of a cancellation); it completes (the primitive is stored, the model refitted and the job
``done``, all in the caller's single transaction) or fails. A retryable failure or an expired
lease queues the job again until it has been claimed ``max_attempts`` times, then it is
``dead``; a failure that is not retryable makes it ``failed``; a cancellation ends it
``cancelled`` wherever it is. Every transition is listed in ``TRANSITIONS``; ``_move`` refuses
any other.

Fencing: the service keeps only the SHA-256 of a lease token. A claim, an expiry and a
failure replace or clear it, so a worker holding an old lease is refused (409) and changes
nothing; the holder of the current lease may repeat a complete (network retry) and gets the
same answer without a second primitive.

Claiming: PostgreSQL locks the chosen row with ``FOR UPDATE SKIP LOCKED`` (concurrent claimers
take different jobs without waiting for each other); SQLite's write transaction begins
IMMEDIATE (gpdmp.service.db), which serialises claimers on the database lock.

Each function takes ``now`` so that tests can drive the clock; the routes pass the wall clock.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import logging
import secrets
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from gpdmp.constants import ENDED_STATUSES, JOB_STATUSES
from gpdmp.logfmt import event
from gpdmp.service.errors import conflict, invalid, not_found
from gpdmp.service.repository import (
    add_primitive,
    get_skill,
    get_version,
    primitive_out,
    remember_key,
    replay,
    skill_by_id,
    spec_of,
    version_summary,
)
from gpdmp.service.schemas import (
    HeartbeatAnswer,
    JobComplete,
    JobCreate,
    JobDone,
    JobFail,
    JobHeartbeat,
    JobOut,
    JobProgress,
)
from gpdmp.service.tables import Job, Primitive, Skill

if TYPE_CHECKING:
    from gpdmp.service.caches import Caches

log = logging.getLogger(__name__)

QUEUED, RUNNING, DONE, FAILED, DEAD, CANCELLED = JOB_STATUSES
ENDED = frozenset(ENDED_STATUSES)
# (from, to) -> the events that may make that move. Nothing leaves an ended state.
TRANSITIONS: dict[tuple[str | None, str], frozenset[str]] = {
    (None, QUEUED): frozenset({"submit"}),
    (QUEUED, RUNNING): frozenset({"claim"}),
    (RUNNING, RUNNING): frozenset({"heartbeat"}),
    (RUNNING, DONE): frozenset({"complete"}),
    (RUNNING, QUEUED): frozenset({"fail", "release", "expire"}),
    (RUNNING, FAILED): frozenset({"fail"}),
    (RUNNING, DEAD): frozenset({"fail", "expire"}),
    (QUEUED, CANCELLED): frozenset({"cancel"}),
    (RUNNING, CANCELLED): frozenset({"cancel"}),
}
EXPIRED_ERROR = "lease expired: the worker stopped heartbeating"


def _log(name: str, job: Job, skill: str, level: int = logging.INFO, **pairs: Any) -> None:
    """One line per transition (``job_<event>``), with the state the job is left in."""
    event(log, f"job_{name}", level, job=job.id, skill=skill, status=job.status, **pairs)


def _first_line(error: str | None, limit: int = 200) -> str | None:
    return None if error is None else error.partition("\n")[0][:limit]


def _move(job: Job, to: str, event: str, now: dt.datetime) -> None:
    if event not in TRANSITIONS.get((job.status, to), ()):
        raise AssertionError(f"job {job.id}: {event} may not move {job.status} -> {to}")
    job.status = to
    job.updated_at = now
    if to in ENDED:
        job.finished_at = now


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


def job_out(job: Job, skill_name: str, *, full_curve: bool = True) -> JobOut:
    return JobOut(
        id=job.id, skill=skill_name, task=job.task, init=job.init, method=job.method,
        seed=job.seed, max_rollouts=job.max_rollouts, status=job.status, attempts=job.attempts,
        max_attempts=job.max_attempts, worker=job.worker, lease_expires_at=job.lease_expires_at,
        progress=job.progress if full_curve else thinned(job.progress),
        start_version=job.start_version, primitive_id=job.primitive_id,
        version=job.version, error=job.error, created_at=job.created_at,
        updated_at=job.updated_at, finished_at=job.finished_at,
    )


def skill_name(session: Session, job: Job) -> str:
    return session.execute(select(Skill.name).where(Skill.id == job.skill_id)).scalar_one()



# ---- the user's side ----------------------------------------------------------------------------

def submit(session: Session, caches: Caches, body: JobCreate, idempotency_key: str | None, *,
           max_attempts: int, now: dt.datetime) -> tuple[dict[str, Any], bool]:
    """Queue a job; commit. -> (answer, replayed). The task is checked against the skill here,
    so a job that cannot be stored later is never queued."""
    skill = get_skill(session, body.skill)
    stored, digest = replay(session, idempotency_key, "POST /jobs",
                            {**body.model_dump(mode="json"), "skill": skill.name})
    if stored is not None:
        return stored, True
    spec = spec_of(caches, skill)
    vector = spec.parse_task(body.task, ("body", "task"))
    job = Job(skill_id=skill.id, task=spec.task_dict(vector), init=body.init, method=body.method,
              seed=body.seed, max_rollouts=body.max_rollouts, status=None, attempts=0,
              max_attempts=max_attempts, created_at=now)
    _move(job, QUEUED, "submit", now)
    session.add(job)
    session.flush()
    answer = job_out(job, skill.name).model_dump(mode="json")
    remember_key(session, idempotency_key, "POST /jobs", digest, 202, answer)
    session.commit()
    _log("submit", job, skill.name, init=job.init, method=job.method, seed=job.seed)
    return answer, False


def cancel(session: Session, job_id: int, *, now: dt.datetime) -> JobOut:
    """Cancel a queued or running job; commit. Its worker hears of it on its next heartbeat,
    and its complete is refused. Cancelling a cancelled job changes nothing; an ended one 409."""
    job = _locked(session, job_id)
    if job.status == CANCELLED:
        answer = job_out(job, skill_name(session, job))
        session.rollback()
        return answer
    if job.status in ENDED:
        raise conflict(f"job {job_id} has already ended ({job.status})")
    _move(job, CANCELLED, "cancel", now)
    job.error = "cancelled"
    answer = job_out(job, skill_name(session, job))
    session.commit()
    _log("cancel", job, answer.skill, worker=job.worker)
    return answer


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
    for job in session.scalars(query.order_by(Job.id).with_for_update(skip_locked=True)):
        _end_attempt(job, "expire", EXPIRED_ERROR, retryable=True, now=now)
        # Logged at the flush: every caller commits right after it.
        _log("expire", job, skill_name(session, job), logging.WARNING, worker=job.worker,
             attempts=job.attempts, max_attempts=job.max_attempts)
        count += 1
    session.flush()
    return count


def _end_attempt(job: Job, event: str, error: str, *, retryable: bool,
                 now: dt.datetime) -> None:
    job.error = error
    job.lease_token_hash = None
    job.lease_expires_at = None
    if not retryable:
        _move(job, FAILED, event, now)
    elif job.attempts >= job.max_attempts:
        _move(job, DEAD, event, now)
    else:
        _move(job, QUEUED, event, now)


def claim(session: Session, worker: str, skills: list[str] | None, *, lease_seconds: float,
          now: dt.datetime) -> Claimed | None:
    """Hand the oldest queued job (of ``skills``, if given) to ``worker``; commit.
    None when nothing is queued."""
    expire(session, now)
    query = select(Job).where(Job.status == QUEUED)
    if skills:
        query = query.join(Skill, Skill.id == Job.skill_id).where(Skill.name.in_(skills))
    job = session.scalar(query.order_by(Job.id).limit(1).with_for_update(skip_locked=True,
                                                                          of=Job))
    if job is None:
        session.commit()  # the expiries above
        return None
    token = secrets.token_urlsafe(32)
    _move(job, RUNNING, "claim", now)
    job.attempts += 1
    job.worker = worker
    job.lease_token_hash = token_hash(token)
    job.lease_expires_at = now + dt.timedelta(seconds=lease_seconds)
    job.error = None
    job.progress = None  # a new attempt learns from scratch
    job.start_version = None
    answer = job_out(job, skill_name(session, job))
    session.commit()
    _log("claim", job, answer.skill, worker=worker, attempts=job.attempts,
         max_attempts=job.max_attempts)
    return Claimed(answer, token)


def _locked(session: Session, job_id: int) -> Job:
    job = session.scalar(select(Job).where(Job.id == job_id).with_for_update())
    if job is None:
        raise not_found(f"job {job_id}")
    return job


def _leased(session: Session, job_id: int, token: str, now: dt.datetime) -> Job:
    """The job, if ``token`` is its current lease (409 otherwise, nothing changed). A lease
    past its expiry is expired here first, so the outcome never depends on the reaper's
    timing."""
    job = _locked(session, job_id)
    if expire(session, now, job_id):
        session.commit()
        raise conflict(f"job {job_id}: the lease expired; the job was "
                       f"{'queued again' if job.status == QUEUED else job.status}")
    if job.lease_token_hash is None or not secrets.compare_digest(
            job.lease_token_hash, token_hash(token)):
        raise conflict(f"job {job_id}: not the current lease (stale or wrong lease_token)")
    return job


def _progress(progress: JobProgress | None) -> dict[str, Any] | None:
    return None if progress is None else progress.model_dump(mode="json", by_alias=True)


def heartbeat(session: Session, job_id: int, body: JobHeartbeat, *, lease_seconds: float,
              now: dt.datetime) -> HeartbeatAnswer:
    """Extend the lease and record progress; commit. A cancelled job answers ``cancelled``
    (the worker stops); any other ended job or a wrong lease is a 409."""
    job = _leased(session, job_id, body.lease_token, now)
    if job.status == CANCELLED:
        session.rollback()
        return HeartbeatAnswer(cancelled=True, lease_expires_at=None)
    if job.status != RUNNING:
        raise conflict(f"job {job_id} has ended ({job.status})")
    _move(job, RUNNING, "heartbeat", now)
    job.lease_expires_at = now + dt.timedelta(seconds=lease_seconds)
    if body.progress is not None:
        job.progress = _progress(body.progress)
    if body.start_version is not None:
        job.start_version = body.start_version
    answer = HeartbeatAnswer(cancelled=False, lease_expires_at=job.lease_expires_at)
    session.commit()
    if log.isEnabledFor(logging.DEBUG):  # a line per heartbeat only when asked for
        rollouts = (job.progress or {}).get("rollouts")
        _log("heartbeat", job, skill_name(session, job), logging.DEBUG, rollouts=rollouts)
    return answer


def complete(session: Session, caches: Caches, job_id: int, body: JobComplete, *,
             now: dt.datetime) -> dict[str, Any]:
    """Store the learned primitive with ``job_id``, refit, mark the job done: one transaction.

    Repeated with the same lease (a retry after a lost answer) it returns the first answer and
    stores nothing. A cancelled job's late complete is refused (409) and stores nothing.
    """
    started = time.perf_counter()
    job = _leased(session, job_id, body.lease_token, now)
    if job.status == DONE:
        answer = _done_answer(session, job)
        session.rollback()
        return answer
    if job.status != RUNNING:
        raise conflict(f"job {job_id} is {job.status}: its result is not stored")
    skill = skill_by_id(session, job.skill_id, lock=True)
    progress = _progress(body.progress)
    added = add_primitive(session, caches, skill, job.task, body.weights, source="learned",
                          reward=body.reward, rollouts=body.progress.rollouts, job_id=job.id)
    _move(job, DONE, "complete", now)
    job.progress = progress
    job.primitive_id = added.primitive.id
    job.version = added.version.version
    job.lease_expires_at = None  # the lease hash stays: it identifies a repeated complete
    job.error = None
    session.flush()
    done = JobDone(job=job_out(job, skill.name),
                   primitive=primitive_out(added.primitive, skill.name),
                   model_version=version_summary(added.version, skill.name))
    session.commit()
    added.committed(caches, skill.name, started, source="learned", job=job.id)
    _log("complete", job, skill.name, worker=job.worker, primitive=added.primitive.id,
         version=added.version.version, rollouts=body.progress.rollouts, reward=body.reward)
    return done.model_dump(mode="json")


def _done_answer(session: Session, job: Job) -> dict[str, Any]:
    skill = skill_by_id(session, job.skill_id)
    # A done job has both (set with its status in `complete`).
    assert job.primitive_id is not None and job.version is not None
    primitive = session.get_one(Primitive, job.primitive_id)
    version = get_version(session, skill, job.version)
    assert version is not None  # version >= 1: the job added a primitive
    return JobDone(job=job_out(job, skill.name), primitive=primitive_out(primitive, skill.name),
                   model_version=version_summary(version, skill.name)).model_dump(mode="json")


def fail(session: Session, job_id: int, body: JobFail, *, now: dt.datetime) -> JobOut:
    """Record a failure of the current attempt; commit. Retryable: queued again (or dead when
    its attempts are used up); not retryable: failed; ``release``: queued again and the attempt
    not counted. On a cancelled job it changes nothing."""
    job = _leased(session, job_id, body.lease_token, now)
    if job.status == CANCELLED:
        answer = job_out(job, skill_name(session, job))
        session.rollback()
        return answer
    if job.status != RUNNING:
        raise conflict(f"job {job_id} has ended ({job.status})")
    if body.progress is not None:
        job.progress = _progress(body.progress)
    if body.release:
        job.attempts -= 1
        _end_attempt(job, "release", body.error, retryable=True, now=now)
    else:
        _end_attempt(job, "fail", body.error, retryable=body.retryable, now=now)
    answer = job_out(job, skill_name(session, job))
    session.commit()
    _log("release" if body.release else "fail", job, answer.skill,
         logging.INFO if body.release else logging.WARNING, worker=job.worker,
         retryable=body.retryable, attempts=job.attempts, max_attempts=job.max_attempts,
         error=_first_line(body.error))
    return answer


def check_skills(session: Session, names: list[str] | None) -> None:
    """422 for a claim filter naming a skill that does not exist (a typo would idle forever)."""
    for i, name in enumerate(names or ()):
        if session.scalar(select(Skill.id).where(Skill.name == name)) is None:
            raise invalid(("body", "skills", i), f"unknown skill '{name}'", name)
