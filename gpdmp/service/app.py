"""The FastAPI application: create_app() wires settings, engine, routes, auth and limits."""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import gc
import logging
import os
import sqlite3
import time
from contextlib import asynccontextmanager

import anyio
import anyio.to_thread
from fastapi import FastAPI
from fastapi.concurrency import run_in_threadpool
from sqlalchemy import Engine, select
from sqlalchemy.exc import SQLAlchemyError

from gpdmp.logfmt import event
from gpdmp.service import http_errors, jobs, tokens
from gpdmp.service.auth import ScopedTokens, declare_security
from gpdmp.service.caches import Caches
from gpdmp.service.campaign_loop import Loop
from gpdmp.service.config import Settings, is_loopback
from gpdmp.service.db import (
    checkpoint_wal,
    make_engine,
    read_session,
    wal_bytes,
    wal_path,
    write_session,
)
from gpdmp.service.headers import SecurityHeaders
from gpdmp.service.limits import Admission, BodySizeLimit
from gpdmp.service.migrate import check_schema
from gpdmp.service.request_id import RequestId
from gpdmp.service.responses import ResponseCache, ResponseStore
from gpdmp.service.routes import (
    RETRY_AFTER,
    campaigns,
    error,
    health,
    me,
    model,
    predict,
    primitives,
    skills,
    ui,
    validity,
)
from gpdmp.service.routes import jobs as job_routes
from gpdmp.service.skills import ensure_default_skills
from gpdmp.service.tables import Job, utcnow

log = logging.getLogger("gpdmp.service")


# Answers any operation may give beside its own (service/routes/__init__.py), in the OpenAPI
# document so that clients (generated ones, and the fuzz test) know them and their bodies; 401
# only when the service has a token (create_app). /health has its own 503 (a Health body) and
# is never guarded.
BODY_TOO_LARGE = error(413, "body larger than GPDMP_MAX_BODY_BYTES")
COMMON_RESPONSES = {
    **BODY_TOO_LARGE,
    **error(503, "database busy or unreachable; retry", headers=RETRY_AFTER),
}
UNAUTHORISED = {
    **error(401, "missing, unknown or revoked bearer token", headers={"WWW-Authenticate": {
        "description": "Bearer", "required": True, "schema": {"type": "string"}}}),
    **error(403, "the token's scope does not grant the operation's x-required-scope"),
}


class InsecureBind(RuntimeError):
    """Serving on a non-loopback address without GPDMP_API_TOKEN."""


def check_bind(settings: Settings) -> None:
    if not is_loopback(settings.host) and settings.token is None:
        raise InsecureBind(
            f"refusing to serve on {settings.host} without a token: set GPDMP_API_TOKEN "
            "(clients then send 'Authorization: Bearer <token>') or bind to 127.0.0.1"
        )


def reap_expired_leases(engine: Engine) -> int:
    """Requeue jobs whose worker stopped heartbeating; the write lock only when there are any."""
    now = utcnow()
    with read_session(engine) as session:
        expired = session.scalar(select(Job.id).where(
            Job.status == jobs.RUNNING, Job.lease_expires_at < now).limit(1))
    if expired is None:
        return 0
    with write_session(engine) as session:
        return jobs.reap(session, now=now)


async def _reaper(engine: Engine, interval: float) -> None:
    while True:
        await asyncio.sleep(interval)
        try:
            count = await run_in_threadpool(reap_expired_leases, engine)
            if count:  # each job's line is gpdmp.service.jobs' job_expire
                event(log, "reap", expired=count)
        except SQLAlchemyError as exc:  # a busy or unreachable database: try again later
            event(log, "reap_failed", logging.WARNING, error=str(exc))


async def _wal_keeper(engine: Engine, limit_bytes: int, interval: float) -> None:
    """SQLite: checkpoint the write-ahead log (TRUNCATE) whenever it holds a quarter of its
    limit, so that it stays below the limit under any load (gpdmp.service.db.checkpoint_wal)."""
    while True:
        await asyncio.sleep(interval)
        size = wal_bytes(engine)
        if size < limit_bytes // 4:
            continue
        try:
            busy, frames, done = await run_in_threadpool(checkpoint_wal, engine)
            event(log, "wal_checkpoint", logging.WARNING if busy else logging.INFO,
                  bytes=size, busy=busy, frames=frames, checkpointed=done)
        except sqlite3.Error as exc:  # e.g. the file went away: try again later
            event(log, "wal_checkpoint_failed", logging.WARNING, error=str(exc))


def _rss_mb() -> float | None:
    try:
        with open("/proc/self/statm") as fh:
            return round(int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20, 1)
    except (OSError, ValueError, IndexError):  # not Linux
        return None


def _trim() -> None:
    """Collect garbage and hand the C heap's free memory back to the system (glibc's
    ``malloc_trim``; elsewhere only the collection)."""
    before = _rss_mb()
    gc.collect()
    if _LIBC is not None:
        _LIBC.malloc_trim(0)
    event(log, "memory_trim", rss_mb_before=before, rss_mb=_rss_mb())


_LIBC = None
with contextlib.suppress(OSError, AttributeError):  # not glibc: nothing to trim
    _LIBC = ctypes.CDLL("libc.so.6")
    _LIBC.malloc_trim.argtypes = [ctypes.c_size_t]
    _LIBC.mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
M_ARENA_MAX = -8  # glibc's mallopt parameter


def limit_arenas(n: int = 2) -> None:
    """At most ``n`` malloc arenas (glibc; before the worker threads start): by default glibc
    gives each of up to 8 x cores threads an arena of its own, whose freed memory stays there."""
    if _LIBC is not None:
        _LIBC.mallopt(M_ARENA_MAX, n)


