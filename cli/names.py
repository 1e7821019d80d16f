"""`vsss agents owners|transfer`: who may register agents under each name.

The first user to register a name owns it; names registered from the command line are the
operator's; the built-in teams' names are no one's. The operator gives a name to another
owner with `vsss agents transfer NAME USER` (or back to the operator with `--operator`).
"""

from __future__ import annotations

from typing import Annotated

import typer

from cli.common import console, fail, open_league


def agents_transfer(
    name: Annotated[str, typer.Argument(help="an agent name, registered or not yet")],
    user: Annotated[
        str | None, typer.Argument(help="the user who gets it (omit with --operator)")
    ] = None,
    operator: Annotated[
        bool, typer.Option("--operator", help="give the name back to the operator")
    ] = False,
) -> None:
    """Give an agent name to a user (or back to the operator).

    Only the name's owner uploads new versions under it; its agents keep their uploaders,
    who may still retire them."""
    from sqlalchemy import select

    from league.models import User
    from league.registration import AgentRefError, transfer_name

    if (user is None) == (not operator):
        raise typer.BadParameter("name a USER, or give --operator (not both)")
    db = open_league()
    try:
        with db.session() as session:
            target = None
            if user is not None:
                target = session.scalars(select(User).where(User.name == user)).first()
                if target is None:
                    raise fail(f"no user {user!r}")
            transfer_name(session, name, target)
    except AgentRefError as err:  # NameNotAllowed included
        raise fail(str(err)) from None
    finally:
        db.dispose()
    console.print(f"{name}: now owned by {user or 'the operator'}", markup=False)


def agents_owners() -> None:
    """Every agent name and its owner (the operator's, a user's, or a built-in's)."""
    from sqlalchemy import select

    from league.models import AgentName, User

    db = open_league()
    try:
        with db.session() as session:
            rows = session.execute(
                select(AgentName.name, AgentName.builtin, User.name)
                .outerjoin(User, User.id == AgentName.owner_id)
                .order_by(AgentName.name)
            ).all()
    finally:
        db.dispose()
    for name, builtin, owner in rows:
        holder = "built-in" if builtin else owner or "operator"
        console.print(f"{name}\t{holder}", markup=False)
