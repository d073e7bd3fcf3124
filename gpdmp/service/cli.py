"""Command line: ``gpdmp-service migrate``, ``gpdmp-service serve [--host H] [--port P]`` and
``gpdmp-service token create|list|revoke`` (API tokens with scopes, in the database)."""

from __future__ import annotations

import argparse
import os
import sys

from pydantic import ValidationError

from gpdmp.constants import SCOPES
from gpdmp.service.config import Settings


class DatabaseNotReady(RuntimeError):
    """The database cannot be served: unreachable, or not migrated; the message says the fix."""


def _unreachable(url: str, exc: Exception) -> DatabaseNotReady:
    from sqlalchemy.exc import DBAPIError

    # The driver's own first line ("connection to server at ... failed: Connection refused"),
    # not SQLAlchemy's wrapper with its link, nor a traceback.
    reason = str(exc.orig if isinstance(exc, DBAPIError) and exc.orig else exc)
    reason = reason.strip().splitlines()[0] if reason.strip() else type(exc).__name__
    return DatabaseNotReady(f"cannot reach the database at {_safe(url)}: {reason} (start it, "
                            "or set GPDMP_DATABASE_URL to one that answers)")


def check_database(settings: Settings) -> None:
    """Refuse, before uvicorn starts, a database that does not answer or is not at the
    migrations' head (DatabaseNotReady with the fix); the app's start-up checks the same."""
    from sqlalchemy.exc import SQLAlchemyError

    from gpdmp.service.db import make_engine
    from gpdmp.service.migrate import check_schema

    url = settings.resolved_database_url
    engine = make_engine(url, sqlite_synchronous=settings.sqlite_synchronous)
    try:
        check_schema(engine)
    except SQLAlchemyError as exc:
        raise _unreachable(url, exc) from None
    except RuntimeError as exc:  # check_schema's "at revision X, needs Y: run migrate"
        raise DatabaseNotReady(f"{exc} (database {_safe(url)})") from None
    finally:
        engine.dispose()


def _not_ready(settings: Settings, exc: Exception) -> int:
    """One line on stderr for a database that cannot be served or migrated; exit code 2."""
    if isinstance(exc, OSError):  # e.g. a data directory that cannot be created
        exc = DatabaseNotReady(
            f"cannot create the database {_safe(settings.resolved_database_url)}: "
            f"{exc.strerror or exc}: {exc.filename} (set GPDMP_DATA_DIR or GPDMP_DATABASE_URL)")
    print(f"gpdmp-service: {exc}", file=sys.stderr)
    return 2


def _migrate(settings: Settings) -> None:
    from sqlalchemy.exc import SQLAlchemyError

    from gpdmp.service.db import make_engine, write_session
    from gpdmp.service.migrate import upgrade
    from gpdmp.service.skills import ensure_default_skills

    url = settings.resolved_database_url
    try:
        upgrade(url)
    except SQLAlchemyError as exc:
        raise _unreachable(url, exc) from None
    engine = make_engine(url, sqlite_synchronous=settings.sqlite_synchronous)
    try:
        created = ensure_default_skills(lambda: write_session(engine))
    finally:
        engine.dispose()
    print(f"database at head: {_safe(url)}" + (f"; created skills {created}" if created else ""))


def _safe(url: str) -> str:
    from sqlalchemy.engine import make_url

    return make_url(url).render_as_string(hide_password=True)


