"""Settings of the primitive database service, read from GPDMP_* environment variables."""

from __future__ import annotations

import ipaddress
from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """Every setting of the service in one place (environment prefix ``GPDMP_``)."""

    model_config = SettingsConfigDict(env_prefix="GPDMP_", extra="ignore")

    data_dir: Path = Field(
        default=Path("data"),
        description="Directory of the default SQLite file (relative paths are taken from the cwd).",
    )
    database_url: str | None = Field(
        default=None,
        description="SQLAlchemy URL; default sqlite:///<data_dir>/gpdmp.sqlite3. "
        "PostgreSQL: postgresql+psycopg://user@host:5432/db",
    )
    host: str = Field(default="127.0.0.1", description="Address serve binds to (a "
                      "non-loopback one needs GPDMP_API_TOKEN).")
    port: int = Field(default=8000, ge=0, le=65535, description="Port serve listens on.")
    api_token: SecretStr | None = Field(
        default=None, description="When set, every endpoint but /health needs 'Bearer <token>': "
        "this token (scope admin) or one made by `gpdmp-service token create`. Unset: the "
        "service needs no token (and refuses to start while the database holds active ones)."
    )
    token_cache_seconds: float = Field(
        default=5.0, ge=0, le=3600.0, description="How long a server keeps a database token's "
        "lookup (also 'unknown'): a revoked token is refused by every server within this time.")
    max_body_bytes: int = Field(
        default=1_000_000, gt=0, description="Request bodies above this size are refused (413)."
    )
    max_gpr_primitives: int = Field(
        default=300, ge=1, description="method=gpr refuses model versions with more primitives "
        "(409): its fit is O(K^3) with restarts (141 s at K = 1000 here)."
    )
    stack_cache_bytes: int = Field(
        default=256 * 2**20, ge=0, description="Per process: stacked primitive weights kept "
        "for refits and baselines (least recently used evicted first).")
    predictor_cache_bytes: int = Field(
        default=256 * 2**20, ge=0, description="Per process: fitted predictors (the model's V; "
        "a baseline's training data) kept for /predict (least recently used evicted first).")
    baseline_fit_share: float = Field(
        default=0.25, gt=0, le=1, description="Per baseline method (nearest, lwr, gpr): the "
        "share of time its fitting thread may fit; after a fit of d s the next starts no "
        "sooner than d (1 / share - 1) s later (requests meanwhile: 503 with Retry-After).")
    response_cache_bytes: int = Field(
        default=32 * 2**20, ge=0, description="Per process, SQLite only: answers of reads "
        "(/predict, /primitives, /model, /skills) kept until the database next changes, "
        "served without recomputing (gpdmp.service.responses); 0 turns it off.")
    sqlite_busy_timeout_ms: int = Field(
        default=10_000, ge=0, description="SQLite: how long a write waits for the database "
        "lock before it fails (503).")
    job_lease_seconds: float = Field(
        default=60.0, ge=1.0, le=86_400.0, description="A claimed job's lease; a worker that "
        "does not heartbeat within it loses the job (it is queued again).")
    job_max_attempts: int = Field(
        default=3, ge=1, le=100, description="Claims a job may have before it is dead (lease "
        "expiries and retryable failures count; a worker's hand-back does not).")
    job_reap_seconds: float = Field(
        default=5.0, gt=0, le=3600.0, description="How often the service requeues jobs whose "
        "lease expired (claims and heartbeats also do it for the rows they touch).")
    sqlite_synchronous: Literal["FULL", "NORMAL"] = Field(
        default="FULL", description="FULL: every acknowledged write survives power loss (an "
        "fsync per commit). NORMAL: consistent after a crash, the last commits may be lost.")
    sqlite_wal_limit_bytes: int = Field(
        default=64 * 2**20, ge=2**20, description="SQLite: the write-ahead log is truncated to "
        "this size after a checkpoint (journal_size_limit), and the service checkpoints it "
        "(TRUNCATE) whenever it holds a quarter of it, so readers that always overlap cannot "
        "make it grow without bound.")
    sqlite_checkpoint_seconds: float = Field(
        default=1.0, gt=0, le=3600.0, description="SQLite: how often the service looks at the "
        "write-ahead log's size (a stat call; the checkpoint only when it is due).")
    threads: int = Field(
        default=32, ge=1, le=1000, description="Worker threads per process running the "
        "endpoints (every database access happens in one).")
    read_sessions: int = Field(
        default=16, ge=1, le=1000, description="Read sessions alive at once per process; more "
        "requests queue. The connection pool holds threads + read_sessions + 2 (/health) "
        "connections, 10 of them kept open when idle.")
    reads_beside_writes: int = Field(
        default=2, ge=1, le=1000, description="While a write (any method but GET, HEAD, "
        "OPTIONS) is in progress, at most this many reads start beside it; writes are admitted "
        "before waiting reads. Under saturation this gives writes the CPU they need (SQLite "
        "runs one at a time) without starving reads.")
    pool_timeout_s: float = Field(
        default=10.0, gt=0, description="A request waiting this long for a database connection "
        "gets 503 with Retry-After instead of hanging.")
    overload_wait_s: float = Field(
        default=2.0, gt=0, le=600.0, description="The longest a request waits for capacity "
        "(a place among `threads` requests in progress, a read session, SQLite's write lock, "
        "a baseline's fit) before it gets 503 with Retry-After: overload sheds instead of "
        "queueing. /health never waits for it.")
    workers: int = Field(default=1, ge=1, description="uvicorn worker processes for serve.")
    # HTTP limits of `serve` (uvicorn); every one bounds what idle or slow clients can hold.
    limit_concurrency: int = Field(
        default=1000, ge=1, description="Connections plus requests in flight per process "
        "beyond which uvicorn answers 503 at once (bounds memory and file descriptors).")
    timeout_keep_alive_s: int = Field(
        default=5, ge=1, description="An idle keep-alive connection is closed after this.")
    timeout_request_head_s: float = Field(
        default=10.0, gt=0, description="A connection that has not sent a complete request "
        "head this long after opening (or after its last response) is closed (slowloris).")
    timeout_request_body_s: float = Field(
        default=10.0, gt=0, description="A request whose body is not complete this long after "
        "its head (a trickled body, a Content-Length longer than what is sent) gets 408 and "
        "its connection is closed; with the head's timeout it bounds a whole request.")
    backlog: int = Field(default=2048, ge=1, description="Pending TCP connections queued.")

    @field_validator("api_token")
    @classmethod
    def _sendable(cls, value: SecretStr | None) -> SecretStr | None:
        # HTTP strips the whitespace around a header value, so a client could never send such a
        # token: refuse it at start instead of locking everyone out. Empty means "no token".
        token = value.get_secret_value() if value is not None else ""
        if token and (token != token.strip()
                      or any(not 0x20 <= ord(c) < 0x7f for c in token)):
            raise ValueError("GPDMP_API_TOKEN must be printable ASCII without leading or "
                             "trailing whitespace (a blank token can never be sent)")
        return value

    @property
    def resolved_database_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'gpdmp.sqlite3').resolve()}"

    @property
    def token(self) -> str | None:
        value = self.api_token.get_secret_value() if self.api_token else ""
        return value or None


def is_loopback(host: str) -> bool:
    """True if ``host`` only accepts connections from this machine."""
    if host in ("localhost", "localhost.localdomain"):
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False
