"""Command line: ``gpdmp-service migrate`` and ``gpdmp-service serve [--host H] [--port P]``."""

from __future__ import annotations

import argparse
import os
import sys

from pydantic import ValidationError

from gpdmp.service.config import Settings


def _migrate(settings: Settings) -> None:
    from gpdmp.service.db import make_engine, write_session
    from gpdmp.service.migrate import upgrade
    from gpdmp.service.skills import ensure_default_skills

    url = settings.resolved_database_url
    upgrade(url)
    engine = make_engine(url, sqlite_synchronous=settings.sqlite_synchronous)
    try:
        created = ensure_default_skills(lambda: write_session(engine))
    finally:
        engine.dispose()
    print(f"database at head: {_safe(url)}" + (f"; created skills {created}" if created else ""))


def _safe(url: str) -> str:
    from sqlalchemy.engine import make_url

    return make_url(url).render_as_string(hide_password=True)


LOG_LEVELS = ("critical", "error", "warning", "info", "debug", "trace")  # uvicorn's


def log_config(level: str) -> dict:
    """uvicorn's logging configuration in this project's format (gpdmp.logfmt): its own lines,
    the access log (``event=access``, with the request id) and the application's ``gpdmp.*``
    lines at ``level``, on stderr beside uvicorn's (the access log stays on stdout)."""
    import copy

    from uvicorn.config import LOGGING_CONFIG, TRACE_LOG_LEVEL

    config = copy.deepcopy(LOGGING_CONFIG)
    for name in config["formatters"]:
        config["formatters"][name] = {"()": "gpdmp.logfmt.LogfmtFormatter"}
    numeric = TRACE_LOG_LEVEL if level == "trace" else level.upper()
    config["loggers"]["gpdmp"] = {"handlers": ["default"], "level": numeric, "propagate": False}
    return config


def _serve(settings: Settings, workers: int, log_level: str, access_log: bool) -> int:
    import uvicorn

    from gpdmp.service.app import InsecureBind, check_bind
    from gpdmp.service.db import is_sqlite
    from gpdmp.service.limits import HeadTimeoutH11Protocol

    try:
        check_bind(settings)
    except InsecureBind as exc:
        print(f"gpdmp-service: {exc}", file=sys.stderr)
        return 2
    if is_sqlite(settings.resolved_database_url):
        # Embedded database: nothing else can run its migrations. With PostgreSQL migrating is a
        # separate deployment step, so that several servers never race to migrate.
        _migrate(settings)
    # Worker processes read the settings from the environment again.
    os.environ["GPDMP_HOST"], os.environ["GPDMP_PORT"] = settings.host, str(settings.port)
    os.environ["GPDMP_DATABASE_URL"] = settings.resolved_database_url
    os.environ["GPDMP_TIMEOUT_REQUEST_HEAD_S"] = str(settings.timeout_request_head_s)
    os.environ["GPDMP_TIMEOUT_REQUEST_BODY_S"] = str(settings.timeout_request_body_s)
    uvicorn.run("gpdmp.service.app:create_app", factory=True, host=settings.host,
                port=settings.port,
                workers=workers, log_level=log_level, access_log=access_log,
                log_config=log_config(log_level),
                # What idle, slow or too many clients may hold (service/config.py, README).
                http=HeadTimeoutH11Protocol, limit_concurrency=settings.limit_concurrency,
                timeout_keep_alive=settings.timeout_keep_alive_s, backlog=settings.backlog)
    return 0


# One BLAS thread per process: requests already run concurrently, and on a loaded 2-core machine
# OpenBLAS's spinning threads made a K = 1000 refit 96 ms instead of 7.5 ms (measured).
BLAS_ENV = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def main(argv: list[str] | None = None) -> int:
    for name in BLAS_ENV:  # before numpy is imported, here and in uvicorn's workers
        os.environ.setdefault(name, "1")
    parser = argparse.ArgumentParser(prog="gpdmp-service", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("migrate", help="run the Alembic migrations to head, create bundled skills")
    serve = sub.add_parser("serve", help="start the HTTP API (uvicorn)")
    serve.add_argument("--host", help="bind address (default GPDMP_HOST or 127.0.0.1)")
    serve.add_argument("--port", type=int, help="port (default GPDMP_PORT or 8000)")
    serve.add_argument("--workers", type=int, default=None, help="uvicorn worker processes")
    serve.add_argument("--log-level", default="info", choices=LOG_LEVELS,
                       help="uvicorn's and the service's own lines (default info)")
    serve.add_argument("--access-log", action="store_true", help="log every request")
    args = parser.parse_args(argv)

    try:
        settings = Settings()
    except ValidationError as exc:  # e.g. a blank token: refused before anything starts
        print(f"gpdmp-service: invalid setting: {exc}", file=sys.stderr)
        return 2
    if args.command == "migrate":
        _migrate(settings)
        return 0
    overrides = {k: v for k, v in (("host", args.host), ("port", args.port)) if v is not None}
    settings = settings.model_copy(update=overrides)
    return _serve(settings, args.workers or settings.workers, args.log_level, args.access_log)


if __name__ == "__main__":
    raise SystemExit(main())
