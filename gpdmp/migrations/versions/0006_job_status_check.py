"""Job status: the database refuses a status outside the queue's (a CHECK constraint).

``jobs.status`` must be one of gpdmp.constants.JOB_STATUSES (``ck_jobs_status``). A database
holding a job with any other status is not migrated: the upgrade stops before changing
anything and names the jobs (such a row could only have been written by hand).

Model versions are not rewritten: their ``selection_result`` from before (without ``orders``
and ``choices``) is read by gpdmp.selection.SelectionResult.from_dict as it is, since both
follow from its criterion table.

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-17
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0006"
down_revision: str | None = "0005"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

# The statuses as this revision knows them (gpdmp.constants.JOB_STATUSES at the time): a
# migration is a record of its day, so it does not import today's list.
STATUSES = ("queued", "running", "done", "failed", "dead", "cancelled")
NAME = "ck_jobs_status"


def upgrade() -> None:
    jobs = sa.table("jobs", sa.column("id", sa.Integer()), sa.column("status", sa.String()))
    bad = op.get_bind().execute(sa.select(jobs.c.id, jobs.c.status)
                                .where(jobs.c.status.not_in(STATUSES))
                                .order_by(jobs.c.id).limit(10)).all()
    if bad:
        raise RuntimeError(
            f"jobs with a status outside {list(STATUSES)}: "
            f"{', '.join(f'{i} ({s!r})' for i, s in bad)}; fix or delete them, then migrate")
    with op.batch_alter_table("jobs") as batch:
        batch.create_check_constraint(
            op.f(NAME), f"status IN ({', '.join(repr(s) for s in STATUSES)})")


def downgrade() -> None:
    with op.batch_alter_table("jobs") as batch:
        batch.drop_constraint(op.f(NAME), type_="check")