async def _memory_keeper(interval: float = 10.0, idle_share: float = 0.05) -> None:
    """Once the process goes idle (below ``idle_share`` of a core over ``interval`` s), trim
    its heap once: freed memory otherwise stays with the allocator's arenas after a load
    (issue 19: RSS 568 MB 40 s after a load that began at 184 MB)."""
    last, trimmed = time.process_time(), True
    while True:
        await asyncio.sleep(interval)
        now = time.process_time()
        busy, last = now - last > idle_share * interval, now
        if busy:
            trimmed = False
        elif not trimmed:
            await run_in_threadpool(_trim)
            trimmed, last = True, time.process_time()


def create_app(settings: Settings | None = None, engine: Engine | None = None) -> FastAPI:
    """The application; ``engine`` defaults to one for ``settings.resolved_database_url``."""
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        check_bind(settings)
        limit_arenas()
        # Every endpoint that touches the database is sync, so it runs in this thread pool, and
        # requests beyond queue for a thread. The connection pool has one connection per thread
        # beyond those the read sessions may hold (gpdmp.service.db._get_read_session): no thread
        # ever waits for a connection that only a queued request could give back.
        anyio.to_thread.current_default_thread_limiter().total_tokens = settings.threads
        app.state.read_sessions = anyio.Semaphore(settings.read_sessions)
        own_engine = engine is None
        app.state.engine = engine or make_engine(
            settings.resolved_database_url, busy_timeout_ms=settings.sqlite_busy_timeout_ms,
            max_connections=settings.threads + settings.read_sessions + health.THREADS,
            pool_timeout_s=settings.pool_timeout_s, sqlite_synchronous=settings.sqlite_synchronous,
            wal_limit_bytes=settings.sqlite_wal_limit_bytes)
        app.state.health_limiter = anyio.CapacityLimiter(health.THREADS)
        try:
            check_schema(app.state.engine)
            tokens.refuse_open_with_tokens(app.state.engine, settings.token)
            created = ensure_default_skills(lambda: write_session(app.state.engine))
            if created:
                event(log, "skills_created", skills=created)
            # Campaigns whose planning a stop interrupted go on from the database.
            caches = app.state.caches
            planning = Loop(caches.specs, caches.stacks, caches.predictors,
                            settings.job_max_attempts)
            with write_session(app.state.engine) as session:
                running = planning.reconcile(session, utcnow())
            if running:
                event(log, "campaigns_reconciled", running=running)
            tasks = [asyncio.create_task(_reaper(app.state.engine, settings.job_reap_seconds)),
                     asyncio.create_task(_memory_keeper())]
            if wal_path(app.state.engine) is not None:
                tasks.append(asyncio.create_task(_wal_keeper(
                    app.state.engine, settings.sqlite_wal_limit_bytes,
                    settings.sqlite_checkpoint_seconds)))
            try:
                yield
            finally:
                for task in tasks:
                    task.cancel()
                    with contextlib.suppress(asyncio.CancelledError):
                        await task
        finally:
            app.state.caches.predictors.close()
            if own_engine:
                app.state.engine.dispose()

    app = FastAPI(
        title="gpdmp primitive database",
        description="Learned movement primitives per task; the global model "
        "(Hazara & Kyrki 2017) is refitted and reselected on every change.",
        version="0.1.0",
        lifespan=lifespan,
        # /docs is served by routes.ui with local Swagger UI assets (the default loads them from
        # a CDN); ReDoc would need a CDN too and is not served.
        docs_url=None,
        redoc_url=None,
    )
    app.state.settings = settings
    # Keyed by database ids, so owned by this application (its database), never shared with
    # another one in the process; the routes get it as a dependency (gpdmp.service.caches).
    app.state.caches = Caches.from_settings(settings)
    # Inside the body limit (added first, runs after it): a request queues for a place only
    # once its body is received, and a refused body never queues.
    app.add_middleware(Admission, capacity=settings.threads, wait_s=settings.overload_wait_s,
                       reads_beside_writes=settings.reads_beside_writes)
    app.add_middleware(BodySizeLimit, max_bytes=settings.max_body_bytes)
    # Outside the admission queue (a cached answer needs no place), inside the token check (a
    # request reaches a cached answer only with a token that may read it).
    app.state.responses = ResponseStore(settings.response_cache_bytes)
    app.add_middleware(ResponseCache, fastapi_app=app, store=app.state.responses)
    static_paths = ui.install(app)
    if settings.token is not None:
        # Added last, so it runs first: no body of an unauthenticated request is read. The docs
        # and the dashboard's files stay readable (a browser cannot send the header for them);
        # they hold no data. Each operation's scope: its route's needs(...) (gpdmp.service.auth).
        open_paths = {p for p in (app.openapi_url, *static_paths) if p is not None}
        app.add_middleware(ScopedTokens, fastapi_app=app, token=settings.token,
                           open_paths=open_paths, lookup=tokens.lookup,
                           cache_seconds=settings.token_cache_seconds)
        declare_security(app)
    # CSP, nosniff, no framing, on every answer (401s and 413s included).
    app.add_middleware(SecurityHeaders, page_prefixes=(ui.UI_PATH, ui.DOCS_PATH))
    # Added after everything, so it runs before everything: every answer (a 401 or a 413 of the
    # middlewares above included) carries X-Request-ID, and every line logged for it.
    app.add_middleware(RequestId)

    http_errors.install(app)

    # /health is never guarded and answers its own 503; the body limit runs before it too.
    app.include_router(health.router, responses=BODY_TOO_LARGE)
    common = {**COMMON_RESPONSES, **(UNAUTHORISED if settings.token else {})}
    for module in (primitives, predict, model, validity, skills, job_routes, me, campaigns):
        app.include_router(module.router, responses=common)
    return app
