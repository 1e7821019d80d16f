"""Bearer-token authentication for the API's writes.

`Authorization: Bearer <token>` (tokens from `vsss users create`). Reads need no token;
every write depends on `require_user`, which answers 401 without a valid token.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, HTTPException
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from league.db import Database
from league.models import User
from league.users import authenticate
from web.deps import get_database

bearer = HTTPBearer(auto_error=False, description="an API token from `vsss users create`")


def user_for_token(db: Database, token: str | None) -> User | None:
    """The user of a token (None if missing, unknown or revoked)."""
    if not token:
        return None
    with db.session() as session:
        user = authenticate(session, token.strip())
        if user is not None:
            session.expunge(user)
        return user


def require_user(
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)],
    db: Annotated[Database, Depends(get_database)],
) -> User:
    if credentials is None or credentials.scheme.lower() != "bearer":
        raise HTTPException(
            401, "this needs an API token: send 'Authorization: Bearer <token>'",
            headers={"WWW-Authenticate": "Bearer"},
        )  # fmt: skip
    user = user_for_token(db, credentials.credentials)
    if user is None:
        raise HTTPException(
            401, "the API token is not valid (unknown or revoked)",
            headers={"WWW-Authenticate": "Bearer"},
        )  # fmt: skip
    return user
