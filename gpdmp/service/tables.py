"""ORM tables: skills, primitives (immutable; retracted, never deleted), model versions, keys,
learning jobs, validity evaluations, API tokens, campaigns and their steps.

Named tables, not models: "model" in this project means the global model only (docs/glossary.md).

Rows name their skill as the API does: ``skill`` is the skill's name (read-only, loaded with the
row by a subquery on the skill's primary key, correlated only to the row's own table: a query
that joins skills keeps its own), so the answer models of
gpdmp.service.schemas are read from a row with ``model_validate(row, from_attributes=True)``.
"""

from __future__ import annotations

import datetime as dt
from typing import Any

from sqlalchemy import (
    JSON,
    BigInteger,
    CheckConstraint,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    MetaData,
    String,
    Text,
    UniqueConstraint,
    select,
)
from sqlalchemy.dialects.postgresql import JSONB
from sqlalchemy.orm import DeclarativeBase, Mapped, column_property, mapped_column
from sqlalchemy.types import TypeDecorator

from gpdmp.constants import (
    CAMPAIGN_STATUSES,
    JOB_KINDS,
    JOB_STATUSES,
    SCOPES,
    CampaignStatus,
    JobKind,
    JobStatus,
)

# JSONB on PostgreSQL (indexable, compact), JSON text elsewhere.
JSONType = JSON().with_variant(JSONB(), "postgresql")

# Stable constraint names so that Alembic batch mode on SQLite can find them again.
NAMING = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


def utcnow() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