def _token(settings: Settings, args: argparse.Namespace) -> int:
    """create / list / revoke on the database of GPDMP_DATABASE_URL (migrated first)."""
    from sqlalchemy.exc import SQLAlchemyError

    from gpdmp.service import tokens
    from gpdmp.service.auth import GRANTS
    from gpdmp.service.db import make_engine, read_session, write_session
    from gpdmp.service.migrate import check_schema

    url = settings.resolved_database_url
    engine = make_engine(url, sqlite_synchronous=settings.sqlite_synchronous)
    try:
        check_schema(engine)
        if args.token_command == "create" and args.from_env:
            secret = os.environ.get(args.from_env)
            if not secret:
                raise tokens.TokenError(f"--from-env {args.from_env}: the variable is not set "
                                        "(or empty)")
            with write_session(engine) as session:
                stored = tokens.register(session, args.name, args.scope, secret)
            print(f"token '{args.name}' with scope {args.scope} from ${args.from_env}: "
                  + ("stored" if stored else "stored already, nothing to do"))
        elif args.token_command == "create":
            with write_session(engine) as session:
                token = tokens.create(session, args.name, args.scope)
            grants = ", ".join(s for s in SCOPES if s in GRANTS[args.scope])
            print(f"created token '{args.name}' with scope {args.scope} (grants {grants}); it "
                  "is shown only now, keep it:", file=sys.stderr)
            print(token)  # alone on stdout, for scripts
            if settings.token is None:
                print("note: GPDMP_API_TOKEN is not set here; the service checks tokens only "
                      "when it is, and refuses to start without it while tokens exist",
                      file=sys.stderr)
        elif args.token_command == "revoke":
            with write_session(engine) as session:
                row = tokens.revoke(session, args.name)
            print(f"token '{row.name}' revoked at {row.revoked_at:%Y-%m-%d %H:%M:%S} UTC "
                  f"(servers refuse it within GPDMP_TOKEN_CACHE_SECONDS = "
                  f"{settings.token_cache_seconds:g} s)")
        else:
            with read_session(engine) as session:
                rows = tokens.list_tokens(session)
            print(f"{'name':<24} {'scope':<7} {'created (UTC)':<20} revoked (UTC)")
            for row in rows:
                revoked = f"{row.revoked_at:%Y-%m-%d %H:%M:%S}" if row.revoked_at else "-"
                print(f"{row.name:<24} {row.scope:<7} {row.created_at:%Y-%m-%d %H:%M:%S}  "
                      f"{revoked}")
        return 0
    except tokens.TokenError as exc:
        print(f"gpdmp-service token: {exc}", file=sys.stderr)
        return 1
    except RuntimeError as exc:  # not migrated (check_schema says what to run)
        print(f"gpdmp-service token: {exc}", file=sys.stderr)
        return 1
    except SQLAlchemyError as exc:
        print(f"gpdmp-service token: database {_safe(url)} unusable: {exc.__class__.__name__}: "
              f"{exc.args[0] if exc.args else exc}", file=sys.stderr)
        return 1
    finally:
        engine.dispose()


def _open_with_tokens(settings: Settings) -> str | None:
    """The start-up refusal of tokens in the database without GPDMP_API_TOKEN, as one line
    before uvicorn starts (the application checks it again; an unmigrated database is its
    to report)."""
    if settings.token is not None:
        return None
    from sqlalchemy.exc import SQLAlchemyError

    from gpdmp.service import tokens
    from gpdmp.service.db import make_engine

    engine = make_engine(settings.resolved_database_url)
    try:
        tokens.refuse_open_with_tokens(engine, None)
    except tokens.OpenWithTokens as exc:
        return str(exc)
    except SQLAlchemyError:  # e.g. not migrated: the application says what to run
        return None
    finally:
        engine.dispose()
    return None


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
    try:
        if is_sqlite(settings.resolved_database_url):
            # Embedded database: nothing else can run its migrations. With PostgreSQL migrating
            # is a separate deployment step, so that several servers never race to migrate.
            _migrate(settings)
        else:
            check_database(settings)
    except (DatabaseNotReady, OSError) as exc:
        return _not_ready(settings, exc)
    refused = _open_with_tokens(settings)
    if refused:
        print(f"gpdmp-service: {refused}", file=sys.stderr)
        return 2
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


