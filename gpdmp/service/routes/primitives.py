"""Primitives: POST /primitives, GET /primitives, GET and DELETE /primitives/{id}."""

from __future__ import annotations

import re
from typing import Annotated

from fastapi import APIRouter, Header, Query, Request
from fastapi.responses import JSONResponse
from sqlalchemy import select

from gpdmp.service.caches import AppCaches
from gpdmp.service.db import ReadSession, WriteTransaction
from gpdmp.service.errors import invalid, not_found
from gpdmp.service.repository import (
    get_skill,
    insert_primitive,
    primitive_out,
    retract_primitive,
    spec_of,
)
from gpdmp.service.routes import INVALID, WITH_BODY, created, error, location
from gpdmp.service.schemas import (
    PrimitiveCreate,
    PrimitiveOut,
    PrimitivePage,
    PrimitiveWrite,
    Source,
)
from gpdmp.service.tables import Primitive, Skill
from gpdmp.service.types import DbInt, RowId, SkillName, exists_in_db_range, query_number, safe_text

router = APIRouter(prefix="/primitives", tags=["primitives"])
_RANGE = re.compile(r"^([a-z][a-z0-9_]*)_(min|max)$")
_LIST_PARAMS = {"skill", "source", "include_retracted", "after", "limit"}
_WITH_SKILL_NAME = select(Primitive, Skill.name).join(Skill, Skill.id == Primitive.skill_id)


_PRIMITIVE = "#/paths/~1primitives~1{primitive_id}"
_ID = {"primitive_id": "$response.body#/primitive/id"}


@router.post("", status_code=201, response_model=PrimitiveWrite, operation_id="add_primitive",
             responses={
                 **WITH_BODY, **error(404, "unknown skill"),
                 # OpenAPI links: what a client (and the stateful fuzz test) can do with it.
                 201: location("stored; the primitive and the model version it made", links={
                     "ReadPrimitive": {"operationRef": f"{_PRIMITIVE}/get", "parameters": _ID},
                     "RetractPrimitive": {"operationRef": f"{_PRIMITIVE}/delete",
                                          "parameters": _ID}}),
             })
def add_primitive(
    body: PrimitiveCreate,
    write: WriteTransaction,
    caches: AppCaches,
    idempotency_key: Annotated[Annotated[str, safe_text(200)] | None, Header()] = None,
) -> JSONResponse:
    """Store a primitive, refit and reselect the skill's model, answer with the new version.

    A repeat with the same ``Idempotency-Key`` header returns the first answer and stores
    nothing new; the same key with a different body is refused (422).
    """
    answer, replayed = write(
        lambda session: insert_primitive(session, caches, body, idempotency_key))
    return created(201, answer, f"/primitives/{answer['primitive']['id']}", replayed)


@router.get("", response_model=PrimitivePage, operation_id="list_primitives",
            responses={**INVALID, **error(404, "unknown skill")})
def list_primitives(
    request: Request,
    session: ReadSession,
    caches: AppCaches,
    skill: SkillName | None = None,
    source: Source | None = None,
    include_retracted: bool = False,
    after: Annotated[DbInt | None, Query(description="keyset cursor: next_after")] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
) -> PrimitivePage:
    """Primitives in id order, one page at a time (keyset: stable under concurrent inserts).

    Task filters: ``?<parameter>_min=..&<parameter>_max=..``, e.g. ``length_min=0.3``.
    """
    query = _WITH_SKILL_NAME
    skills = [get_skill(session, skill)] if skill else None
    if skills:
        query = query.where(Primitive.skill_id == skills[0].id)
    filters = [(n, raw) for n, raw in request.query_params.items() if n not in _LIST_PARAMS]
    if filters:  # the names a task filter may use: every skill's scalar task parameters
        skills = skills or list(session.scalars(select(Skill)))
        scalar_names = {p.name for s in skills for p in spec_of(caches, s).params if p.size == 1}
    bounds: dict[str, dict[str, float]] = {}
    for name, raw in filters:
        match = _RANGE.match(name)
        if not match or match.group(1) not in scalar_names:
            raise invalid(("query", name), "unknown parameter; task filters are "
                          f"<name>_min / <name>_max for {sorted(scalar_names)}")
        bounds.setdefault(match.group(1), {})[match.group(2)] = query_number(name, raw)
    for parameter, bound in bounds.items():
        if bound.keys() == {"min", "max"} and bound["min"] > bound["max"]:
            raise invalid(("query", f"{parameter}_min"), f"above {parameter}_max")
        column = Primitive.task[parameter].as_float()
        for side, value in bound.items():
            query = query.where(column >= value if side == "min" else column <= value)
    if source:
        query = query.where(Primitive.source == source)
    if not include_retracted:
        query = query.where(Primitive.retracted_at.is_(None))
    if after is not None:
        query = query.where(Primitive.id > after)
    rows = session.execute(query.order_by(Primitive.id).limit(limit + 1)).all()
    items = [primitive_out(p, name) for p, name in rows[:limit]]
    return PrimitivePage(items=items, next_after=items[-1].id if len(rows) > limit else None)


@router.get("/{primitive_id}", response_model=PrimitiveOut, operation_id="get_primitive",
            responses={**INVALID, **error(404, "unknown primitive")})
def read_primitive(primitive_id: RowId, session: ReadSession) -> PrimitiveOut:
    if not exists_in_db_range(primitive_id):
        raise not_found(f"primitive {primitive_id}")
    row = session.execute(_WITH_SKILL_NAME.where(Primitive.id == primitive_id)).first()
    if row is None:
        raise not_found(f"primitive {primitive_id}")
    return primitive_out(*row)


@router.delete("/{primitive_id}", response_model=PrimitiveWrite,
               operation_id="retract_primitive",
               responses={**INVALID, **error(404, "unknown primitive")})
def retract(
    primitive_id: RowId,
    write: WriteTransaction,
    caches: AppCaches,
    reason: Annotated[Annotated[str, safe_text(500)] | None, Query()] = None,
) -> JSONResponse:
    """Retract a primitive: it stays stored for audit but no model version uses it any more.

    Repeating it changes nothing and answers with the current model version.
    """
    if not exists_in_db_range(primitive_id):
        raise not_found(f"primitive {primitive_id}")
    return JSONResponse(write(
        lambda session: retract_primitive(session, caches, primitive_id, reason)))
