"""GET /health: liveness and database reachability (no token needed)."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse
from sqlalchemy import text
from sqlalchemy.exc import SQLAlchemyError

from service.db import read_session
from service.schemas import Health

router = APIRouter(tags=["health"])
PATH = "/health"  # the one endpoint a token never guards


@router.get(PATH, response_model=Health, responses={503: {"model": Health}})
def health(request: Request):
    # Sync, so it runs in the thread pool: a pool checkout must never block the event loop.
    try:
        with read_session(request.app.state.engine) as session:
            session.execute(text("SELECT 1"))
    except SQLAlchemyError as exc:  # unreachable, locked, or no pool connection in time
        return JSONResponse(status_code=503, headers={"Retry-After": "1"}, content={
            "status": "error", "database": f"unreachable: {type(exc).__name__}"})
    return JSONResponse({"status": "ok", "database": "ok"})
