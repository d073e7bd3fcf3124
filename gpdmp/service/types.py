"""Constrained input types of the API: every bound is checked at the edge and stated in OpenAPI.

Use these for every field, query, path or header parameter of a new endpoint (e.g. the jobs
endpoints) instead of a bare ``int`` or ``str``:

- ``DbInt`` (0 .. 2^31 - 1): any integer that is stored or compared in an INTEGER column
  (counts, keyset cursors such as ``?after=``). ``VersionNumber`` is the same from 1.
- ``RowId`` (path parameter): a row id. A well-formed integer outside 1 .. 2^31 - 1 cannot be
  an id, so call ``exists_in_db_range(value)`` and answer 404 when it is false (a non-integer
  is 422 as usual); the OpenAPI document states the bounds.
- ``SafeStr`` / ``Annotated[str, safe_text(max_length)]``: free text without NUL (PostgreSQL
  cannot store it, SQLite can: both backends must behave alike) and without lone UTF-16
  surrogates (no response could encode them); always give a length limit.
- ``SkillName``, ``ParameterName``, ``DimensionName``: identifiers with length limits.
- ``query_number(name, raw)``: a finite number from a query parameter parsed by hand.

A refused value is a 422 naming the field and the reason (gpdmp.service.errors.validation_details
never echoes what cannot be encoded).
"""

from __future__ import annotations

import math
from typing import Annotated

from fastapi import Path
from pydantic import Field, StringConstraints

from gpdmp.service.errors import invalid

# PostgreSQL's INTEGER is 32-bit (SQLite's 64-bit): the narrower backend sets the bounds.
DB_INT_MAX = 2**31 - 1

DbInt = Annotated[int, Field(ge=0, le=DB_INT_MAX)]
VersionNumber = Annotated[int, Field(ge=1, le=DB_INT_MAX)]
RowId = Annotated[int, Path(description=f"row id, 1 .. {DB_INT_MAX}; outside: 404",
                            json_schema_extra={"minimum": 1, "maximum": DB_INT_MAX})]


def exists_in_db_range(row_id: int) -> bool:
    """False for an id that no row can have (the route answers 404 without asking the DB)."""
    return 1 <= row_id <= DB_INT_MAX


# The pattern refuses NUL; matching it needs valid Unicode, so a lone surrogate is refused too
# ("unable to parse raw data as a unicode string").
NO_NUL = r"^[^\x00]*$"
SafeStr = Annotated[str, StringConstraints(pattern=NO_NUL)]


def safe_text(max_length: int) -> StringConstraints:
    """SafeStr's constraint with at most ``max_length`` characters, used as
    ``Annotated[str, safe_text(max_length)]`` (a call is no type to a type checker)."""
    return StringConstraints(pattern=NO_NUL, max_length=max_length)


SkillName = Annotated[str, StringConstraints(pattern=r"^[a-z0-9][a-z0-9_-]{0,63}$")]
ParameterName = Annotated[str, StringConstraints(pattern=r"^[a-z][a-z0-9_]{0,31}$")]
DimensionName = Annotated[str, StringConstraints(pattern=r"^[A-Za-z][A-Za-z0-9_]{0,31}$")]


def query_number(name: str, raw: str) -> float:
    """A finite number from a query parameter the route parses itself, else a 422 for it.

    ASCII only: float() also reads other scripts' digits ("\u0661" is 1.0) and "1_0".
    """
    try:
        if not raw.isascii() or "_" in raw:
            raise ValueError(raw)
        value = float(raw)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):  # NaN compares differently in SQLite and PostgreSQL
        raise invalid(("query", name), "must be a finite number", raw)
    return value
