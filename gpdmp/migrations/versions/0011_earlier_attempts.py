"""The rollouts of a job's earlier attempts: ``jobs.earlier_rollouts`` and
``jobs.earlier_check_rollouts`` (0 for every existing job; a reclaimed or released job's next
claim adds the last attempt's reported rollouts, so a campaign counts every trial its robot ran).

Revision ID: 0011
Revises: 0010
Create Date: 2026-12-17
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0011"
down_revision: str | None = "0010"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("jobs") as batch:
        batch.add_column(sa.Column("earlier_rollouts", sa.Integer(), nullable=False,
                                   server_default="0"))
        batch.add_column(sa.Column("earlier_check_rollouts", sa.Integer(), nullable=False,
                                   server_default="0"))


def downgrade() -> None:
    with op.batch_alter_table("jobs") as batch:
        batch.drop_column("earlier_check_rollouts")
        batch.drop_column("earlier_rollouts")
