"""Error answers in one shape, chosen here only: the domain's errors (gpdmp.service.errors) and
FastAPI's own to HTTP. 422 names the field and the reason; 404, 409 and 503 say what is missing,
clashing or unavailable in ``{"detail": "<message>"}``."""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence

from fastapi import FastAPI, Request
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy.exc import OperationalError
from sqlalchemy.exc import TimeoutError as PoolTimeout
from starlette.exceptions import HTTPException

from gpdmp.logfmt import event
from gpdmp.service.errors import Conflict, Invalid, NotFound, Overloaded, ServiceError
from gpdmp.service.types import encodable

log = logging.getLogger("gpdmp.service")

# The one mapping of the domain's errors to status codes (a subclass answers as its base).
STATUS: dict[type[ServiceError], int] = {NotFound: 404, Conflict: 409, Invalid: 422,
                                         Overloaded: 503}


def status_of(exc: ServiceError) -> int:
    # The classes of the table are disjoint: at most one matches. A ServiceError outside it is
    # still the caller's (400), never a 500.
    return next((code for cls, code in STATUS.items() if isinstance(exc, cls)), 400)


def _json_safe(value: object) -> object:
    # The echoed input must itself be valid JSON: NaN and infinity become strings.
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value


def _loc_item(item: object) -> object:
    return encodable(item) if isinstance(item, str) else item


# An answer lists at most this many errors, then one saying how many more there were.
MAX_ERRORS = 20


def validation_details(errors: Sequence[dict]) -> list[dict]:
    """JSON-safe 422 details: the field and the reason, at most MAX_ERRORS of them and then
    one ``too_many_errors`` item with the count of the others (a body with 100,000 errors had
    a 9.8 MB answer, issue 19).

    An input is echoed only if it is a number (an int of at most 64 bits: json cannot write
    a 5000-digit one) or a short string UTF-8 can encode; never NaN, a whole body or a lone
    surrogate. Field names and messages (a dict key can be anything) are escaped to encode.
    """
    out = []
    for error in errors[:MAX_ERRORS]:
        item = {"loc": [_loc_item(x) for x in error.get("loc", ())],
                "msg": encodable(str(error.get("msg", ""))), "type": error.get("type", "")}
        if item["type"] == "json_invalid" and "error" in (error.get("ctx") or {}):
            # FastAPI's bare "JSON decode error": add the parser's reason and position.
            item["msg"] = encodable(f"{item['msg']}: {error['ctx']['error']}")
        value = error.get("input")
        if isinstance(value, bool | float) or (isinstance(value, int) and abs(value) < 2**63) or (
                isinstance(value, str) and len(value) <= 100 and encodable(value) == value):
            item["input"] = _json_safe(value)
        out.append(item)
    if len(errors) > MAX_ERRORS:
        out.append({"loc": [], "type": "too_many_errors",
                    "msg": f"{len(errors) - MAX_ERRORS} more errors not listed"})
    return out


def invalid_answer(exc: Invalid) -> JSONResponse:
    error: dict[str, object] = {"loc": exc.loc, "msg": exc.msg, "type": "value_error"}
    if exc.value is not None:
        error["input"] = exc.value
    return JSONResponse(status_code=422, content={"detail": validation_details([error])})


def install(app: FastAPI) -> None:
    """Register the error handlers on ``app``."""

    @app.exception_handler(ServiceError)
    async def _refused(_request: Request, exc: ServiceError) -> JSONResponse:
        if isinstance(exc, Invalid):
            return invalid_answer(exc)
        if isinstance(exc, Overloaded):
            return JSONResponse(status_code=503, content={"detail": exc.message},
                                headers={"Retry-After": str(exc.retry_after_s)})
        return JSONResponse(status_code=status_of(exc), content={"detail": exc.message})

    @app.exception_handler(RequestValidationError)
    async def _invalid(_request: Request, exc: RequestValidationError) -> JSONResponse:
        return JSONResponse(status_code=422, content={"detail": validation_details(exc.errors())})

    @app.exception_handler(HTTPException)
    async def _http_error(request: Request, exc: HTTPException):
        cause = exc.__cause__
        if exc.status_code == 400 and cause is not None:
            # FastAPI's "There was an error parsing the body" (e.g. a body that is not UTF-8):
            # say why, in text that can itself be encoded.
            return JSONResponse(status_code=400, content={"detail": [{
                "loc": ["body"], "type": "body_unparseable",
                "msg": encodable(f"request body could not be parsed: {cause}")}]})
        return await http_exception_handler(request, exc)

    @app.exception_handler(OperationalError)
    @app.exception_handler(PoolTimeout)
    async def _database_unavailable(_request: Request, exc: Exception) -> JSONResponse:
        # Locked or unreachable database, or no pool connection within pool_timeout_s.
        event(log, "database_unavailable", logging.WARNING, error=str(exc))
        return JSONResponse(status_code=503, headers={"Retry-After": "1"},
                            content={"detail": "database busy or unreachable; retry"})
