"""`vsss users create|list|token`: the people who may write through the web API."""

from __future__ import annotations

from typing import Annotated

import typer
from rich.console import Console

from league.cli_league import _fail, _open

console = Console()
users_app = typer.Typer(help="Users and API tokens of the web service.", no_args_is_help=True)


@users_app.command("create")
def users_create(
    name: Annotated[str, typer.Argument(help="user name (letters, digits, _ . -)")],
    admin: Annotated[bool, typer.Option(help="may manage every agent and tournament")] = False,
) -> None:
    """Create a user and print their API token (shown only this once)."""
    from league.users import UserError, create_user

    db = _open()
    try:
        with db.session() as session:
            user, token = create_user(session, name, admin=admin)
            role = "admin" if user.is_admin else "user"
    except UserError as err:
        raise _fail(str(err)) from None
    finally:
        db.dispose()
    console.print(f"created {role} {name}; API token (keep it, it is not shown again):",
                  markup=False, soft_wrap=True)  # fmt: skip
    typer.echo(token)


@users_app.command("token")
def users_token(name: Annotated[str, typer.Argument(help="an existing user")]) -> None:
    """Issue another API token for a user (earlier tokens stay valid)."""
    from sqlalchemy import select

    from league.models import User
    from league.users import issue_token

    db = _open()
    try:
        with db.session() as session:
            user = session.scalars(select(User).where(User.name == name)).first()
            if user is None:
                raise _fail(f"no user {name!r}")
            token = issue_token(session, user)
    finally:
        db.dispose()
    typer.echo(token)


@users_app.command("list")
def users_list() -> None:
    """Users and how many live tokens each has."""
    from sqlalchemy import func, select

    from league.models import ApiToken, User

    db = _open()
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
