"""`vsss agents owners|transfer`: the operator gives an agent name to another owner."""

from __future__ import annotations

import shutil

import pytest
from sqlalchemy import select
from typer.testing import CliRunner

from agents.bundle import load_bundle
from agents.registry import SHIPPED_DIR
from cli import app
from league.db import open_database
from league.models import User
from league.registration import NameNotAllowed, register_validated
from league.settings import get_settings


def vsss(*args: str):
    return CliRunner().invoke(app, list(args))


def upload_as(user: str, tmp_path, name: str, version: str) -> None:
    """Register the shipped scripted bundle as name@version for `user`, as the web does."""
    src = tmp_path / f"{name}-{version}"
    shutil.copytree(SHIPPED_DIR / "scripted-v1", src)
    toml = (src / "agent.toml").read_text().replace('name = "scripted-v1"', f'name = "{name}"')
    (src / "agent.toml").write_text(toml.replace('version = "1.0.0"', f'version = "{version}"'))
    db = open_database(get_settings().database)
    try:
        with db.session() as session:
            owner = session.scalars(select(User).where(User.name == user)).one()
            register_validated(session, load_bundle(src), owner=user, owner_id=owner.id)
    finally:
        db.dispose()


def test_the_operator_transfers_a_name_and_only_its_new_owner_uploads_under_it(
    league_env, tmp_path
):
    assert vsss("users", "create", "ada").exit_code == 0
    assert vsss("users", "create", "bob").exit_code == 0
    upload_as("ada", tmp_path, "team-a", "1.0.0")
    owners = vsss("agents", "owners").output.split()
    assert owners == ["chase", "built-in", "random", "built-in", "scripted", "built-in",
                      "still", "built-in", "team-a", "ada"]  # fmt: skip
    result = vsss("agents", "transfer", "team-a", "bob")
    assert (result.exit_code, result.output) == (0, "team-a: now owned by bob\n")
    upload_as("bob", tmp_path, "team-a", "2.0.0")
    with pytest.raises(NameNotAllowed, match="belongs to user 'bob'"):
        upload_as("ada", tmp_path, "team-a", "3.0.0")
    back = vsss("agents", "transfer", "team-a", "--operator")
    assert (back.exit_code, back.output) == (0, "team-a: now owned by the operator\n")
    assert vsss("agents", "owners").output.split()[-2:] == ["team-a", "operator"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("scripted", "ada"), "reserved for the built-in teams"),
        (("team-a", "nobody"), "no user 'nobody'"),
        (("Team A", "ada"), "bad agent name 'Team A'"),
        (("team-a",), "name a USER, or give --operator"),
        (("team-a", "ada", "--operator"), "name a USER, or give --operator"),
    ],
)
def test_a_transfer_that_cannot_be_done_is_a_clear_error(league_env, args, message):
    assert vsss("users", "create", "ada").exit_code == 0
    result = vsss("agents", "transfer", *args)
    assert result.exit_code == 2
    assert message in result.output and "Traceback" not in result.output
