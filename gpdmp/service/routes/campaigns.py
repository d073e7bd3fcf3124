"""Campaigns: POST /campaigns, GET /campaigns[/{id}], POST /campaigns/{id}/cancel, and
GET /skills/{name}/suggest (the active plan's next task for a user learning by hand). The loop
that plans them lives in service.campaign_loop; these routes only parse and answer."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Header, Path, Request
from fastapi.responses import JSONResponse
from sqlalchemy import exists, select
from sqlalchemy.orm import Session

from gpdmp.constants import CampaignStatus
from gpdmp.service import campaigns
from gpdmp.service.auth import READ, WRITE, needs
from gpdmp.service.caches import AppCaches
from gpdmp.service.campaign_loop import Loop
from gpdmp.service.campaigns import CampaignCreate, CampaignOut, CampaignPage, Suggestion
from gpdmp.service.db import ReadSession, Writer, WriteTransaction
from gpdmp.service.routes import INVALID, WITH_BODY, Paged, created, error, location
from gpdmp.service.tables import Campaign, utcnow
from gpdmp.service.types import RowId, SkillName, safe_text

router = APIRouter(tags=["campaigns"])
_UNKNOWN = error(404, "unknown campaign")


async def _planning(request: Request) -> Loop:
    caches = request.app.state.caches
    return Loop(caches.specs, caches.stacks, caches.predictors,
                request.app.state.settings.job_max_attempts)


Planning = Annotated[Loop, Depends(_planning)]


def reconcile(session: Session, write: Writer, loop: Planning) -> int:
    """Plan every running campaign (before a claim): the write lock only when there is one."""
    if not session.scalar(select(exists().where(Campaign.status == "running"))):
        return 0
    session.rollback()  # the read's snapshot is not needed any more
    return write(lambda s: loop.reconcile(s, utcnow()))


@router.post("/campaigns", status_code=202, response_model=CampaignOut,
             operation_id="start_campaign", openapi_extra=needs(WRITE),
             responses={**WITH_BODY, **error(404, "unknown skill"), 202: location("running")})
def start_campaign(
    body: CampaignCreate,
    write: WriteTransaction,
    caches: AppCaches,
    loop: Planning,
    idempotency_key: Annotated[Annotated[str, safe_text(200)] | None, Header()] = None,
) -> JSONResponse:
    """Start a campaign: its first steps are queued as jobs at once. A repeat with the same
    ``Idempotency-Key`` returns the first campaign and starts nothing new."""
    now = utcnow()
    answer = write(lambda session: campaigns.create(
        session, caches.specs, body, idempotency_key, now=now,
        start=lambda s, campaign: loop.start(s, campaign, now)))
    return created(202, answer, f"/campaigns/{answer.content['id']}")


@router.get("/campaigns", response_model=CampaignPage, operation_id="list_campaigns",
            openapi_extra=needs(READ),
            responses={**INVALID, **error(404, "unknown skill")})
def list_campaigns(session: ReadSession, page: Paged, loop: Planning,
                   status: CampaignStatus | None = None,
                   skill: SkillName | None = None) -> CampaignPage:
    """Campaigns in id order (oldest first), one page at a time, without their steps."""
    return campaigns.list_campaigns(session, skill, status, page, loop.read)


@router.get("/campaigns/{campaign_id}", response_model=CampaignOut, operation_id="get_campaign",
            openapi_extra=needs(READ), responses={**INVALID, **_UNKNOWN})
def read_campaign(campaign_id: RowId, session: ReadSession, loop: Planning) -> CampaignOut:
    """The campaign, its steps in order, its coverage and the rollouts spent by kind."""
    return loop.read(session, campaigns.get_campaign(session, campaign_id), with_steps=True)


@router.post("/campaigns/{campaign_id}/cancel", response_model=CampaignOut,
             operation_id="cancel_campaign", openapi_extra=needs(WRITE),
             responses={**INVALID, **_UNKNOWN, **error(409, "the campaign has already ended")})
def cancel_campaign(campaign_id: RowId, write: WriteTransaction, loop: Planning) -> CampaignOut:
    """Cancel a running campaign and its queued and running jobs (their workers stop at their
    next heartbeat); nothing more is queued. Cancelling a cancelled campaign changes nothing."""
    return write(lambda session: loop.cancel(session, campaign_id, utcnow()))


@router.get("/skills/{name}/suggest", response_model=Suggestion, operation_id="suggest_task",
            openapi_extra=needs(READ), responses={**INVALID, **error(404, "unknown skill")})
def suggest(name: Annotated[SkillName, Path(description="the skill's name")], request: Request,
            session: ReadSession, loop: Planning) -> Suggestion:
    """The next task the active plan would learn over a range, given as ``{param}_min`` and
    ``{param}_max`` per task parameter (a vector parameter: comma lists), e.g.
    ``?length_min=0.30&length_max=0.45``; from the skill's current model and its latest
    validity evaluation."""
    return loop.suggest(session, name, dict(request.query_params))
