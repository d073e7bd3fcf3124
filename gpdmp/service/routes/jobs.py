"""Learning jobs: the user's side (submit, list, read, cancel) and the worker's side (claim,
heartbeat, complete, fail). The state machine lives in service.jobs; these routes only parse,
pick the clock and the settings, and answer."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Header, Query, Request, Response
from fastapi.responses import JSONResponse
from sqlalchemy import select

from gpdmp.service import jobs
from gpdmp.service.caches import AppCaches
from gpdmp.service.db import ReadSession, WriteTransaction
from gpdmp.service.errors import not_found
from gpdmp.service.repository import get_skill
from gpdmp.service.routes import INVALID, WITH_BODY, created, error, location
from gpdmp.service.schemas import (
    HeartbeatAnswer,
    JobClaim,
    JobComplete,
    JobCreate,
    JobDone,
    JobFail,
    JobHeartbeat,
    JobOut,
    JobPage,
    JobStatus,
    Lease,
)
from gpdmp.service.tables import Job, Skill, utcnow
from gpdmp.service.types import DbInt, RowId, SkillName, exists_in_db_range, safe_text

router = APIRouter(prefix="/jobs", tags=["jobs"])
_CONFLICT = error(409, "not the current lease, or the job has ended")
_UNKNOWN = error(404, "unknown job")


def _settings(request: Request):
    return request.app.state.settings


def _known(job_id: int) -> int:
    """404 at once for an id no row can have (outside the database's INTEGER bounds)."""
    if not exists_in_db_range(job_id):
        raise not_found(f"job {job_id}")
    return job_id


@router.post("", status_code=202, response_model=JobOut, operation_id="submit_job",
             responses={**WITH_BODY, **error(404, "unknown skill"), 202: location("queued")})
def submit_job(
    body: JobCreate,
    request: Request,
    write: WriteTransaction,
    caches: AppCaches,
    idempotency_key: Annotated[Annotated[str, safe_text(200)] | None, Header()] = None,
) -> JSONResponse:
    """Queue a learning job. A repeat with the same ``Idempotency-Key`` returns the first job
    and queues nothing new; the same key with a different body is refused (422)."""
    max_attempts = _settings(request).job_max_attempts
    answer, replayed = write(lambda session: jobs.submit(
        session, caches, body, idempotency_key, max_attempts=max_attempts, now=utcnow()))
    return created(202, answer, f"/jobs/{answer['id']}", replayed)


@router.get("", response_model=JobPage, operation_id="list_jobs",
            responses={**INVALID, **error(404, "unknown skill")})
def list_jobs(
    session: ReadSession,
    status: JobStatus | None = None,
    skill: SkillName | None = None,
    after: Annotated[DbInt | None, Query(description="keyset cursor: next_after")] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
) -> JobPage:
    """Jobs in id order (oldest first), one page at a time. Each job's learning curve is
    thinned to at most 100 points here; ``GET /jobs/{id}`` has it in full."""
    query = select(Job, Skill.name).join(Skill, Skill.id == Job.skill_id)
    if skill:
        query = query.where(Job.skill_id == get_skill(session, skill).id)
    if status:
        query = query.where(Job.status == status)
    if after is not None:
        query = query.where(Job.id > after)
    rows = session.execute(query.order_by(Job.id).limit(limit + 1)).all()
    items = [jobs.job_out(job, name, full_curve=False) for job, name in rows[:limit]]
    return JobPage(items=items, next_after=items[-1].id if len(rows) > limit else None)


@router.get("/{job_id}", response_model=JobOut, operation_id="get_job",
            responses={**INVALID, **_UNKNOWN})
def read_job(job_id: RowId, session: ReadSession) -> JobOut:
    job = session.get(Job, _known(job_id))
    if job is None:
        raise not_found(f"job {job_id}")
    return jobs.job_out(job, jobs.skill_name(session, job))


@router.post("/{job_id}/cancel", response_model=JobOut, operation_id="cancel_job",
             responses={**INVALID, **_UNKNOWN, **error(409, "the job has already ended")})
def cancel_job(job_id: RowId, write: WriteTransaction) -> JobOut:
    """Cancel a queued or running job; its worker stops at its next heartbeat."""
    _known(job_id)
    return write(lambda session: jobs.cancel(session, job_id, now=utcnow()))


@router.post("/claim", response_model=Lease, operation_id="claim_job",
             responses={**WITH_BODY, 200: {"description": "the claimed job and its lease"},
                        204: {"description": "no job is queued"}})
def claim_job(body: JobClaim, request: Request, write: WriteTransaction) -> Response:
    """Claim the oldest queued job: 200 with the job and a lease, 204 when nothing is queued."""
    lease_seconds = _settings(request).job_lease_seconds

    def transaction(session):
        jobs.check_skills(session, body.skills)
        claimed = jobs.claim(session, body.worker, body.skills, lease_seconds=lease_seconds,
                             now=utcnow())
        if claimed is None:
            return None
        return Lease(job=claimed.job, lease_token=claimed.token,
                     lease_expires_at=claimed.job.lease_expires_at, lease_seconds=lease_seconds)

    lease = write(transaction)
    if lease is None:
        return Response(status_code=204)
    return Response(content=lease.model_dump_json(), media_type="application/json")


@router.post("/{job_id}/heartbeat", response_model=HeartbeatAnswer, operation_id="heartbeat_job",
             responses={**WITH_BODY, **_UNKNOWN, **_CONFLICT})
def heartbeat_job(job_id: RowId, body: JobHeartbeat, request: Request,
                  write: WriteTransaction) -> HeartbeatAnswer:
    """Extend the lease and report progress; ``cancelled: true`` tells the worker to stop."""
    lease_seconds = _settings(request).job_lease_seconds
    _known(job_id)
    return write(lambda session: jobs.heartbeat(session, job_id, body,
                                                lease_seconds=lease_seconds, now=utcnow()))


@router.post("/{job_id}/complete", response_model=JobDone, operation_id="complete_job",
             responses={**WITH_BODY, **_UNKNOWN, **_CONFLICT})
def complete_job(job_id: RowId, body: JobComplete, write: WriteTransaction,
                 caches: AppCaches) -> JSONResponse:
    """Store the learned primitive (with ``job_id``), refit, and mark the job done, atomically.
    A repeat with the same lease returns the same primitive and stores nothing."""
    _known(job_id)
    return JSONResponse(write(lambda session: jobs.complete(session, caches, job_id, body,
                                                            now=utcnow())))


@router.post("/{job_id}/fail", response_model=JobOut, operation_id="fail_job",
             responses={**WITH_BODY, **_UNKNOWN, **_CONFLICT})
def fail_job(job_id: RowId, body: JobFail, write: WriteTransaction) -> JobOut:
    """Report a failed attempt: retried while attempts remain (``retryable``), else ended."""
    _known(job_id)
    return write(lambda session: jobs.fail(session, job_id, body, now=utcnow()))
