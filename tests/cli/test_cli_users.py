"""`vsss users ...`: accounts and API tokens, as the web service checks them."""

from __future__ import annotations

from typer.testing import CliRunner

from cli import app
from league.db import open_database
from league.settings import get_settings
from league.users import authenticate


def vsss(*args: str):
    return CliRunner().invoke(app, list(args))


def valid(token: str) -> bool:
    db = open_database(get_settings().database)
    try:
        with db.session() as session:
            return authenticate(session, token) is not None
    finally:
        db.dispose()


def test_revoke_ends_every_token_of_a_user_and_a_new_one_works(league_env):
    first = vsss("users", "create", "ada").output.splitlines()[-1]
    second = vsss("users", "token", "ada").output.splitlines()[-1]
    other = vsss("users", "create", "bob").output.splitlines()[-1]
    assert valid(first) and valid(second)
    result = vsss("users", "revoke", "ada")
    assert (result.exit_code, result.output) == (0, "ada: 2 token(s) revoked\n")
    assert not valid(first) and not valid(second)
    assert valid(other)  # only ada's
    listed = [line.split() for line in vsss("users", "list").output.splitlines()]
    assert listed == [["ada", "user", "0", "token(s)"], ["bob", "user", "1", "token(s)"]]
    fresh = vsss("users", "token", "ada").output.splitlines()[-1]
    assert valid(fresh)


def test_revoking_an_unknown_user_is_a_clear_error(league_env):
    result = vsss("users", "revoke", "nobody")
    assert result.exit_code == 2
    assert "no user 'nobody'" in result.output and "Traceback" not in result.output
