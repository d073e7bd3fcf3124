"""Initial schema: skills, primitives, model versions, idempotency keys.

Revision ID: 0001
Revises:
Create Date: 2026-12-14
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

revision: str = "0001"
down_revision: str | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def _json() -> sa.types.TypeEngine:
    # Same type as service.tables.JSONType: JSONB on PostgreSQL, JSON text elsewhere.
    return sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), "postgresql")


def _created_at() -> sa.Column:
    return sa.Column("created_at", sa.DateTime(timezone=True), nullable=False)


def upgrade() -> None:
    op.create_table(
        "idempotency_keys",
        sa.Column("key", sa.String(length=200), nullable=False),
        sa.Column("endpoint", sa.String(length=64), nullable=False),
        sa.Column("request_hash", sa.String(length=64), nullable=False),
        sa.Column("status_code", sa.Integer(), nullable=False),
        sa.Column("response", _json(), nullable=False),
        _created_at(),
        sa.PrimaryKeyConstraint("key", name=op.f("pk_idempotency_keys")),
    )
    op.create_table(
        "skills",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=64), nullable=False),
        sa.Column("description", sa.Text(), nullable=False),
        sa.Column("task", _json(), nullable=False),
        sa.Column("dmp", _json(), nullable=False),
        sa.Column("selection", _json(), nullable=False),
        sa.Column("current_version", sa.Integer(), nullable=False),
        _created_at(),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_skills")),
        sa.UniqueConstraint("name", name=op.f("uq_skills_name")),
    )
    op.create_table(
        "primitives",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("skill_id", sa.Integer(), nullable=False),
        sa.Column("task", _json(), nullable=False),
        sa.Column("weights", _json(), nullable=False),
        sa.Column("source", sa.String(length=16), nullable=False),
        sa.Column("reward", sa.Float(), nullable=True),
        sa.Column("rollouts", sa.Integer(), nullable=True),
        sa.Column("job_id", sa.String(length=128), nullable=True),
        _created_at(),
        sa.Column("retracted_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("retracted_reason", sa.Text(), nullable=True),
        sa.ForeignKeyConstraint(
            ["skill_id"], ["skills.id"],
            name=op.f("fk_primitives_skill_id_skills"), ondelete="RESTRICT",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_primitives")),
    )
    op.create_index("ix_primitives_skill_id_id", "primitives", ["skill_id", "id"], unique=False)
    op.create_table(
        "model_versions",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("skill_id", sa.Integer(), nullable=False),
        sa.Column("version", sa.Integer(), nullable=False),
        sa.Column("cause", sa.String(length=16), nullable=False),
        sa.Column("primitive_id", sa.Integer(), nullable=False),
        sa.Column("primitive_ids", _json(), nullable=False),
        sa.Column("n_primitives", sa.Integer(), nullable=False),
        sa.Column("orders", _json(), nullable=True),
        sa.Column("model", _json(), nullable=True),
        sa.Column("fit", _json(), nullable=True),
        sa.Column("settings", _json(), nullable=False),
        sa.Column("task_bounds", _json(), nullable=True),
        _created_at(),
        sa.ForeignKeyConstraint(
            ["primitive_id"], ["primitives.id"],
            name=op.f("fk_model_versions_primitive_id_primitives"), ondelete="RESTRICT",
        ),
        sa.ForeignKeyConstraint(
            ["skill_id"], ["skills.id"],
            name=op.f("fk_model_versions_skill_id_skills"), ondelete="RESTRICT",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_model_versions")),
        sa.UniqueConstraint("skill_id", "version", name="uq_model_versions_skill_version"),
    )


def downgrade() -> None:
    op.drop_table("model_versions")
    op.drop_index("ix_primitives_skill_id_id", table_name="primitives")
    op.drop_table("primitives")
    op.drop_table("skills")
    op.drop_table("idempotency_keys")
