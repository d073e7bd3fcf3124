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


def encodable(text: str) -> str:
    """``text`` with lone surrogates written as escapes (\\udc80): UTF-8 can encode the rest."""
    try:
        text.encode("utf-8")
        return text
    except UnicodeEncodeError:
        return text.encode("utf-8", "backslashreplace").decode("utf-8")


def _loc_item(item: object) -> object:
    return encodable(item) if isinstance(item, str) else item


def validation_details(errors: Sequence[dict]) -> list[dict]:
    """JSON-safe 422 details: the field and the reason.

    An input is echoed only if it is a number (an int of at most 64 bits: json cannot write
    a 5000-digit one) or a short string UTF-8 can encode; never NaN, a whole body or a lone
    surrogate. Field names and messages (a dict key can be anything) are escaped to encode.
    """
    out = []
    for error in errors:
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
    return out


def not_found(what: str) -> HTTPException:
    return HTTPException(status_code=404, detail=f"{what} not found")


def conflict(msg: str) -> HTTPException:
    return HTTPException(status_code=409, detail=msg)