class UTCDateTime(TypeDecorator):
    """Timezone-aware UTC datetimes on every backend (SQLite stores them without an offset)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: dt.datetime | None, dialect) -> dt.datetime | None:
        if value is not None and value.tzinfo is not None:
            value = value.astimezone(dt.UTC)
        return value

    def process_result_value(self, value: dt.datetime | None, dialect) -> dt.datetime | None:
        if value is not None and value.tzinfo is None:
            value = value.replace(tzinfo=dt.UTC)
        return value


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING)


class Skill(Base):
    """A skill: its task parameters, DMP configuration and selection settings."""

    __tablename__ = "skills"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    description: Mapped[str] = mapped_column(Text, default="")
    # [{"name": "length", "unit": "m", "size": 1, "nominal": [lo, hi], "limits": [lo, hi]}, ...]
    parameters: Mapped[list[dict[str, Any]]] = mapped_column(JSONType)
    dmp: Mapped[dict[str, Any]] = mapped_column(JSONType)  # gpdmp.dmp.DMPConfig.to_dict()
    selection: Mapped[dict[str, Any]] = mapped_column(JSONType)  # SelectionSettings.to_dict()
    # Largest |weight| a primitive may have (schemas.SkillCreate.max_abs_weight).
    max_abs_weight: Mapped[float] = mapped_column(Float, default=1e6, server_default="1000000")
    # The robot's limits (gpdmp.safety.RobotLimits.to_dict, schemas.SafetyDefinition); None:
    # the skill declares none and nothing is checked (migration 0008).
    safety: Mapped[dict[str, Any] | None] = mapped_column(JSONType, nullable=True)
    # The newest model version; bumped inside the write transaction that creates it, so readers
    # invalidate their caches with one cheap lookup.
    current_version: Mapped[int] = mapped_column(Integer, default=0)
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime(), default=utcnow)


class Primitive(Base):
    """A learned primitive: DMP weights for one task. Never updated except for its retraction."""

    __tablename__ = "primitives"
    __table_args__ = (Index("ix_primitives_skill_id_id", "skill_id", "id"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    skill_id: Mapped[int] = mapped_column(ForeignKey("skills.id", ondelete="RESTRICT"))
    task: Mapped[dict[str, Any]] = mapped_column(JSONType)  # {"length": 0.37}
    weights: Mapped[dict[str, list[float]]] = mapped_column(JSONType)  # {"y": [N], "z": [N]}
    source: Mapped[str] = mapped_column(String(16))  # demonstration | learned | manual
    reward: Mapped[float | None] = mapped_column(Float, nullable=True)
    rollouts: Mapped[int | None] = mapped_column(Integer, nullable=True)
    # The learning job that produced it (set only by POST /jobs/{id}/complete).
    job_id: Mapped[int | None] = mapped_column(
        ForeignKey("jobs.id", ondelete="RESTRICT"), nullable=True, index=True)
    # A free reference of the client's own (e.g. its run id); not interpreted.
    client_ref: Mapped[str | None] = mapped_column(String(128), nullable=True)
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime(), default=utcnow)
    retracted_at: Mapped[dt.datetime | None] = mapped_column(
        UTCDateTime(), nullable=True
    )
    retracted_reason: Mapped[str | None] = mapped_column(Text, nullable=True)
    skill: Mapped[str] = column_property(
        select(Skill.name).where(Skill.id == skill_id).correlate_except(Skill)
        .scalar_subquery())

    @property
    def retracted(self) -> bool:
        return self.retracted_at is not None


class ModelVersion(Base):
    """One fitted global model of a skill; a new one on every insert or retraction.

    A version stores its change only (``cause`` and ``primitive_id``: the primitive inserted or
    retracted), not the primitives it was fitted on: those are the primitives inserted by
    versions 1..v minus those retracted by them (gpdmp.service.repository.members). Storing
    every id made the table grow as K^2 (migration 0007)."""

    __tablename__ = "model_versions"
    __table_args__ = (
        UniqueConstraint("skill_id", "version", name="uq_model_versions_skill_version"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    skill_id: Mapped[int] = mapped_column(ForeignKey("skills.id", ondelete="RESTRICT"))
    version: Mapped[int] = mapped_column(Integer)
    cause: Mapped[str] = mapped_column(String(16))  # insert | retract
    primitive_id: Mapped[int] = mapped_column(ForeignKey("primitives.id", ondelete="RESTRICT"))
    n_primitives: Mapped[int] = mapped_column(Integer)
    orders: Mapped[dict[str, int] | None] = mapped_column(JSONType, nullable=True)
    model: Mapped[dict[str, Any] | None] = mapped_column(JSONType, nullable=True)
    # gpdmp.selection.SelectionResult: criterion, table, noise scale, n_samples
    selection_result: Mapped[dict[str, Any] | None] = mapped_column(JSONType, nullable=True)
    selection: Mapped[dict[str, Any]] = mapped_column(JSONType)  # selection settings used
    # Per task component [lo, hi] of the primitives fitted on: predictions outside extrapolate.
    task_bounds: Mapped[list[list[float]] | None] = mapped_column(JSONType, nullable=True)
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime(), default=utcnow)
    skill: Mapped[str] = column_property(
        select(Skill.name).where(Skill.id == skill_id).correlate_except(Skill)
        .scalar_subquery())


class SufficientStatsRow(Base):
    """A skill's sufficient statistics (gpdmp.stats.SufficientStats.to_bytes) as of model version
    ``version``: one row per skill, rewritten by every insert or retraction in the transaction
    that makes the version, under the skill's write lock (migration 0007).

    One row per skill rather than one per version: 58 KB (P = 1, N = 55, D = 2) per version
    would bring back the growth that storing only each version's change removes, and only the
    latest statistics are ever updated. Derived data: a row whose ``version`` is not the
    skill's current one (or no row) is rebuilt from the primitives at the next write."""

    __tablename__ = "sufficient_stats"

    skill_id: Mapped[int] = mapped_column(
        ForeignKey("skills.id", ondelete="CASCADE"), primary_key=True)
    version: Mapped[int] = mapped_column(Integer)
    data: Mapped[bytes] = mapped_column(LargeBinary)
    updated_at: Mapped[dt.datetime] = mapped_column(UTCDateTime(), default=utcnow)


class IdempotencyKey(Base):
    """The stored response of a request made with an Idempotency-Key header."""

    __tablename__ = "idempotency_keys"

    key: Mapped[str] = mapped_column(String(200), primary_key=True)
    endpoint: Mapped[str] = mapped_column(String(64))
    request_hash: Mapped[str] = mapped_column(String(64))
    status_code: Mapped[int] = mapped_column(Integer)
    response: Mapped[dict[str, Any]] = mapped_column(JSONType)
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime(), default=utcnow)


