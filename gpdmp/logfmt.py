"""One log format for the whole project (service, worker, their command lines): logfmt lines.

Every record is one line of ``key=value`` pairs::

    time=2026-12-14T22:40:01.123Z level=info logger=gpdmp.service.repository event=insert
    skill=ball-in-cup primitive=12 source=learned K=12 orders=y:2,z:0 version=12 ms=8.4
    fit_ms=5.1 request_id=4f0c2e1d9b8a4c6e8f1a2b3c4d5e6f70

(one line in the log; wrapped here). Why logfmt: a line per event stays greppable as it is
(``grep 'event=insert.*skill=ball-in-cup'``), log shippers parse it without a schema (Loki,
Vector, fluent-bit), people read it without a tool, and it needs nothing beyond the standard
library, so the service and the worker, whose images share only this base package, write the
same lines. JSON lines would parse as easily but read and grep worse.

Events are logged with :func:`event`; any other record (a library's message, a warning written
as text) keeps its text as ``msg="..."``. A value with spaces, quotes, ``=`` or control
characters is double-quoted with JSON escapes, so a record is always exactly one line (a
traceback goes into ``exc="..."``); a field whose value is None is left out. ``request_id`` is
the caller's explicit field, else the current request's (:data:`REQUEST_ID`, set by the
service's middleware for everything a request logs).
"""

from __future__ import annotations

import json
import logging
import re
import sys
import time
from contextvars import ContextVar
from typing import Any, TextIO

REQUEST_ID: ContextVar[str | None] = ContextVar("gpdmp_request_id", default=None)
LEVELS = ("critical", "error", "warning", "info", "debug")
_BARE = re.compile(r"[^\s\"=\\\x00-\x1f\x7f]+")


def value(item: Any) -> str:
    """``item`` as a logfmt value: bare when it can be, else quoted."""
    if isinstance(item, bool):
        text = "true" if item else "false"
    elif isinstance(item, float):
        text = format(item, ".6g")
    elif isinstance(item, dict):  # e.g. orders per dimension: y:2,z:0
        text = ",".join(f"{k}:{value(v)}" for k, v in item.items())
    elif isinstance(item, list | tuple):
        text = ",".join(value(v) for v in item)
    else:
        text = str(item)
    if _BARE.fullmatch(text):
        return text
    # A lone surrogate (from a client's JSON) would make the stream's encoder fail.
    text = text.encode("utf-8", "backslashreplace").decode("utf-8")
    return json.dumps(text, ensure_ascii=False)


def fields(**pairs: Any) -> str:
    return " ".join(f"{k}={value(v)}" for k, v in pairs.items() if v is not None)


def event(logger: logging.Logger, name: str, level: int = logging.INFO, **pairs: Any) -> None:
    """Log event ``name`` with ``pairs`` as its fields (in this order, after the event); the
    current request id is taken now, not when a handler formats the record (perhaps later, in
    another context)."""
    if logger.isEnabledFor(level):
        if pairs.get("request_id") is None:
            pairs["request_id"] = REQUEST_ID.get()
        logger.log(level, "%s", name, extra={"gpdmp_fields": {"event": name, **pairs}},
                   stacklevel=2)


class LogfmtFormatter(logging.Formatter):
    """``time= level= logger=`` then the event's fields (or ``msg=``), ``request_id=``, ``exc=``.

    Also renders uvicorn's access records as fields (``event=access``), so that ``serve`` writes
    one format; accepts (and ignores) the options of the formatters it replaces there.
    """

    def __init__(self, *args: Any, **_options: Any) -> None:
        super().__init__()

    def formatTime(self, record: logging.LogRecord, datefmt: str | None = None) -> str:  # noqa: N802
        stamp = time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created))
        return f"{stamp}.{int(record.msecs):03d}Z"

    def format(self, record: logging.LogRecord) -> str:
        head = {"time": self.formatTime(record), "level": record.levelname.lower(),
                "logger": record.name}
        pairs = getattr(record, "gpdmp_fields", None)
        if pairs is None and record.name == "uvicorn.access" and isinstance(record.args, tuple) \
                and len(record.args) == 5:
            client, method, path, _version, status = record.args
            pairs = {"event": "access", "client": client, "method": method, "path": path,
                     "status": status}
        if pairs is None:
            pairs = {"msg": record.getMessage()}
        if pairs.get("request_id") is None:
            pairs = {**pairs, "request_id": REQUEST_ID.get()}
        line = fields(**head, **pairs)
        if record.exc_info:
            line += " " + fields(exc=self.formatException(record.exc_info))
        return line


def handler(stream: TextIO | None = None) -> logging.Handler:
    out = logging.StreamHandler(stream or sys.stderr)
    out.setFormatter(LogfmtFormatter())
    return out


def configure(level: str = "info", stream: TextIO | None = None) -> None:
    """The command lines' logging: lines at ``level`` and above, to ``stream`` (default
    stderr, so that stdout stays the commands' output), in this format. ``debug`` is for the
    project's own ``gpdmp.*`` loggers only: other libraries' debug lines (httpx's connection
    pool: several per request) would bury them."""
    root = logging.getLogger()
    for old in list(root.handlers):
        root.removeHandler(old)
    root.addHandler(handler(stream))
    numeric = logging.getLevelName(level.upper())
    root.setLevel(max(numeric, logging.INFO))
    logging.getLogger("gpdmp").setLevel(numeric)
