"""Error answers in one shape: 422 names the field and the reason, 404/409 say what is missing."""

from __future__ import annotations

from collections.abc import Sequence

from fastapi import HTTPException
from fastapi.exceptions import RequestValidationError


def invalid(loc: Sequence[str | int], msg: str, value: object = None) -> RequestValidationError:
    """A 422 in FastAPI's own format: {"detail": [{"loc": [...], "msg": ..., "type": ...}]}."""
    error: dict[str, object] = {"loc": tuple(loc), "msg": msg, "type": "value_error"}
    if value is not None:
        error["input"] = value
    return RequestValidationError([error])


def not_found(what: str) -> HTTPException:
    return HTTPException(status_code=404, detail=f"{what} not found")


def conflict(msg: str) -> HTTPException:
    return HTTPException(status_code=409, detail=msg)
