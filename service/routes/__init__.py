"""The API's routers, one module per resource; helpers they share."""

from __future__ import annotations

from typing import Any

from fastapi.responses import JSONResponse


def created(status_code: int, content: dict[str, Any], location: str,
            replayed: bool) -> JSONResponse:
    """The answer of a create honouring an Idempotency-Key: ``Location`` of the new resource,
    and ``Idempotent-Replayed: true`` when it is the stored answer of an earlier request."""
    headers = {"Location": location}
    if replayed:
        headers["Idempotent-Replayed"] = "true"
    return JSONResponse(status_code=status_code, content=content, headers=headers)
