"""Constrained input types of the API: every bound is checked at the edge and stated in OpenAPI.

Use these for every field, query, path or header parameter of a new endpoint (e.g. the jobs
endpoints) instead of a bare ``int`` or ``str``:

- ``DbInt`` (0 .. 2^31 - 1): any integer that is stored or compared in an INTEGER column
  (counts, keyset cursors such as ``?after=``). ``VersionNumber`` is the same from 1.
- ``RowId`` (path parameter): a row id. A well-formed integer outside 1 .. 2^31 - 1 cannot be
  an id: the lookup (``in_db_range``, used by gpdmp.service.repository.row_by_id) answers 404
  for it without asking the database (a non-integer is 422 as usual); the OpenAPI document
  states the bounds.
- ``SafeStr`` / ``Annotated[str, safe_text(max_length)]``: free text without NUL (PostgreSQL
  cannot store it, SQLite can: both backends must behave alike) and without lone UTF-16
  surrogates (no response could encode them); always give a length limit.
- ``SkillName``, ``ParameterName``, ``DimensionName``, ``AliasName``: identifiers with length
  limits.
- ``query_number(name, raw)``: a finite number from a query parameter parsed by hand.

A refused value is a 422 naming the field and the reason (gpdmp.service.http_errors never
echoes what cannot be encoded).
"""

from __future__ import annotations

import math
from typing import Annotated

from fastapi import Path
from pydantic import Field, StringConstraints

from gpdmp.service.errors import Invalid, NotFound

# PostgreSQL's INTEGER is 32-bit (SQLite's 64-bit): the narrower backend sets the bounds.
DB_INT_MAX = 2**31 - 1

DbInt = Annotated[int, Field(ge=0, le=DB_INT_MAX)]
VersionNumber = Annotated[int, Field(ge=1, le=DB_INT_MAX)]
RowId = Annotated[int, Path(description=f"row id, 1 .. {DB_INT_MAX}; outside: 404",
                            json_schema_extra={"minimum": 1, "maximum": DB_INT_MAX})]


def exists_in_db_range(row_id: int) -> bool:
    """False for an id that no row can have (no need to ask the database)."""
    return 1 <= row_id <= DB_INT_MAX


def in_db_range(row_id: int, missing: NotFound) -> int:
    """``row_id``, or ``missing`` raised (404) for an id outside the INTEGER range, which no row
    can have (PostgreSQL would refuse to compare it with an INTEGER column: a 500)."""
    if not exists_in_db_range(row_id):
        raise missing
    return row_id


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
# A model alias (``production``, ``lab-2``): the skill name's alphabet and length.
AliasName = Annotated[str, StringConstraints(pattern=r"^[a-z0-9][a-z0-9_-]{0,63}$")]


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
        raise Invalid(("query", name), "must be a finite number", raw)
    return value


def encodable(text: str) -> str:
    """``text`` with lone surrogates written as escapes (\\udc80): UTF-8 can encode the rest."""
    try:
        text.encode("utf-8")
        return text
    except UnicodeEncodeError:
        return text.encode("utf-8", "backslashreplace").decode("utf-8")


def encodable_json(value: object) -> object:
    """``encodable`` through a JSON value: every string (keys included) made encodable. Rows
    stored before the edge refused lone surrogates (issue 8) must not make a whole answer
    unencodable: such text is shown escaped."""
    if isinstance(value, str):
        return encodable(value)
    if isinstance(value, list):
        return [encodable_json(v) for v in value]
    if isinstance(value, dict):
        return {encodable(k): encodable_json(v) for k, v in value.items()}
    return value
