"""`vsss users create|token|revoke|list`: the people who may write through the web API."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Annotated, TypeVar

import typer

from cli.common import console, fail, open_league

if TYPE_CHECKING:
    from sqlalchemy.orm import Session

    from league.models import User

T = TypeVar("T")

users_app = typer.Typer(help="Users and API tokens of the web service.", no_args_is_help=True)


@users_app.command("create")
def users_create(
    name: Annotated[str, typer.Argument(help="user name (letters, digits, _ . -)")],
    admin: Annotated[bool, typer.Option(help="may manage every agent and tournament")] = False,
) -> None:
    """Create a user and print their API token (shown only this once)."""
    from league.users import UserError, create_user

    db = open_league()
    try:
        with db.session() as session:
            user, token = create_user(session, name, admin=admin)
            role = "admin" if user.is_admin else "user"
    except UserError as err:
        raise fail(str(err)) from None
    finally:
        db.dispose()
    console.print(f"created {role} {name}; API token (keep it, it is not shown again):",
                  markup=False, soft_wrap=True)  # fmt: skip
    typer.echo(token)


def _with_user(name: str, action: Callable[[Session, User], T]) -> T:
    """`action(session, user)` for the user called `name`, in one transaction; exit 2 if
    there is none."""
    from sqlalchemy import select

    from league.models import User

    db = open_league()
    try:
        with db.session() as session:
            user = session.scalars(select(User).where(User.name == name)).first()
            if user is None:
                raise fail(f"no user {name!r}")
            return action(session, user)
    finally:
        db.dispose()


@users_app.command("token")
def users_token(name: Annotated[str, typer.Argument(help="an existing user")]) -> None:
    """Issue another API token for a user (earlier tokens stay valid)."""
    from league.users import issue_token

    typer.echo(_with_user(name, issue_token))


@users_app.command("revoke")
def users_revoke(name: Annotated[str, typer.Argument(help="an existing user")]) -> None:
    """Revoke every API token of a user (a leaked token); `vsss users token` issues one.

    The web service refuses the revoked tokens from the next request on."""
    from league.users import revoke_tokens

    revoked = _with_user(name, revoke_tokens)
    console.print(f"{name}: {revoked} token(s) revoked", markup=False)


@users_app.command("list")
def users_list() -> None:
    """Users and how many live tokens each has."""
    from sqlalchemy import func, select

    from league.models import ApiToken, User

    db = open_league()
    try:
        with db.session() as session:
            rows = session.execute(
                select(User.name, User.is_admin, func.count(ApiToken.id))
                .outerjoin(ApiToken, (ApiToken.user_id == User.id) & ApiToken.revoked_at.is_(None))
                .group_by(User.id)
                .order_by(User.name)
            ).all()
    finally:
        db.dispose()
    for name, is_admin, tokens in rows:
        console.print(f"{name}\t{'admin' if is_admin else 'user'}\t{tokens} token(s)",
                      markup=False)  # fmt: skip
