"""Names: one name per concept (issue 11).

- ``skills.task`` -> ``skills.parameters`` (the skill's declared task parameters), and in each
  parameter dict the keys ``valid`` -> ``nominal`` (the nominal range, informational) and
  ``range`` -> ``limits`` (the hard input limits);
- ``model_versions.settings`` -> ``model_versions.selection`` (the selection settings used);
- ``model_versions.fit`` -> ``model_versions.selection_result`` (orders' criterion table, noise
  scale: gpdmp.selection.SelectionResult);
- ``jobs.model_version`` -> ``jobs.version`` (the number of the model version its primitive
  produced; ``model_version`` is the version object in the API).

Stored idempotency-key responses (``idempotency_keys.response``) are left as they were sent:
a replay returns exactly the response of the original request, old field names included.

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-14
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

revision: str = "0005"
down_revision: str | None = "0004"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

# Keys inside each task parameter dict of skills.parameters: old -> new.
PARAMETER_KEYS = {"valid": "nominal", "range": "limits"}


def _json() -> sa.types.TypeEngine:
    # Same type as service.tables.JSONType: JSONB on PostgreSQL, JSON text elsewhere.
    return sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), "postgresql")


def _rename_columns(table: str, renames: dict[str, str], types: dict[str, sa.types.TypeEngine],
                    nullable: dict[str, bool]) -> None:
    # Batch mode as in the other migrations, but never the table copy: SQLite (>= 3.25) renames
    # a column in place and rewrites the references to it, so no table has to be copied.
    with op.batch_alter_table(table, recreate="never") as batch:
        for old, new in renames.items():
            batch.alter_column(old, new_column_name=new, existing_type=types[old],
                               existing_nullable=nullable[old])


def _rewrite_parameters(keys: dict[str, str]) -> None:
    """Rename the keys of every task parameter dict in skills.parameters (other keys kept)."""
    skills = sa.table("skills", sa.column("id", sa.Integer()), sa.column("parameters", _json()))
    connection = op.get_bind()
    rows = connection.execute(sa.select(skills.c.id, skills.c.parameters)).all()
    for skill_id, parameters in rows:
        renamed = [{keys.get(k, k): v for k, v in p.items()} for p in parameters]
        if renamed != parameters:
            connection.execute(skills.update().where(skills.c.id == skill_id)
                               .values(parameters=renamed))


def upgrade() -> None:
    _rename_columns("skills", {"task": "parameters"}, {"task": _json()}, {"task": False})
    _rewrite_parameters(PARAMETER_KEYS)
    _rename_columns("model_versions", {"settings": "selection", "fit": "selection_result"},
                    {"settings": _json(), "fit": _json()}, {"settings": False, "fit": True})
    _rename_columns("jobs", {"model_version": "version"}, {"model_version": sa.Integer()},
                    {"model_version": True})


def downgrade() -> None:
    _rename_columns("jobs", {"version": "model_version"}, {"version": sa.Integer()},
                    {"version": True})
    _rename_columns("model_versions", {"selection": "settings", "selection_result": "fit"},
                    {"selection": _json(), "selection_result": _json()},
                    {"selection": False, "selection_result": True})
    _rewrite_parameters({new: old for old, new in PARAMETER_KEYS.items()})
    _rename_columns("skills", {"parameters": "task"}, {"parameters": _json()},
                    {"parameters": False})
