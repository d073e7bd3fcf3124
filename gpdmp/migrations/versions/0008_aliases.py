"""Model aliases and the robot's limits of a skill; a job may start from an alias.

- ``model_aliases``: a name per skill pinning one model version (gpdmp.service.aliases), unique
  per skill.
- ``skills.safety``: the robot's limits (gpdmp.safety.RobotLimits as JSON; null: none declared).
  The bundled skills ``ball-in-cup`` and ``throw`` get the limits of their definitions in
  assets/skills/ when their DMP dimensions are the bundled ones (a skill of that name defined
  otherwise is left without limits); the values are written here as they were on the day, a
  migration being a record of its day.
- ``jobs.alias``: the alias whose pinned version predicts a job's start.

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-17
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

revision: str = "0008"
down_revision: str | None = "0007"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

# The bundled skills' limits as assets/skills/*.json hold them at this revision (their
# "description" says where each number comes from).
BUNDLED: dict[str, dict[str, Any]] = {
    "ball-in-cup": {"velocity": {"y": 2.0, "z": 2.0}, "acceleration": {"y": 30.0, "z": 30.0},
                    "jerk": {"y": 1000.0, "z": 1000.0},
                    "workspace": {"y": [-0.43, 0.47], "z": [-0.38, 0.37]}},
    "throw": {"velocity": {"x": 4.0, "z": 4.0}, "acceleration": {"x": 60.0, "z": 60.0},
              "jerk": {"x": 4000.0, "z": 4000.0},
              "workspace": {"x": [-0.35, 0.42], "z": [-0.36, 0.42]}},
}


def _json() -> sa.types.TypeEngine:
    # Same type as service.tables.JSONType: JSONB on PostgreSQL, JSON text elsewhere.
    return sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), "postgresql")


def upgrade() -> None:
    op.create_table(
        "model_aliases",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("skill_id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=64), nullable=False),
        sa.Column("version", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["skill_id"], ["skills.id"],
                                name=op.f("fk_model_aliases_skill_id_skills"),
                                ondelete="RESTRICT"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_model_aliases")),
        sa.UniqueConstraint("skill_id", "name", name="uq_model_aliases_skill_name"),
    )
    with op.batch_alter_table("skills") as batch:
        batch.add_column(sa.Column("safety", _json(), nullable=True))
    with op.batch_alter_table("jobs") as batch:
        batch.add_column(sa.Column("alias", sa.String(length=64), nullable=True))
    skills = sa.table("skills", sa.column("id", sa.Integer()), sa.column("name", sa.String()),
                      sa.column("dmp", _json()), sa.column("safety", _json()))
    bind = op.get_bind()
    for row in bind.execute(sa.select(skills.c.id, skills.c.name, skills.c.dmp)
                            .where(skills.c.name.in_(sorted(BUNDLED)))).all():
        limits = BUNDLED[row.name]
        if sorted(row.dmp.get("dims", [])) == sorted(limits["velocity"]):
            bind.execute(skills.update().where(skills.c.id == row.id).values(safety=limits))


def downgrade() -> None:
    with op.batch_alter_table("jobs") as batch:
        batch.drop_column("alias")
    with op.batch_alter_table("skills") as batch:
        batch.drop_column("safety")
    op.drop_table("model_aliases")
