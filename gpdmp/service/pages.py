"""Keyset pagination, one way for every list: ``?after=<cursor>&limit=N`` -> items and
``next_after``.

A page is the rows whose key (an id, or a version number) is above the cursor, in key order, at
most ``limit`` of them; ``next_after`` is the last one's key when more follow, else None. Unlike
offsets, a keyset page is stable under concurrent inserts: nothing is skipped or repeated.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, TypeVar

from sqlalchemy import Select
from sqlalchemy.orm import InstrumentedAttribute, Session

T = TypeVar("T")


@dataclass(frozen=True)
class Page:
    """Which page: keys above ``after`` (None: from the start), at most ``limit`` rows."""

    after: int | None
    limit: int


def keyset(session: Session, query: Select[T], key: InstrumentedAttribute[Any],
           page: Page, *, columns: bool = False) -> tuple[list[T], int | None]:
    """(the page's rows of ``query``, ``next_after``), ordered by ``key``: one entity per row,
    or with ``columns`` the selected columns as a row (``key`` among them)."""
    if page.after is not None:
        query = query.where(key > page.after)
    query = query.order_by(key).limit(page.limit + 1)
    rows: list[Any] = list(session.execute(query) if columns else session.scalars(query))
    more = len(rows) > page.limit
    rows = rows[:page.limit]
    return rows, getattr(rows[-1], key.key) if more else None
