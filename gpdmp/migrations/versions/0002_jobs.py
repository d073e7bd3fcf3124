"""Learning jobs: the queue table; primitives.job_id references a job, the old free-form
reference is kept as client_ref.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-14
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def _json() -> sa.types.TypeEngine:
    return sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), "postgresql")


def upgrade() -> None:
    op.create_table(
        "jobs",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("skill_id", sa.Integer(), nullable=False),
        sa.Column("task", _json(), nullable=False),
        sa.Column("init", sa.String(length=16), nullable=False),
        sa.Column("method", sa.String(length=16), nullable=False),
        sa.Column("seed", sa.BigInteger(), nullable=False),
        sa.Column("max_rollouts", sa.Integer(), nullable=False),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("attempts", sa.Integer(), nullable=False),
        sa.Column("max_attempts", sa.Integer(), nullable=False),
        sa.Column("worker", sa.String(length=128), nullable=True),
        sa.Column("lease_token_hash", sa.String(length=64), nullable=True),
        sa.Column("lease_expires_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("progress", _json(), nullable=True),
        sa.Column("start_version", sa.Integer(), nullable=True),
        sa.Column("primitive_id", sa.Integer(), nullable=True),
        sa.Column("model_version", sa.Integer(), nullable=True),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("finished_at", sa.DateTime(timezone=True), nullable=True),
        sa.ForeignKeyConstraint(["skill_id"], ["skills.id"],
                                name=op.f("fk_jobs_skill_id_skills"), ondelete="RESTRICT"),
        sa.ForeignKeyConstraint(["primitive_id"], ["primitives.id"],
                                name=op.f("fk_jobs_primitive_id_primitives"), ondelete="RESTRICT"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_jobs")),
    )
    op.create_index("ix_jobs_status_id", "jobs", ["status", "id"], unique=False)
    with op.batch_alter_table("primitives") as batch:
        # The free-form string some clients sent as job_id stays, under the name it really has.
        batch.alter_column("job_id", new_column_name="client_ref",
                           existing_type=sa.String(length=128), existing_nullable=True)
    # A second batch: SQLite's table copy cannot rename a column and add one of its old name
    # in one go.
    with op.batch_alter_table("primitives") as batch:
        batch.add_column(sa.Column("job_id", sa.Integer(), nullable=True))
        batch.create_foreign_key(op.f("fk_primitives_job_id_jobs"), "jobs", ["job_id"], ["id"],
                                 ondelete="RESTRICT")
        batch.create_index("ix_primitives_job_id", ["job_id"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("primitives") as batch:
        batch.drop_index("ix_primitives_job_id")
        batch.drop_constraint(op.f("fk_primitives_job_id_jobs"), type_="foreignkey")
        batch.drop_column("job_id")
    with op.batch_alter_table("primitives") as batch:
        batch.alter_column("client_ref", new_column_name="job_id",
                           existing_type=sa.String(length=128), existing_nullable=True)
    op.drop_index("ix_jobs_status_id", table_name="jobs")
    op.drop_table("jobs")
