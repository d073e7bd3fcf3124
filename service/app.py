"""The FastAPI application: create_app() wires settings, engine, routes, auth and limits."""

from __future__ import annotations

import logging
from contextlib import asynccontextmanager

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy import Engine
from sqlalchemy.exc import OperationalError

from service.auth import BearerToken
from service.config import Settings, is_loopback
from service.db import make_engine, write_session
from service.errors import validation_details
from service.limits import BodySizeLimit
from service.migrate import check_schema
from service.prediction import clear_caches
from service.routes import health, model, predict, primitives, skills, ui, validity
from service.skills import ensure_default_skills

log = logging.getLogger("gpdmp.service")


class InsecureBind(RuntimeError):
    """Serving on a non-loopback address without GPDMP_API_TOKEN."""


def check_bind(settings: Settings) -> None:
    if not is_loopback(settings.host) and settings.token is None:
        raise InsecureBind(
            f"refusing to serve on {settings.host} without a token: set GPDMP_API_TOKEN "
            "(clients then send 'Authorization: Bearer <token>') or bind to 127.0.0.1"
        )


def create_app(settings: Settings | None = None, engine: Engine | None = None) -> FastAPI:
    """The application; ``engine`` defaults to one for ``settings.resolved_database_url``."""
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        check_bind(settings)
        own_engine = engine is None
        app.state.engine = engine or make_engine(
            settings.resolved_database_url, busy_timeout_ms=settings.sqlite_busy_timeout_ms)
        # The per-process caches are keyed by database ids: start from empty for this database.
        clear_caches()
        try:
            check_schema(app.state.engine)
            created = ensure_default_skills(lambda: write_session(app.state.engine))
            if created:
                log.info("created skills %s", created)
            yield
        finally:
            if own_engine:
                app.state.engine.dispose()

    app = FastAPI(
        title="gpdmp primitive database",
        description="Learned movement primitives per task parameter; the global model "
        "(Hazara & Kyrki 2017) is refitted and reselected on every change.",
        version="0.1.0",
        lifespan=lifespan,
        # /docs is served by routes.ui with local Swagger UI assets (the default loads them from
        # a CDN); ReDoc would need a CDN too and is not served.
        docs_url=None,
        redoc_url=None,
    )
    app.state.settings = settings
    app.add_middleware(BodySizeLimit, max_bytes=settings.max_body_bytes)
    static_paths = ui.install(app)
    if settings.token is not None:
        # Added last, so it runs first: no body of an unauthenticated request is read. The docs
        # and the dashboard's files stay readable (a browser cannot send the header for them);
        # they hold no data.
        open_paths = {health.PATH, app.openapi_url, *static_paths}
        app.add_middleware(BearerToken, token=settings.token, open_paths=open_paths - {None})

    @app.exception_handler(RequestValidationError)
    async def _invalid(_request: Request, exc: RequestValidationError) -> JSONResponse:
        return JSONResponse(status_code=422, content={"detail": validation_details(exc.errors())})

    @app.exception_handler(OperationalError)
    async def _database_unavailable(_request: Request, exc: OperationalError) -> JSONResponse:
        log.warning("database error: %s", exc)
        return JSONResponse(status_code=503, headers={"Retry-After": "1"},
                            content={"detail": "database busy or unreachable; retry"})

    for module in (health, primitives, predict, model, validity, skills):
        app.include_router(module.router)
    return app
