"""Answers of database reads kept until the database changes (SQLite): a cached ``GET /predict``
is answered on the event loop, without a thread, a session or the prediction.

An answer of a path in ``CACHED_PATHS`` is a function of the database alone: the same request
gets the same bytes until something commits. SQLite says when that happens: ``PRAGMA
data_version`` on a connection of its own changes whenever any other connection, of this
process or another, has committed (about 5 us, no lock: WAL readers never wait). So an answer
is stored under the generation read *before* the request ran and served only while the
generation still reads the same; the first request after a commit finds a new generation,
drops every entry and computes again. A client that saw its write answered reads it back
(the write committed before the next generation was read), and an answer can reflect a commit
only if that commit landed while it was being computed, i.e. during the request.

Nothing is cached on PostgreSQL, on an in-memory SQLite database, or when the budget is 0: no
generation is known there, and every request is computed (the answers are the same).

Only 200 answers are kept (errors and a baseline's 503 "being fitted" never); the middleware
sits behind the token check (gpdmp.service.auth), so a request reaches the cache only with a
token that may read, and every cached path needs just that (``READ``). Entries are counted in
bytes, least recently used evicted first. Everything here runs on the event loop.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable

from sqlalchemy import Engine

from gpdmp.service.db import LoopConnection, sqlite_file

# Read answers that depend on nothing but the database (no clock, no token, no randomness).
# /skills/{name}/suggest is not one (it plans), nor are /jobs and /campaigns (leases and the
# planner change with time), nor /me (the token).
CACHED_PATHS = ("/predict", "/primitives", "/model", "/skills")
# The key in an ASGI scope's ``state`` of the generation a cacheable request read before it ran
# (absent when none is known): an endpoint may reuse what it read under the same generation
# (gpdmp.service.caches.CurrentVersions).
GENERATION = "gpdmp_generation"
_NOT_CACHED = ("/suggest",)
ENTRY_OVERHEAD = 256  # bytes counted per entry beside its body (key, headers, bookkeeping)


class DataVersion:
    """The database's generation: (connection epoch, ``PRAGMA data_version``) of a connection of
    its own (`LoopConnection`); None when it cannot be read (then nothing is served from the
    cache). A reopened connection counts data_version from scratch, hence the epoch."""

    def __init__(self, database: str) -> None:
        self.connection = LoopConnection(database)

    def __call__(self) -> tuple[int, int] | None:
        row = self.connection.read("PRAGMA data_version")
        return None if row is None else (self.connection.opened, row[0])

    def close(self) -> None:
        self.connection.close()


def generation_of(engine: Engine) -> Callable[[], Hashable | None] | None:
    """The generation source of a database, or None when there is none (PostgreSQL, memory)."""
    database = sqlite_file(engine)
    return None if database is None else DataVersion(database)


Entry = tuple[int, list[tuple[bytes, bytes]], bytes]  # status, headers, body


class ResponseStore:
    """The entries of one generation, at most ``max_bytes`` (LRU), and the hit counts."""

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = max_bytes
        self.generation: Hashable | None = None
        self._entries: OrderedDict[tuple[str, bytes], Entry] = OrderedDict()
        self.nbytes = 0
        self.hits = self.misses = 0

    def __len__(self) -> int:
        return len(self._entries)

    def enter(self, generation: Hashable) -> None:
        """The generation a request read: a new one drops every entry of the last."""
        if generation != self.generation:
            self._entries.clear()
            self.nbytes = 0
            self.generation = generation

    def get(self, key: tuple[str, bytes]) -> Entry | None:
        entry = self._entries.get(key)
        if entry is None:
            self.misses += 1
            return None
        self._entries.move_to_end(key)
        self.hits += 1
        return entry

    def put(self, generation: Hashable, key: tuple[str, bytes], entry: Entry) -> None:
        """Keep an answer computed under ``generation``, unless a later one was seen meanwhile
        (its entries must not mix with this older answer) or it alone exceeds the budget."""
        size = _size(key, entry)
        if generation != self.generation or size > self.max_bytes:
            return
        old = self._entries.pop(key, None)
        if old is not None:
            self.nbytes -= _size(key, old)
        self._entries[key] = entry
        self.nbytes += size
        while self.nbytes > self.max_bytes:
            evicted_key, evicted = self._entries.popitem(last=False)
            self.nbytes -= _size(evicted_key, evicted)


def _size(key: tuple[str, bytes], entry: Entry) -> int:
    return len(key[0]) + len(key[1]) + len(entry[2]) + ENTRY_OVERHEAD


def cacheable(method: str, path: str) -> bool:
    return (method == "GET" and path.startswith(CACHED_PATHS)
            and not path.endswith(_NOT_CACHED))


class ResponseCache:
    """ASGI middleware serving ``store``'s answers of the cacheable reads (see the module).

    ``fastapi_app``'s engine is read at the first request (the lifespan creates it)."""

    def __init__(self, app, fastapi_app, store: ResponseStore) -> None:
        self.app = app
        self.fastapi_app = fastapi_app
        self.store = store
        self._generation: Callable[[], Hashable | None] | None = None
        self._resolved = False

    def _current(self) -> Hashable | None:
        if not self._resolved:
            self._generation = generation_of(self.fastapi_app.state.engine)
            self._resolved = True
        return None if self._generation is None else self._generation()

    async def __call__(self, scope, receive, send) -> None:
        if (scope["type"] != "http" or self.store.max_bytes <= 0
                or not cacheable(scope["method"], scope["path"])):
            await self.app(scope, receive, send)
            return
        generation = self._current()
        if generation is None:
            await self.app(scope, receive, send)
            return
        self.store.enter(generation)
        scope.setdefault("state", {})[GENERATION] = generation
        key = (scope["path"], scope["query_string"])
        entry = self.store.get(key)
        if entry is not None:
            status, headers, body = entry
            # A copy: a middleware outside that appended to the list would change the entry.
            await send({"type": "http.response.start", "status": status,
                        "headers": list(headers)})
            await send({"type": "http.response.body", "body": body})
            return
        start: dict | None = None
        chunks: list[bytes] = []
        complete = False

        async def capture(message) -> None:
            nonlocal start, complete
            if message["type"] == "http.response.start":
                start = message
            elif message["type"] == "http.response.body":
                chunks.append(message.get("body", b""))
                complete = not message.get("more_body", False)
            await send(message)

        await self.app(scope, receive, capture)
        if start is not None and start["status"] == 200 and complete:
            self.store.put(generation, key,
                           (200, list(start.get("headers", ())), b"".join(chunks)))
