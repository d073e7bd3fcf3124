"""Validity evaluations of model versions: POST /model/validity, GET /model/validity[/{id}]."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query
from fastapi.responses import JSONResponse

from gpdmp.service import jobs
from gpdmp.service.auth import READ, WORKER, needs
from gpdmp.service.caches import AppCaches
from gpdmp.service.db import ReadSession, WriteTransaction
from gpdmp.service.routes import INVALID, WITH_BODY, Paged, error, location
from gpdmp.service.routes.campaigns import Planning
from gpdmp.service.schemas import Method
from gpdmp.service.tables import utcnow
from gpdmp.service.types import RowId, SkillName, VersionNumber
from gpdmp.service.validity import (
    ValidityCreate,
    ValidityOut,
    ValidityPage,
    add_evaluation,
    list_evaluations,
    read_evaluation,
    stage_evaluation,
)

router = APIRouter(prefix="/model/validity", tags=["model"])


@router.post("", status_code=201, response_model=ValidityOut, operation_id="add_validity",
             openapi_extra=needs(WORKER),
             responses={**WITH_BODY, **error(404, "unknown skill, model version or job"),
                        **error(409, "not the job's current lease, or the job has ended"),
                        201: location("stored")})
def add_validity(body: ValidityCreate, write: WriteTransaction, caches: AppCaches,
                 loop: Planning) -> JSONResponse:
    """Store where a model version (predicting with ``method``) was tested valid: per task,
    ``successes`` of ``trials`` perturbed rollouts on perturbation stream ``seed``. With
    ``job_id`` and ``lease_token`` it ends that validation job too (a campaign's step; 409
    without its current lease), and its campaign plans on, in the same transaction."""
    if body.job_id is None:
        out = write(lambda session: add_evaluation(session, caches.specs, body))
    else:
        job_id, token = body.job_id, body.lease_token or ""
        out = write(lambda session: jobs.complete_validation(
            session, job_id, token, lambda job: stage_evaluation(session, caches.specs, body, job),
            now=utcnow(), ended=loop.job_ended))
    return JSONResponse(status_code=201, content=out.model_dump(mode="json"),
                        headers={"Location": f"/model/validity/{out.id}"})


@router.get("", response_model=ValidityPage, operation_id="list_validity",
            openapi_extra=needs(READ),
            responses={**INVALID, **error(404, "unknown skill or model version")})
def list_validity(
    session: ReadSession,
    page: Paged,
    skill: SkillName | None = None,
    version: Annotated[VersionNumber | None, Query(description="default: every version")] = None,
    method: Method | None = None,
) -> ValidityPage:
    """A skill's validity evaluations in id order, of one model version or of all."""
    return list_evaluations(session, skill, version, method, page)


@router.get("/{evaluation_id}", response_model=ValidityOut, operation_id="get_validity",
            openapi_extra=needs(READ),
            responses={**INVALID, **error(404, "unknown validity evaluation")})
def read_validity(evaluation_id: RowId, session: ReadSession) -> ValidityOut:
    return read_evaluation(session, evaluation_id)
