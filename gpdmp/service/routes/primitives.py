"""Primitives: POST /primitives, GET /primitives, GET and DELETE /primitives/{id}."""

from __future__ import annotations

import re
from typing import Annotated

from fastapi import APIRouter, Header, Query, Request, Response
from fastapi.responses import JSONResponse
from sqlalchemy import select

from gpdmp.service.auth import ADMIN, READ, WRITE, needs
from gpdmp.service.caches import AppCaches
from gpdmp.service.db import ReadSession, WriteTransaction
from gpdmp.service.errors import Invalid, NotFound
from gpdmp.service.pages import keyset
from gpdmp.service.repository import (
    get_skill,
    insert_primitive,
    retract_primitive,
    row_by_id,
)
from gpdmp.service.routes import (
    INVALID,
    WITH_BODY,
    Paged,
    created,
    error,
    location,
    validated,
)
from gpdmp.service.schemas import (
    PrimitiveCreate,
    PrimitiveOut,
    PrimitivePage,
    PrimitiveWrite,
    Source,
)
from gpdmp.service.tables import Primitive, Skill
from gpdmp.service.types import RowId, SkillName, query_number, safe_text

router = APIRouter(prefix="/primitives", tags=["primitives"])
_RANGE = re.compile(r"^([a-z][a-z0-9_]*)_(min|max)$")
_LIST_PARAMS = {"skill", "source", "include_retracted", "after", "limit"}


_PRIMITIVE = "#/paths/~1primitives~1{primitive_id}"
_ID = {"primitive_id": "$response.body#/primitive/id"}


@router.post("", status_code=201, response_model=PrimitiveWrite, operation_id="add_primitive",
             openapi_extra=needs(WRITE),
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
    answer = write(lambda session: insert_primitive(session, caches.specs, caches.stacks, body,
                                                    idempotency_key))
    return created(201, answer, f"/primitives/{answer.content['primitive']['id']}")


@router.get("", response_model=PrimitivePage, operation_id="list_primitives",
            openapi_extra=needs(READ),
            responses={**INVALID, **error(404, "unknown skill")})
def list_primitives(
    request: Request,
    session: ReadSession,
    caches: AppCaches,
    page: Paged,
    skill: SkillName | None = None,
    source: Source | None = None,
    include_retracted: bool = False,
) -> Response:
    """Primitives in id order, one page at a time (keyset: stable under concurrent inserts).

    Task filters: ``?<parameter>_min=..&<parameter>_max=..``, e.g. ``length_min=0.3``.
    """
    query = select(Primitive)
    skills = [get_skill(session, skill)] if skill else None
    if skills:
        query = query.where(Primitive.skill_id == skills[0].id)
    filters = [(n, raw) for n, raw in request.query_params.items() if n not in _LIST_PARAMS]
    if filters:  # the names a task filter may use: every skill's scalar task parameters
        skills = skills or list(session.scalars(select(Skill)))
        scalar_names = {p.name for s in skills for p in caches.specs.of(s).params if p.size == 1}
    bounds: dict[str, dict[str, float]] = {}
    for name, raw in filters:
        match = _RANGE.match(name)
        if not match or match.group(1) not in scalar_names:
            raise Invalid(("query", name), "unknown parameter; task filters are "
                          f"<name>_min / <name>_max for {sorted(scalar_names)}")
        bounds.setdefault(match.group(1), {})[match.group(2)] = query_number(name, raw)
    for parameter, bound in bounds.items():
        if bound.keys() == {"min", "max"} and bound["min"] > bound["max"]:
            raise Invalid(("query", f"{parameter}_min"), f"above {parameter}_max")
        column = Primitive.task[parameter].as_float()
        for side, value in bound.items():
            query = query.where(column >= value if side == "min" else column <= value)
    if source:
        query = query.where(Primitive.source == source)
    if not include_retracted:
        query = query.where(Primitive.retracted_at.is_(None))
    rows, next_after = keyset(session, query, Primitive.id, page)
    # Built without validation and serialised by pydantic-core directly (as /predict): the
    # rows were validated when they were stored, and validating 50 x 110 weights on the way
    # out, twice (here and as the response model), held about a fifth of the route's profile;
    # measured end to end it gained 1.05x (decoding the stored JSON and loading the rows
    # remain). The list equals the validated reads of the same primitives (tested).
    fields = PrimitiveOut.model_fields
    items = [PrimitiveOut.model_construct(**{f: getattr(p, f) for f in fields}) for p in rows]
    return validated(PrimitivePage.model_construct(items=items, next_after=next_after))


@router.get("/{primitive_id}", response_model=PrimitiveOut, operation_id="get_primitive",
            openapi_extra=needs(READ),
            responses={**INVALID, **error(404, "unknown primitive")})
def read_primitive(primitive_id: RowId, session: ReadSession) -> Response:
    row = row_by_id(session, Primitive, primitive_id, NotFound(f"primitive {primitive_id}"))
    return validated(PrimitiveOut.model_validate(row, from_attributes=True))


@router.delete("/{primitive_id}", response_model=PrimitiveWrite,
               operation_id="retract_primitive", openapi_extra=needs(ADMIN),
               responses={**INVALID, **error(404, "unknown primitive")})
def retract(
    primitive_id: RowId,
    write: WriteTransaction,
    caches: AppCaches,
    reason: Annotated[Annotated[str, safe_text(500)] | None, Query()] = None,
) -> PrimitiveWrite:
    """Retract a primitive: it stays stored for audit but no model version uses it any more.

    Repeating it changes nothing and answers with the current model version.
    """
    return write(lambda session: retract_primitive(session, caches.specs, caches.stacks,
                                                   primitive_id, reason))
