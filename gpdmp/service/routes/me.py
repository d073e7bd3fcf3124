"""GET /auth/me: the caller's token name and scope, and what the scope grants (the dashboard
shows it and hides what the scope does not allow)."""

from __future__ import annotations

from fastapi import APIRouter, Request
from pydantic import BaseModel, Field

from gpdmp.constants import SCOPES, TokenScope
from gpdmp.service.auth import READ, caller, needs

router = APIRouter(prefix="/auth", tags=["auth"])


class Me(BaseModel):
    name: str | None = Field(description="the token's name; GPDMP_API_TOKEN for the bootstrap "
                             "token; null when the service needs no token")
    scope: TokenScope
    grants: list[TokenScope] = Field(description="the scopes this one includes: an operation that "
                                "declares one of them (x-required-scope) is allowed")


@router.get("/me", response_model=Me, operation_id="get_me", openapi_extra=needs(READ))
async def read_me(request: Request) -> Me:
    identity = caller(request.scope)
    return Me.model_validate({"name": identity.name, "scope": identity.scope,
                              "grants": [s for s in SCOPES if s in identity.grants]})
