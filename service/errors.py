"""Error answers in one shape: 422 names the field and the reason, 404/409 say what is missing."""

from __future__ import annotations

import math
from collections.abc import Sequence

from fastapi import HTTPException
from fastapi.exceptions import RequestValidationError


def invalid(loc: Sequence[str | int], msg: str, value: object = None) -> RequestValidationError:
    """A 422 in FastAPI's own format: {"detail": [{"loc": [...], "msg": ..., "type": ...}]}."""
    error: dict[str, object] = {"loc": tuple(loc), "msg": msg, "type": "value_error"}
    if value is not None:
        error["input"] = _json_safe(value)
    return RequestValidationError([error])


def _json_safe(value: object) -> object:
    # The echoed input must itself be valid JSON: NaN and infinity become strings.
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, list):
        return [_json_safe(v) for v in value]
    return value


def validation_details(errors: Sequence[dict]) -> list[dict]:
    """JSON-safe 422 details: echo an input only if it is a scalar (never NaN or a whole body)."""
    out = []
    for error in errors:
        item = {k: error[k] for k in ("loc", "msg", "type") if k in error}
        value = error.get("input")
        if isinstance(value, bool | int | float) or (isinstance(value, str) and len(value) <= 100):
            item["input"] = _json_safe(value)
        out.append(item)
    return out


def not_found(what: str) -> HTTPException:
    return HTTPException(status_code=404, detail=f"{what} not found")


def conflict(msg: str) -> HTTPException:
    return HTTPException(status_code=409, detail=msg)