def settings_help() -> str:
    """Every setting of the service as ``GPDMP_NAME`` with its default and description, read
    from the Settings model itself (so the list cannot drift from what is read)."""
    import textwrap

    lines = ["environment variables (every setting of gpdmp.service.config.Settings):"]
    prefix = Settings.model_config.get("env_prefix", "")
    for name, field in Settings.model_fields.items():
        default = field.get_default(call_default_factory=True)
        default = "unset" if default is None else default
        lines.append(f"  {prefix}{name.upper()} (default {default})")
        lines += textwrap.wrap(field.description or "", width=76, initial_indent="      ",
                               subsequent_indent="      ")
    return "\n".join(lines)


def _parser() -> argparse.ArgumentParser:
    from gpdmp.version import add_version

    parser = argparse.ArgumentParser(prog="gpdmp-service", description=__doc__)
    add_version(parser)
    sub = parser.add_subparsers(dest="command", required=True)
    migrate = sub.add_parser(
        "migrate", help="run the Alembic migrations to head, create bundled skills",
        description="Run the Alembic migrations to head on GPDMP_DATABASE_URL (default: the "
                    "SQLite file in GPDMP_DATA_DIR) and create the bundled skills.")
    add_version(migrate)
    serve = sub.add_parser(
        "serve", help="start the HTTP API (uvicorn)",
        description="Start the HTTP API (uvicorn). On SQLite the database is migrated first; "
                    "on PostgreSQL it must already be (`gpdmp-service migrate`).",
        epilog=settings_help(), formatter_class=argparse.RawDescriptionHelpFormatter)
    add_version(serve)
    serve.add_argument("--host", help="bind address (default GPDMP_HOST or 127.0.0.1)")
    serve.add_argument("--port", type=int, help="port (default GPDMP_PORT or 8000)")
    serve.add_argument("--workers", type=int, default=None,
                       help="uvicorn worker processes (default GPDMP_WORKERS or 1)")
    serve.add_argument("--log-level", default="info", choices=LOG_LEVELS,
                       help="uvicorn's and the service's own lines (default info)")
    serve.add_argument("--access-log", action="store_true", help="log every request")
    token = sub.add_parser("token", help="API tokens with scopes (stored hashed in the database)")
    add_version(token)
    token_sub = token.add_subparsers(dest="token_command", required=True)
    create = token_sub.add_parser("create", help="make a token; prints it once (stdout)")
    add_version(create)
    create.add_argument("--name", required=True, help="unique name, e.g. robot-3 (never reused)")
    create.add_argument("--scope", required=True, choices=SCOPES,
                        help="read: GETs; worker: the job protocol and validity posts; write: "
                        "primitives and jobs; admin: everything (skills, retractions, tokens)")
    create.add_argument("--from-env", metavar="VAR",
                        help="store the token held in environment variable VAR (made outside, "
                        "e.g. in a deployment's .env, in the form gpdmp makes: gpdmp_ + "
                        "secrets.token_urlsafe(32)) instead of making one; nothing is "
                        "printed, and a rerun with the same token, name and scope changes "
                        "nothing (a start-up step may run it every time)")
    add_version(token_sub.add_parser("list", help="every token: name, scope, created, revoked"))
    revoke = token_sub.add_parser("revoke", help="revoke a token by name")
    add_version(revoke)
    revoke.add_argument("name", help="the token's name")
    return parser


def main(argv: list[str] | None = None) -> int:
    for name in BLAS_ENV:  # before numpy is imported, here and in uvicorn's workers
        os.environ.setdefault(name, "1")
    args = _parser().parse_args(argv)

    try:
        settings = Settings()
    except ValidationError as exc:  # e.g. a blank token: refused before anything starts
        print(f"gpdmp-service: invalid setting: {exc}", file=sys.stderr)
        return 2
    if args.command == "migrate":
        try:
            _migrate(settings)
        except (DatabaseNotReady, OSError) as exc:
            return _not_ready(settings, exc)
        return 0
    if args.command == "token":
        return _token(settings, args)
    overrides = {k: v for k, v in (("host", args.host), ("port", args.port)) if v is not None}
    settings = settings.model_copy(update=overrides)
    return _serve(settings, args.workers or settings.workers, args.log_level, args.access_log)


if __name__ == "__main__":
    raise SystemExit(main())
