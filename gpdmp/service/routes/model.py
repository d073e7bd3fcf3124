"""GET /model (a model version in full) and GET /model/history (every version, oldest first)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response
from sqlalchemy import select

from gpdmp.selection import SelectionResult
from gpdmp.service.auth import READ, needs
from gpdmp.service.caches import AppCaches
from gpdmp.service.db import ReadSession
from gpdmp.service.errors import Conflict
from gpdmp.service.fitting import members
from gpdmp.service.pages import keyset
from gpdmp.service.repository import get_skill, get_version
from gpdmp.service.routes import INVALID, PagedVersions, error, validated
from gpdmp.service.schemas import (
    ModelHistory,
    ModelOut,
    ModelVersionSummary,
    SelectionResultOut,
)
from gpdmp.service.tables import ModelVersion
from gpdmp.service.types import SkillName, VersionNumber

router = APIRouter(prefix="/model", tags=["model"])
SUMMARY_COLUMNS = ("version", "cause", "primitive_id", "n_primitives", "orders", "created_at")


@router.get("", response_model=ModelOut, operation_id="get_model",
            openapi_extra=needs(READ), responses={
    **INVALID, **error(404, "unknown skill or model version"),
    **error(409, "the skill has no model version yet"),
})
def read_model(
    session: ReadSession,
    caches: AppCaches,
    skill: SkillName | None = None,
    version: Annotated[VersionNumber | None, Query(description="default: current version")] = None,
) -> Response:
    """Per dimension the chosen order and every criterion's value for every admissible order
    and its choice, K, the noise scale, and the primitives the version was fitted on."""
    row_skill = get_skill(session, skill)
    row = get_version(session, row_skill,
                      row_skill.current_version if version is None else version)
    if row is None:
        raise Conflict(f"skill '{row_skill.name}' has no model version yet: POST /primitives first")
    spec = caches.specs.of(row_skill)
    # Through the core type: a version stored before migration 0006 (without "orders" and
    # "choices") is answered in today's form too.
    result = ({} if row.selection_result is None else
              SelectionResult.from_dict(row.selection_result, spec.dims).to_dict(spec.dims))
    return validated(ModelOut.model_validate({
        **ModelVersionSummary.model_validate(row, from_attributes=True).model_dump(),
        **{name: None for name in SelectionResultOut.model_fields}, **result,
        "primitive_ids": members(session, row_skill.id, row.version),
        # Per task parameter [lo, hi]; a vector parameter gets one [lo, hi] per component.
        "task_bounds": spec.unflatten(row.task_bounds) if row.task_bounds else None,
        "selection": row.selection,
        "model": row.model,
    }))


@router.get("/history", response_model=ModelHistory, operation_id="get_model_history",
            openapi_extra=needs(READ),
            responses={**INVALID, **error(404, "unknown skill")})
def model_history(session: ReadSession, page: PagedVersions,
                  skill: SkillName | None = None) -> Response:
    row_skill = get_skill(session, skill)
    # Only the summary's columns: a full row holds the fitted model and the criterion table
    # (before migration 0007 also K primitive ids: loading 1000 rows took 544 ms, their summary
    # columns 30 ms, measured). As plain rows, validated in one call and serialised by
    # pydantic-core: an ORM entity per version and a validation from its attributes were most
    # of the route's time (12.5 ms for 300 versions).
    query = (select(*(getattr(ModelVersion, c) for c in SUMMARY_COLUMNS))
             .where(ModelVersion.skill_id == row_skill.id))
    rows, next_after = keyset(session, query, ModelVersion.version, page, columns=True)
    items = [{"skill": row_skill.name, **r._mapping} for r in rows]
    return validated(ModelHistory.model_validate({"items": items, "next_after": next_after}))
