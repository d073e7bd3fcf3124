"""Model versions store their change only; a skill's sufficient statistics in their own table.

- ``model_versions.primitive_ids`` (every primitive a version was fitted on) is dropped: 551
  versions of 479 primitives took 8.4 MB of a 9.3 MB database, growing as K^2 (issue 19). A
  version's membership is what its change (``cause``, ``primitive_id``) and those of the
  versions before it give: the primitives inserted by versions 1..v minus those retracted by
  them, ascending (gpdmp.service.repository.members).
- ``sufficient_stats``: one row per skill, the statistics of its current primitives
  (gpdmp.stats.SufficientStats.to_bytes) and the version they describe. Created empty: the
  service builds a skill's row from its primitives at its next insert or retraction.

The upgrade first replays every skill's changes and compares the membership they give with
each version's stored list; a database where any differ (only a hand-written row could do it)
is not migrated: the upgrade stops before changing anything and names the versions. So the
upgrade loses nothing, and the downgrade writes back exactly the lists that were dropped.

SQLite keeps the freed pages for reuse; ``VACUUM`` returns them to the file system.

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-17
"""

from __future__ import annotations

import bisect
from collections.abc import Iterable, Iterator, Sequence
from typing import Any

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

revision: str = "0007"
down_revision: str | None = "0006"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def _json() -> sa.types.TypeEngine:
    # Same type as service.tables.JSONType: JSONB on PostgreSQL, JSON text elsewhere.
    return sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), "postgresql")


def _versions(with_ids: bool) -> sa.TableClause:
    columns: list[sa.ColumnClause[Any]] = [
        sa.column("id", sa.Integer()), sa.column("skill_id", sa.Integer()),
        sa.column("version", sa.Integer()), sa.column("cause", sa.String()),
        sa.column("primitive_id", sa.Integer())]
    if with_ids:
        columns.append(sa.column("primitive_ids", _json()))
    return sa.table("model_versions", *columns)


def _replay(rows: Iterable[Any]) -> Iterator[tuple[Any, list[int]]]:
    """Per row (ordered by skill, version) the membership its change leaves: ascending ids."""
    skill, members = None, list[int]()
    for row in rows:
        if row.skill_id != skill:
            skill, members = row.skill_id, []
        at = bisect.bisect_left(members, row.primitive_id)
        present = at < len(members) and members[at] == row.primitive_id
        if row.cause == "insert" and not present:
            members.insert(at, row.primitive_id)
        elif row.cause == "retract" and present:
            del members[at]
        yield row, list(members)


def upgrade() -> None:
    connection = op.get_bind()
    versions = _versions(with_ids=True)
    # Streamed: before this revision the lists hold K^2 ids in all.
    rows = connection.execute(
        sa.select(versions).order_by(versions.c.skill_id, versions.c.version)
        .execution_options(yield_per=500))
    bad = [f"skill {row.skill_id} version {row.version}" for row, members in _replay(rows)
           if list(row.primitive_ids) != members]
    if bad:
        raise RuntimeError(
            f"model versions whose primitive_ids are not what the inserts and retractions "
            f"before them give: {', '.join(bad[:10])}{' ...' if len(bad) > 10 else ''}; "
            "nothing was changed")
    # recreate="never": SQLite (>= 3.35) drops a column in place; copying model_versions
    # would have to rewrite every table that references it.
    with op.batch_alter_table("model_versions", recreate="never") as batch:
        batch.drop_column("primitive_ids")
    op.create_table(
        "sufficient_stats",
        sa.Column("skill_id", sa.Integer(), nullable=False),
        sa.Column("version", sa.Integer(), nullable=False),
        sa.Column("data", sa.LargeBinary(), nullable=False),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["skill_id"], ["skills.id"],
                                name=op.f("fk_sufficient_stats_skill_id_skills"),
                                ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("skill_id", name=op.f("pk_sufficient_stats")),
    )


def downgrade() -> None:
    op.drop_table("sufficient_stats")
    with op.batch_alter_table("model_versions", recreate="never") as batch:
        batch.add_column(sa.Column("primitive_ids", _json(), nullable=True))
    connection = op.get_bind()
    versions = _versions(with_ids=True)
    rows = connection.execute(
        sa.select(_versions(with_ids=False))
        .order_by(versions.c.skill_id, versions.c.version)).all()
    for row, members in _replay(rows):
        connection.execute(versions.update().where(versions.c.id == row.id)
                           .values(primitive_ids=members))
    # 0006 had the column NOT NULL; SQLite can only say so by copying the table (batch mode).
    with op.batch_alter_table("model_versions") as batch:
        batch.alter_column("primitive_ids", existing_type=_json(), nullable=False)