class Job(Base):
    """A queued learning job: learn the primitive of one task, claimed by one worker at a time.

    ``status`` moves only along ``gpdmp.service.jobs.TRANSITIONS``. A claim hands the worker a lease
    (a random token, stored here only as its SHA-256, and an expiry): every later call of that
    worker must present it, so a worker whose lease expired and was reclaimed cannot touch the
    job any more (fencing).
    """

    __tablename__ = "jobs"
    __table_args__ = (
        Index("ix_jobs_status_id", "status", "id"),
        # The database refuses a status outside the queue's (migration 0006).
        CheckConstraint(f"status IN ({', '.join(repr(s) for s in JOB_STATUSES)})",
                        name="status"),
        CheckConstraint(f"kind IN ({', '.join(repr(k) for k in JOB_KINDS)})", name="kind"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    skill_id: Mapped[int] = mapped_column(ForeignKey("skills.id", ondelete="RESTRICT"))
    task: Mapped[dict[str, Any]] = mapped_column(JSONType)  # {"length": 0.40}
    # learn (a primitive at ``task``) | validate (``params``: a model version at a set of tasks
    # on held-out draws; migration 0010)
    kind: Mapped[JobKind] = mapped_column(String(16), default="learn", server_default="learn")
    # validate: {"version", "method", "tasks": [task, ...], "trials", "seed": held-out stream}
    params: Mapped[dict[str, Any] | None] = mapped_column(JSONType, nullable=True)
    init: Mapped[str] = mapped_column(String(16))  # model | nearest | demonstration
    method: Mapped[str] = mapped_column(String(16))  # estimator of /predict when init = model
    # The model alias whose pinned version predicts the start (init = model only; 0008).
    alias: Mapped[str | None] = mapped_column(String(64), nullable=True)
    seed: Mapped[int] = mapped_column(BigInteger)  # learning seeds span [0, 2**32)
    max_rollouts: Mapped[int] = mapped_column(Integer)
    status: Mapped[JobStatus] = mapped_column(String(16))
    attempts: Mapped[int] = mapped_column(Integer, default=0)  # claims so far
    max_attempts: Mapped[int] = mapped_column(Integer)
    worker: Mapped[str | None] = mapped_column(String(128), nullable=True)
    lease_token_hash: Mapped[str | None] = mapped_column(String(64), nullable=True)
    lease_expires_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    # {"rollouts", "check_rollouts", "return", "best", "curve": [{"rollout", "return", "best"}]}
    progress: Mapped[dict[str, Any] | None] = mapped_column(JSONType, nullable=True)
    start_version: Mapped[int | None] = mapped_column(Integer, nullable=True)
    # What the attempts before this one rolled out by their last report (0011): a reclaimed or
    # released job learns again from scratch, but its robot ran those trials.
    earlier_rollouts: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    earlier_check_rollouts: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    # use_alter: primitives.job_id points back here (only matters for metadata.create_all).
    primitive_id: Mapped[int | None] = mapped_column(
        ForeignKey("primitives.id", ondelete="RESTRICT", use_alter=True), nullable=True)
    version: Mapped[int | None] = mapped_column(Integer, nullable=True)  # the one it produced
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime(), default=utcnow)
    updated_at: Mapped[dt.datetime] = mapped_column(UTCDateTime(), default=utcnow)
    finished_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    skill: Mapped[str] = column_property(
        select(Skill.name).where(Skill.id == skill_id).correlate_except(Skill)
        .scalar_subquery())


class ModelAlias(Base):
    """A name pinning one model version of a skill (as MLflow's registry aliases do):
    ``GET /predict?alias=production`` predicts with ``version`` until the alias is moved or
    deleted, whatever is learned meanwhile (migration 0008)."""

    __tablename__ = "model_aliases"
    __table_args__ = (UniqueConstraint("skill_id", "name", name="uq_model_aliases_skill_name"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    skill_id: Mapped[int] = mapped_column(ForeignKey("skills.id", ondelete="RESTRICT"))
    name: Mapped[str] = mapped_column(String(64))
    version: Mapped[int] = mapped_column(Integer)
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime(), default=utcnow)
    updated_at: Mapped[dt.datetime] = mapped_column(UTCDateTime(), default=utcnow)
    skill: Mapped[str] = column_property(
        select(Skill.name).where(Skill.id == skill_id).correlate_except(Skill)
        .scalar_subquery())


class ValidityEvaluation(Base):
    """Where one model version, predicting with one method, was tested valid: per task tried,
    successes out of ``trials`` perturbed rollouts (perturbations 0..trials-1 of stream ``seed``).
    Immutable, like the version it belongs to."""

    __tablename__ = "validity_evaluations"
    __table_args__ = (
        Index("ix_validity_evaluations_model_version_id", "model_version_id"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    model_version_id: Mapped[int] = mapped_column(
        ForeignKey("model_versions.id", ondelete="RESTRICT"))
    method: Mapped[str] = mapped_column(String(16))  # model | lwr | gpr | nearest
    # Held-out perturbation streams lie above the learning seeds' [0, 2**32): 64 bits.
    seed: Mapped[int] = mapped_column(BigInteger)
    # [{"task": {"length": 0.3}, "successes": 7, "trials": 10, "mean_return": 0.8}, ...]
    results: Mapped[list[dict[str, Any]]] = mapped_column(JSONType)
    # The validation job that posted it (migration 0010); null when posted by hand.
    job_id: Mapped[int | None] = mapped_column(
        ForeignKey("jobs.id", ondelete="RESTRICT"), nullable=True, unique=True)
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime(), default=utcnow)
    # The number of the model version tested, and its skill's name.
    version: Mapped[int] = column_property(
        select(ModelVersion.version).where(ModelVersion.id == model_version_id)
        .correlate_except(ModelVersion).scalar_subquery())
    skill: Mapped[str] = column_property(
        select(Skill.name).join(ModelVersion, ModelVersion.skill_id == Skill.id)
        .where(ModelVersion.id == model_version_id).correlate_except(Skill, ModelVersion)
        .scalar_subquery())


class ApiToken(Base):
    """A bearer token of the API with its scope (gpdmp.service.auth), stored as the SHA-256 of
    the token only: the token itself is shown once, when it is created (migration 0009).
    Revoked tokens stay, so a name is never reused and the list says who had access."""

    __tablename__ = "api_tokens"
    __table_args__ = (
        CheckConstraint(f"scope IN ({', '.join(repr(s) for s in SCOPES)})", name="scope"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    scope: Mapped[str] = mapped_column(String(16))
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime(), default=utcnow)
    revoked_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime(), nullable=True)


class Campaign(Base):
    """A task range a skill must cover: the service chooses, queues and validates its steps
    (gpdmp.service.campaigns) until the coverage contains the range (``done``) or the budget
    of rollouts is spent (``exhausted``). ``status`` running is the only state that plans."""

    __tablename__ = "campaigns"
    __table_args__ = (
        Index("ix_campaigns_status_id", "status", "id"),
        CheckConstraint(f"status IN ({', '.join(repr(s) for s in CAMPAIGN_STATUSES)})",
                        name="status"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    skill_id: Mapped[int] = mapped_column(ForeignKey("skills.id", ondelete="RESTRICT"))
    # {"length": [0.30, 0.45]}: per task parameter (component), the closed range to cover
    task_range: Mapped[dict[str, Any]] = mapped_column(JSONType)
    plan: Mapped[str] = mapped_column(String(16))  # active | grid | fixed
    tasks: Mapped[list[dict[str, Any]] | None] = mapped_column(JSONType, nullable=True)  # fixed
    budget: Mapped[int] = mapped_column(Integer)  # rollouts of every kind
    seed: Mapped[int] = mapped_column(BigInteger)
    workers: Mapped[int] = mapped_column(Integer)  # jobs at once
    max_rollouts: Mapped[int] = mapped_column(Integer)  # exploration cap of each learn job
    trials: Mapped[int] = mapped_column(Integer)  # held-out rollouts per validated task
    status: Mapped[CampaignStatus] = mapped_column(String(16))
    error: Mapped[str | None] = mapped_column(Text, nullable=True)  # why it ended so
    # The latest validation's coverage (gpdmp.campaign.coverage) and the version it tested.
    coverage: Mapped[dict[str, Any] | None] = mapped_column(JSONType, nullable=True)
    coverage_version: Mapped[int | None] = mapped_column(Integer, nullable=True)
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime(), default=utcnow)
    updated_at: Mapped[dt.datetime] = mapped_column(UTCDateTime(), default=utcnow)
    finished_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    skill: Mapped[str] = column_property(
        select(Skill.name).where(Skill.id == skill_id).correlate_except(Skill)
        .scalar_subquery())


class CampaignStep(Base):
    """One step of a campaign: the job queued for it, why it was chosen, and (once the job has
    ended) the rollouts it spent by kind and the campaign's coverage after it."""

    __tablename__ = "campaign_steps"
    __table_args__ = (
        UniqueConstraint("campaign_id", "position", name="uq_campaign_steps_position"),
        CheckConstraint(f"kind IN ({', '.join(repr(k) for k in JOB_KINDS)})", name="kind"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    campaign_id: Mapped[int] = mapped_column(ForeignKey("campaigns.id", ondelete="RESTRICT"))
    position: Mapped[int] = mapped_column(Integer)  # 1, 2, ... in the order chosen
    kind: Mapped[JobKind] = mapped_column(String(16))
    task: Mapped[dict[str, Any] | None] = mapped_column(JSONType, nullable=True)
    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="RESTRICT"), unique=True)
    score: Mapped[float | None] = mapped_column(Float, nullable=True)
    reason: Mapped[str] = mapped_column(Text)
    # {"exploration", "stop_test", "validation"}: set when its job has ended
    rollouts: Mapped[dict[str, int] | None] = mapped_column(JSONType, nullable=True)
    version: Mapped[int | None] = mapped_column(Integer, nullable=True)  # made or validated
    coverage: Mapped[dict[str, Any] | None] = mapped_column(JSONType, nullable=True)
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime(), default=utcnow)
    finished_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime(), nullable=True)
