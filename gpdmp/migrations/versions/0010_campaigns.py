"""Campaigns: a task range a skill must cover, the steps the service chose to cover it, and the
job kind that validates a model version on held-out draws.

- ``campaigns``: skill, range (``task_range``: per task parameter [lo, hi]), plan, the fixed plan's
  tasks, budget (rollouts), seed, workers (jobs at once), per-job exploration cap, validation
  trials, status (``ck_campaigns_status``), the latest coverage and the version it belongs to.
- ``campaign_steps``: in order (``position``) per campaign, each one job (learn or validate), the
  task chosen, its score and reason, the rollouts it spent by kind and the coverage after it.
- ``jobs.kind`` (``learn`` for every existing job) and ``jobs.params`` (a validation's version,
  tasks, trials and held-out stream); ``validity_evaluations.job_id``: the validation job that
  posted it (null for evaluations posted by hand).

Revision ID: 0010
Revises: 0009
Create Date: 2026-12-17
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

revision: str = "0010"
down_revision: str | None = "0009"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

# As this revision knows them (a migration is a record of its day: no import of today's lists).
STATUSES = ("running", "done", "exhausted", "cancelled", "failed")
KINDS = ("learn", "validate")
JSON = sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), "postgresql")
TIME = sa.DateTime(timezone=True)


def _in(values: tuple[str, ...]) -> str:
    return ", ".join(repr(v) for v in values)


def upgrade() -> None:
    op.create_table(
        "campaigns",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("skill_id", sa.Integer(), nullable=False),
        sa.Column("task_range", JSON, nullable=False),
        sa.Column("plan", sa.String(length=16), nullable=False),
        sa.Column("tasks", JSON, nullable=True),
        sa.Column("budget", sa.Integer(), nullable=False),
        sa.Column("seed", sa.BigInteger(), nullable=False),
        sa.Column("workers", sa.Integer(), nullable=False),
        sa.Column("max_rollouts", sa.Integer(), nullable=False),
        sa.Column("trials", sa.Integer(), nullable=False),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column("coverage", JSON, nullable=True),
        sa.Column("coverage_version", sa.Integer(), nullable=True),
        sa.Column("created_at", TIME, nullable=False),
        sa.Column("updated_at", TIME, nullable=False),
        sa.Column("finished_at", TIME, nullable=True),
        sa.CheckConstraint(f"status IN ({_in(STATUSES)})", name=op.f("ck_campaigns_status")),
        sa.ForeignKeyConstraint(["skill_id"], ["skills.id"],
                                name=op.f("fk_campaigns_skill_id_skills"), ondelete="RESTRICT"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_campaigns")),
    )
    op.create_index("ix_campaigns_status_id", "campaigns", ["status", "id"], unique=False)
    with op.batch_alter_table("jobs") as batch:
        batch.add_column(sa.Column("kind", sa.String(length=16), nullable=False,
                                   server_default="learn"))
        batch.add_column(sa.Column("params", JSON, nullable=True))
        batch.create_check_constraint(op.f("ck_jobs_kind"), f"kind IN ({_in(KINDS)})")
    op.create_table(
        "campaign_steps",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("campaign_id", sa.Integer(), nullable=False),
        sa.Column("position", sa.Integer(), nullable=False),
        sa.Column("kind", sa.String(length=16), nullable=False),
        sa.Column("task", JSON, nullable=True),
        sa.Column("job_id", sa.Integer(), nullable=False),
        sa.Column("score", sa.Float(), nullable=True),
        sa.Column("reason", sa.Text(), nullable=False),
        sa.Column("rollouts", JSON, nullable=True),
        sa.Column("version", sa.Integer(), nullable=True),
        sa.Column("coverage", JSON, nullable=True),
        sa.Column("created_at", TIME, nullable=False),
        sa.Column("finished_at", TIME, nullable=True),
        sa.CheckConstraint(f"kind IN ({_in(KINDS)})", name=op.f("ck_campaign_steps_kind")),
        sa.ForeignKeyConstraint(["campaign_id"], ["campaigns.id"],
                                name=op.f("fk_campaign_steps_campaign_id_campaigns"),
                                ondelete="RESTRICT"),
        sa.ForeignKeyConstraint(["job_id"], ["jobs.id"],
                                name=op.f("fk_campaign_steps_job_id_jobs"), ondelete="RESTRICT"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_campaign_steps")),
        sa.UniqueConstraint("campaign_id", "position", name="uq_campaign_steps_position"),
        sa.UniqueConstraint("job_id", name=op.f("uq_campaign_steps_job_id")),
    )
    with op.batch_alter_table("validity_evaluations") as batch:
        batch.add_column(sa.Column("job_id", sa.Integer(), nullable=True))
        batch.create_foreign_key(op.f("fk_validity_evaluations_job_id_jobs"), "jobs",
                                 ["job_id"], ["id"], ondelete="RESTRICT")
        batch.create_unique_constraint(op.f("uq_validity_evaluations_job_id"), ["job_id"])


def downgrade() -> None:
    # Validation jobs exist only at this revision: the jobs of before never had them. Checked
    # before anything changes.
    jobs = sa.table("jobs", sa.column("kind", sa.String()))
    if op.get_bind().execute(sa.select(sa.func.count()).select_from(jobs)
                             .where(jobs.c.kind != "learn")).scalar():
        raise RuntimeError("validation jobs exist: the revision before 0010 cannot hold them; "
                           "delete them first")
    with op.batch_alter_table("validity_evaluations") as batch:
        batch.drop_constraint(op.f("uq_validity_evaluations_job_id"), type_="unique")
        batch.drop_constraint(op.f("fk_validity_evaluations_job_id_jobs"), type_="foreignkey")
        batch.drop_column("job_id")
    op.drop_table("campaign_steps")
    with op.batch_alter_table("jobs") as batch:
        batch.drop_constraint(op.f("ck_jobs_kind"), type_="check")
        batch.drop_column("params")
        batch.drop_column("kind")
    op.drop_index("ix_campaigns_status_id", table_name="campaigns")
    op.drop_table("campaigns")
