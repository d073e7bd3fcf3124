"""GET /model (a model version in full) and GET /model/history (every version, oldest first)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query
from sqlalchemy import select
from sqlalchemy.orm import load_only

from gpdmp.service.caches import AppCaches
from gpdmp.service.db import ReadSession
from gpdmp.service.errors import conflict
from gpdmp.service.repository import get_skill, get_version, spec_of, version_summary
from gpdmp.service.routes import INVALID, error
from gpdmp.service.schemas import ModelHistory, ModelOut
from gpdmp.service.tables import ModelVersion
from gpdmp.service.types import DbInt, SkillName, VersionNumber

router = APIRouter(prefix="/model", tags=["model"])
SUMMARY_COLUMNS = ("version", "cause", "primitive_id", "n_primitives", "orders", "created_at")


@router.get("", response_model=ModelOut, operation_id="get_model", responses={
    **INVALID, **error(404, "unknown skill or model version"),
    **error(409, "the skill has no model version yet"),
})
def read_model(
    session: ReadSession,
    caches: AppCaches,
    skill: SkillName | None = None,
    version: Annotated[VersionNumber | None, Query(description="default: current version")] = None,
) -> ModelOut:
    """Per dimension the chosen order and every criterion's value for every admissible order,
    K, the noise scale, and the primitives the version was fitted on."""
    row_skill = get_skill(session, skill)
    row = get_version(session, row_skill,
                      row_skill.current_version if version is None else version)
    if row is None:
        raise conflict(f"skill '{row_skill.name}' has no model version yet: POST /primitives first")
    result = row.selection_result or {}
    # Per task parameter [lo, hi]; a vector parameter gets one [lo, hi] per component.
    bounds = spec_of(caches, row_skill).unflatten(row.task_bounds) if row.task_bounds else None
    return ModelOut(
        **version_summary(row, row_skill.name).model_dump(),
        primitive_ids=row.primitive_ids,
        criterion=result.get("criterion"),
        table=result.get("table"),
        noise_scale=result.get("noise_scale"),
        task_bounds=bounds,
        selection=row.selection,
        model=row.model,
    )


@router.get("/history", response_model=ModelHistory, operation_id="get_model_history",
            responses={**INVALID, **error(404, "unknown skill")})
def model_history(
    session: ReadSession,
    skill: SkillName | None = None,
    after: Annotated[DbInt | None, Query(description="keyset cursor: a version number")] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
) -> ModelHistory:
    row_skill = get_skill(session, skill)
    # Only the summary's columns: a full row holds the fitted model, the criterion table and K
    # primitive ids: loading 1000 of them took 544 ms, their summary columns 30 ms (measured).
    query = (select(ModelVersion).where(ModelVersion.skill_id == row_skill.id)
             .options(load_only(*(getattr(ModelVersion, c) for c in SUMMARY_COLUMNS))))
    if after is not None:
        query = query.where(ModelVersion.version > after)
    rows = list(session.scalars(query.order_by(ModelVersion.version).limit(limit + 1)))
    items = [version_summary(r, row_skill.name) for r in rows[:limit]]
    return ModelHistory(items=items, next_after=items[-1].version if len(rows) > limit else None)
