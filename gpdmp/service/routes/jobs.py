"""Learning jobs: the user's side (submit, list, read, cancel) and the worker's side (claim,
heartbeat, complete, fail). The state machine lives in service.jobs; these routes only parse,
pick the clock and the settings, and answer."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Header, Request, Response
from fastapi.responses import JSONResponse

from gpdmp.service import jobs
from gpdmp.service.auth import READ, WORKER, WRITE, needs
from gpdmp.service.caches import AppCaches
from gpdmp.service.db import ReadSession, WriteTransaction
from gpdmp.service.routes import INVALID, WITH_BODY, Paged, created, error, location
from gpdmp.service.routes.campaigns import Planning, reconcile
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
from gpdmp.service.tables import utcnow
from gpdmp.service.types import RowId, SkillName, safe_text

router = APIRouter(prefix="/jobs", tags=["jobs"])
_CONFLICT = error(409, "not the current lease, or the job has ended")
_UNKNOWN = error(404, "unknown job")


def _settings(request: Request):
    return request.app.state.settings


@router.post("", status_code=202, response_model=JobOut, operation_id="submit_job",
             openapi_extra=needs(WRITE),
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
    answer = write(lambda session: jobs.submit(
        session, caches.specs, body, idempotency_key, max_attempts=max_attempts, now=utcnow()))
    return created(202, answer, f"/jobs/{answer.content['id']}")


@router.get("", response_model=JobPage, operation_id="list_jobs", openapi_extra=needs(READ),
            responses={**INVALID, **error(404, "unknown skill")})
def list_jobs(
    session: ReadSession,
    page: Paged,
    status: JobStatus | None = None,
    skill: SkillName | None = None,
) -> JobPage:
    """Jobs in id order (oldest first), one page at a time. Each job's learning curve is
    thinned to at most 100 points here; ``GET /jobs/{id}`` has it in full."""
    return jobs.list_jobs(session, skill, status, page)


@router.get("/{job_id}", response_model=JobOut, operation_id="get_job", openapi_extra=needs(READ),
            responses={**INVALID, **_UNKNOWN})
def read_job(job_id: RowId, session: ReadSession) -> JobOut:
    return jobs.read(session, job_id)


@router.post("/{job_id}/cancel", response_model=JobOut, operation_id="cancel_job",
             openapi_extra=needs(WRITE),
             responses={**INVALID, **_UNKNOWN, **error(409, "the job has already ended")})
def cancel_job(job_id: RowId, write: WriteTransaction, loop: Planning) -> JobOut:
    """Cancel a queued or running job; its worker stops at its next heartbeat. A campaign's
    job: the campaign plans its next step."""
    return write(lambda session: jobs.cancel(session, job_id, now=utcnow(),
                                             ended=loop.job_ended))


@router.post("/claim", response_model=Lease, operation_id="claim_job", openapi_extra=needs(WORKER),
             responses={**WITH_BODY, 200: {"description": "the claimed job and its lease"},
                        204: {"description": "no job is queued"}})
def claim_job(body: JobClaim, request: Request, write: WriteTransaction,
              session: ReadSession, loop: Planning) -> Response:
    """Claim the oldest queued job (of ``kinds``, default learn): 200 with the job and a lease,
    204 when nothing is queued. Running campaigns are planned first (their reconcile)."""
    lease_seconds = _settings(request).job_lease_seconds
    reconcile(session, write, loop)

    def transaction(session):
        claimed = jobs.claim(session, body.worker, body.skills, lease_seconds=lease_seconds,
                             now=utcnow(), kinds=body.kinds)
        if claimed is None:
            return None
        return Lease(job=claimed.job, lease_token=claimed.token,
                     lease_expires_at=claimed.job.lease_expires_at, lease_seconds=lease_seconds)

    lease = write(transaction)
    if lease is None:
        return Response(status_code=204)
    return Response(content=lease.model_dump_json(), media_type="application/json")


@router.post("/{job_id}/heartbeat", response_model=HeartbeatAnswer, operation_id="heartbeat_job",
             openapi_extra=needs(WORKER),
             responses={**WITH_BODY, **_UNKNOWN, **_CONFLICT})
def heartbeat_job(job_id: RowId, body: JobHeartbeat, request: Request,
                  write: WriteTransaction) -> HeartbeatAnswer:
    """Extend the lease and report progress; ``cancelled: true`` tells the worker to stop."""
    lease_seconds = _settings(request).job_lease_seconds
    return write(lambda session: jobs.heartbeat(session, job_id, body,
                                                lease_seconds=lease_seconds, now=utcnow()))


@router.post("/{job_id}/complete", response_model=JobDone, operation_id="complete_job",
             openapi_extra=needs(WORKER),
             responses={**WITH_BODY, **_UNKNOWN, **_CONFLICT})
def complete_job(job_id: RowId, body: JobComplete, write: WriteTransaction,
                 caches: AppCaches, loop: Planning) -> JobDone:
    """Store the learned primitive (with ``job_id``), refit, and mark the job done, atomically
    (a campaign's job: with its campaign's next steps queued). A repeat with the same lease
    returns the same primitive and stores nothing."""
    return write(lambda session: jobs.complete(session, caches.specs, caches.stacks, job_id,
                                               body, now=utcnow(), ended=loop.job_ended))


@router.post("/{job_id}/fail", response_model=JobOut, operation_id="fail_job",
             openapi_extra=needs(WORKER),
             responses={**WITH_BODY, **_UNKNOWN, **_CONFLICT})
def fail_job(job_id: RowId, body: JobFail, write: WriteTransaction, loop: Planning) -> JobOut:
    """Report a failed attempt: retried while attempts remain (``retryable``), else ended."""
    return write(lambda session: jobs.fail(session, job_id, body, now=utcnow(),
                                           ended=loop.job_ended))
