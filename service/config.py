"""Settings of the primitive database service, read from GPDMP_* environment variables."""

from __future__ import annotations

import ipaddress
from pathlib import Path

from pydantic import Field, SecretStr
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
    host: str = "127.0.0.1"
    port: int = Field(default=8000, ge=0, le=65535)
    api_token: SecretStr | None = Field(
        default=None, description="When set, every endpoint but /health needs 'Bearer <token>'."
    )
    max_body_bytes: int = Field(
        default=1_000_000, gt=0, description="Request bodies above this size are refused (422)."
    )
    max_gpr_primitives: int = Field(
        default=300, ge=1, description="method=gpr refuses model versions with more primitives "
        "(409): its fit is O(K^3) with restarts (141 s at K = 1000 here)."
    )
    sqlite_busy_timeout_ms: int = Field(default=10_000, ge=0)
    job_lease_seconds: float = Field(
        default=60.0, ge=1.0, le=86_400.0, description="A claimed job's lease; a worker that "
        "does not heartbeat within it loses the job (it is queued again).")
    job_max_attempts: int = Field(
        default=3, ge=1, le=100, description="Claims a job may have before it is dead (lease "
        "expiries and retryable failures count; a worker's hand-back does not).")
    job_reap_seconds: float = Field(
        default=5.0, gt=0, le=3600.0, description="How often the service requeues jobs whose "
        "lease expired (claims and heartbeats also do it for the rows they touch).")
    workers: int = Field(default=1, ge=1, description="uvicorn worker processes for serve.")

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
