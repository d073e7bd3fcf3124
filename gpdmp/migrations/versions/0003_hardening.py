"""Hardening: skills.max_abs_weight, the largest |weight| a primitive of the skill may have.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-14
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    # Existing skills get the default limit (schemas.DEFAULT_MAX_ABS_WEIGHT).
    with op.batch_alter_table("skills") as batch:
        batch.add_column(sa.Column("max_abs_weight", sa.Float(), nullable=False,
                                   server_default="1000000"))


def downgrade() -> None:
    with op.batch_alter_table("skills") as batch:
        batch.drop_column("max_abs_weight")
