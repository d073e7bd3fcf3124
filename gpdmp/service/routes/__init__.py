"""The API's routers, one module per resource; helpers they share."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import Depends, Query, Response
from fastapi.responses import JSONResponse
from pydantic import BaseModel, TypeAdapter

from gpdmp.service.pages import Page
from gpdmp.service.repository import Keyed
from gpdmp.service.schemas import ErrorMessage, FieldErrors
from gpdmp.service.types import DbInt


def created(status_code: int, answer: Keyed, location: str) -> JSONResponse:
    """The answer of a create honouring an Idempotency-Key: ``Location`` of the new resource,
    and ``Idempotent-Replayed: true`` when it is the stored answer of an earlier request."""
    headers = {"Location": location}
    if answer.replayed:
        headers["Idempotent-Replayed"] = "true"
    return JSONResponse(status_code=status_code, content=answer.content, headers=headers)


def validated(answer: BaseModel | list[BaseModel], adapter: TypeAdapter | None = None
              ) -> Response:
    """``answer`` (built by the route from validated models) serialised as it is, by
    pydantic-core: returned as a model, a sync route's answer is validated again against its
    ``response_model`` in one more thread-pool hop (a place in the queue of every thread under
    load) and serialised through FastAPI's encoder. ``adapter`` serialises a list."""
    content = (adapter.dump_json(answer) if adapter is not None
               else answer.model_dump_json())  # type: ignore[union-attr]
    return Response(content=content, media_type="application/json")


# Keyset pagination (gpdmp.service.pages), the query of every list: ``?after=&limit=``. Async
# dependencies: a sync one would cost a thread-pool hop per request.
async def _page(
    after: Annotated[DbInt | None, Query(description="keyset cursor: next_after")] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
) -> Page:
    return Page(after=after, limit=limit)


async def _version_page(
    after: Annotated[DbInt | None, Query(description="keyset cursor: a version number")] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
) -> Page:
    return Page(after=after, limit=limit)


Paged = Annotated[Page, Depends(_page)]
PagedVersions = Annotated[Page, Depends(_version_page)]  # model versions: cheap rows, longer pages


# ---- declared answers (the OpenAPI document's `responses`) ---------------------------------------
# Clients are generated from the document: an answer it does not declare, or declares without
# its body, comes back unparsed (openapi-python-client returns None for it). So every answer an
# operation can give is declared with the body the service really sends (app.py's handlers).

# Answers whose body is a list of field errors (http_errors.validation_details, limits._detail, the
# 400 handler in app.py); every other error body is {"detail": "<message>"}.
_FIELD_ERRORS = frozenset({400, 413, 422})
# What FastAPI takes as ``responses=``: status code -> OpenAPI response object.
Responses = dict[int | str, dict[str, Any]]


def error(status: int, description: str, **extra: Any) -> Responses:
    """One error answer for a route's ``responses=``, with its real body model (and ``extra``,
    e.g. ``headers``). A route's entry replaces the app's entry for the same status whole
    (FastAPI merges shallowly), so the model is always given here, never a bare description."""
    model = FieldErrors if status in _FIELD_ERRORS else ErrorMessage
    return {status: {"model": model, "description": description, **extra}}


def location(description: str, **extra: Any) -> dict[str, Any]:
    """A created answer (201/202) with its ``Location`` header, which the service always sends."""
    return {"description": description, **extra, "headers": {"Location": {
        "description": "path of the created resource", "required": True,
        "schema": {"type": "string"}}}}


# Sent with every 503 (app.py, routes/health.py).
RETRY_AFTER = {"Retry-After": {"description": "seconds to wait before retrying", "required": True,
                               "schema": {"type": "integer"}}}

# Any operation with a parameter or a body: FastAPI's default 422 (HTTPValidationError) is not the
# shape the service sends (http_errors.validation_details: input echoed only when safe to encode).
INVALID = error(422, "invalid input: the field and the reason")
# Any operation with a body: also a 400 when the body cannot be decoded (e.g. not UTF-8).
WITH_BODY: Responses = {**error(400, "unparseable body (e.g. not UTF-8)"), **INVALID}
