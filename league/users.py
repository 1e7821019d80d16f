"""Users and their API tokens.

A token is `vsss_` + 43 url-safe characters (256 random bits from `secrets`). The database
keeps its sha256 only, so a leaked database does not leak working tokens; the token itself is
shown once, when it is issued (`vsss users create NAME` prints it).
"""

from __future__ import annotations

import hashlib
import re
import secrets

from sqlalchemy import select
from sqlalchemy.orm import Session

from league.models import ApiToken, User, utcnow

TOKEN_PREFIX = "vsss_"
USER_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


class UserError(ValueError):
    """A user that cannot be created (bad or taken name) or found."""


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def create_user(session: Session, name: str, *, admin: bool = False) -> tuple[User, str]:
    """A new user and their first token (the only time the token is visible)."""
    if not USER_NAME.fullmatch(name):
        raise UserError(
            f"bad user name {name!r}: 1 to 64 letters, digits, '_', '.' or '-', "
            "starting with a letter or digit"
        )
    if session.scalars(select(User).where(User.name == name)).first() is not None:
        raise UserError(f"user {name!r} already exists")
    user = User(name=name, is_admin=admin)
    session.add(user)
    session.flush()
    return user, issue_token(session, user)


def issue_token(session: Session, user: User) -> str:
    """A new token for `user` (earlier ones stay valid until revoked)."""
    token = TOKEN_PREFIX + secrets.token_urlsafe(32)
    session.add(ApiToken(user_id=user.id, token_sha256=hash_token(token), prefix=token[:9]))
    session.flush()
    return token


def authenticate(session: Session, token: str) -> User | None:
    """The user a presented token belongs to, or None (unknown, malformed or revoked)."""
    if not token.startswith(TOKEN_PREFIX) or len(token) > 200:
        return None
    row = session.scalars(
        select(ApiToken).where(
            ApiToken.token_sha256 == hash_token(token), ApiToken.revoked_at.is_(None)
        )
    ).first()
    if row is None:
        return None
    row.last_used_at = utcnow()
    return row.user


def revoke_tokens(session: Session, user: User) -> int:
    """Revoke every live token of `user`; returns how many."""
    rows = session.scalars(
        select(ApiToken).where(ApiToken.user_id == user.id, ApiToken.revoked_at.is_(None))
    ).all()
    for row in rows:
        row.revoked_at = utcnow()
    return len(rows)
