"""The API tokens in the database: created (shown once), listed, revoked, looked up by hash.

A token is ``gpdmp_`` + 32 random bytes (URL-safe base64, 256 bits); the table keeps its SHA-256
only. A fast unsalted hash is enough for a token of that entropy: nobody can search 2^256
candidates, which is the attack bcrypt or argon2 slow down for low-entropy passwords. And a
fast hash is what makes the lookup one indexed query: bcrypt's per-row salt would mean trying
every row's hash, at ~100 ms of CPU each, per request (a lever for anyone sending wrong tokens).
"""

from __future__ import annotations

import datetime as dt
import re
import secrets

from sqlalchemy import Engine, func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from gpdmp.service.auth import SCOPES, TOKEN_FORMAT, Identity, digest
from gpdmp.service.db import read_session
from gpdmp.service.tables import ApiToken, utcnow

PREFIX = "gpdmp_"  # recognisable in a leaked config or a secret scanner's rules
NAME = re.compile(r"^[a-z0-9][a-z0-9._-]{0,63}$")
NAME_RULE = ("1-64 characters: lowercase letters, digits, '.', '_', '-', starting with a letter "
             "or digit")


class TokenError(ValueError):
    """A refused token operation (a duplicate or unknown name, a bad scope); the message says
    which."""


def new_token() -> str:
    return PREFIX + secrets.token_urlsafe(32)


def create(session: Session, name: str, scope: str, *, now: dt.datetime | None = None,
           token: str | None = None) -> str:
    """Store a new token named ``name`` with ``scope``; return the token (the only time it is
    seen: only its hash is stored). ``token``: that one instead of a new one (`register`)."""
    if not NAME.match(name):
        raise TokenError(f"bad token name {name!r}: {NAME_RULE}")
    if scope not in SCOPES:
        raise TokenError(f"bad scope {scope!r}: one of {', '.join(SCOPES)}")
    existing = session.scalar(select(ApiToken).where(ApiToken.name == name))
    if existing is not None:
        state = "revoked" if existing.revoked_at else "active"
        raise TokenError(f"a token named '{name}' exists ({state}); names are never reused: "
                         "choose another")
    token = token or new_token()
    session.add(ApiToken(name=name, scope=scope, token_hash=digest(token),
                         created_at=now or utcnow()))
    try:
        session.commit()
    except IntegrityError:  # the same name created at the same moment elsewhere
        session.rollback()
        raise TokenError(f"a token named '{name}' exists; choose another") from None
    return token


def register(session: Session, name: str, scope: str, token: str, *,
             now: dt.datetime | None = None) -> bool:
    """Store ``token`` (a secret chosen outside, e.g. a deployment's .env) as the token named
    ``name`` with ``scope``; True if stored now, False if exactly this token is stored under
    that name and scope already (so a deployment's start-up step may run it every time).
    TokenError for a token not of the form `new_token` makes (the service looks up no other:
    gpdmp.service.auth.TOKEN_FORMAT), a bad name or scope, or a name taken by another token,
    another scope or a revoked one (names are never reused)."""
    if not TOKEN_FORMAT.fullmatch(token.encode()):
        raise TokenError(f"a registered token must look like the ones gpdmp makes: {PREFIX} and "
                         "43 URL-safe characters, e.g. python3 -c 'import secrets; "
                         f"print(\"{PREFIX}\" + secrets.token_urlsafe(32))'")
    existing = session.scalar(select(ApiToken).where(ApiToken.name == name))
    if existing is not None and existing.revoked_at is None and existing.scope == scope \
            and secrets.compare_digest(existing.token_hash, digest(token)):
        return False
    create(session, name, scope, now=now, token=token)
    return True


def revoke(session: Session, name: str, *, now: dt.datetime | None = None) -> ApiToken:
    """Revoke the token named ``name`` (again: nothing changes); return its row."""
    row = session.scalar(select(ApiToken).where(ApiToken.name == name))
    if row is None:
        raise TokenError(f"no token named '{name}' (gpdmp-service token list shows them)")
    if row.revoked_at is None:
        row.revoked_at = now or utcnow()
        session.commit()
    return row


def list_tokens(session: Session) -> list[ApiToken]:
    return list(session.scalars(select(ApiToken).order_by(ApiToken.id)))


def lookup(engine: Engine, token_hash: str) -> Identity | None:
    """The identity of an unrevoked token with this hash, else None (blocking: in a thread)."""
    with read_session(engine) as session:
        row = session.execute(select(ApiToken.name, ApiToken.scope).where(
            ApiToken.token_hash == token_hash, ApiToken.revoked_at.is_(None))).first()
    return None if row is None else Identity(row.name, row.scope)


def active_count(session: Session) -> int:
    return session.scalar(select(func.count()).select_from(ApiToken)
                          .where(ApiToken.revoked_at.is_(None))) or 0


class OpenWithTokens(RuntimeError):
    """The database holds active tokens but the service has no GPDMP_API_TOKEN."""


def refuse_open_with_tokens(engine: Engine, bootstrap: str | None) -> None:
    """Without GPDMP_API_TOKEN the service checks no token at all; a database that holds active
    tokens was meant to be guarded, so refuse to start open rather than ignore them."""
    if bootstrap is not None:
        return
    with read_session(engine) as session:
        count = active_count(session)
    if count:
        raise OpenWithTokens(
            f"the database holds {count} active API token(s) but GPDMP_API_TOKEN is not set, so "
            "the service would check none of them: set GPDMP_API_TOKEN (the bootstrap admin "
            "token), or revoke them (gpdmp-service token revoke NAME)")
