"""`vsss ladder run`, `vsss agents register --ladder/--no-ladder`, `vsss worker --no-ladder`
and `vsss serve --no-ladder`: the standing ladder from the command line, on short matches."""

from __future__ import annotations

import pytest
from sqlalchemy import func, select
from typer.testing import CliRunner

from cli import app
from league.db import open_database
from league.ladder import ensure_ladder, roster
from league.models import Agent, Match, Tournament

WIDE = {"COLUMNS": "200"}  # rich wraps at the terminal's width: keep each message on one line
BUILTINS = ["still", "random", "scripted", "chase"]  # the roster of a fresh league
MATCH_STEPS = 20


def vsss(*args: str):
    return CliRunner().invoke(app, list(args), env=WIDE)


@pytest.fixture
def db(league_env):
    """The league of `league_env` (VSSS_DATA_DIR in a temporary folder), migrated."""
    database = open_database()
    yield database
    database.dispose()


def make_ladder(db, **kw) -> int:
    """The default ladder (match/standard) on short matches, made before a command runs."""
    with db.session() as session:
        return ensure_ladder(session, match_steps=MATCH_STEPS, **kw).id


def scripted_bundle(tmp_path):
    bundle = tmp_path / "team"
    bundle.mkdir()
    (bundle / "agent.toml").write_text(
        'name = "cli-ladder"\nversion = "1.0.0"\nauthor = "tests"\nkind = "scripted"\n'
        '[architecture]\nteam = "random"\n'
    )
    return bundle


# --- vsss ladder run --------------------------------------------------------------------------


def test_ladder_run_once_plays_the_first_pairs_and_describes_the_ladder(db):
    ladder = make_ladder(db)
    result = vsss("ladder", "run", "--once", "--workers", "1")
    assert result.exit_code == 0, result.output
    assert result.output.startswith(
        f"Ladder match/standard (tournament {ladder}): 4 agents on its roster, 0 games "
        "played. The worker plays each new agent's 3 placement pairs first,"
    )
    assert f"`vsss leaderboard --tournament {ladder}`" in result.output
    with db.session() as session:
        assert session.scalar(select(func.count(Tournament.id))) == 1  # no other ladder made
        assert session.get(Tournament, ladder).status == "pending"  # a ladder never finishes
        rows = session.execute(
            select(Match.pair, Match.blue_id, Match.yellow_id, Match.status, Match.arena)
            .where(Match.tournament_id == ladder)
            .order_by(Match.ordinal)
        ).all()
        label = {a.id: a.label for a in session.scalars(select(Agent))}
    assert rows and len(rows) % 2 == 0
    assert {r.status for r in rows} == {"finished"}
    assert {r.arena["match_steps"] for r in rows} == {MATCH_STEPS}
    for a, b in zip(rows[::2], rows[1::2], strict=True):  # each pair colour-swapped
        assert (a.pair, a.blue_id, a.yellow_id) == (b.pair, b.yellow_id, b.blue_id)
    # the first planning is placement: every agent of the roster plays
    assert sorted({label[r.blue_id] for r in rows}) == sorted(BUILTINS)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--variation", "nope"], "Invalid value for --variation: unknown profile 'nope': "
                                  "expected one of deterministic, standard, noisy"),
        (["--mode", "nope"], "Invalid value for '--mode'"),
        (["--workers", "0"], "Invalid value for --workers: workers must be at least 1"),
        (["--poll", "0"], "Invalid value for --poll: poll must be positive"),
        (["--batch-size", "0"], "Invalid value for --batch-size: batch size must be at least 1"),
    ],
)  # fmt: skip
def test_ladder_run_rejects_bad_options_before_opening_the_league(league_env, args, message):
    result = vsss("ladder", "run", "--once", *args)
    assert result.exit_code == 2
    assert isinstance(result.exception, SystemExit)  # a usage error, no traceback
    assert "Traceback" not in result.output
    assert message in " ".join(result.output.replace("│", " ").split())
    assert not (league_env / "league.db").exists()


# --- vsss agents register ---------------------------------------------------------------------


def test_register_off_the_ladder_and_again_keeps_the_setting(db, tmp_path):
    bundle = scripted_bundle(tmp_path)
    result = vsss("agents", "register", str(bundle), "--no-ladder")
    assert result.exit_code == 0, result.output
    assert result.output == "registered cli-ladder@1.0.0 (agent 5), off the ladder\n"
    again = vsss("agents", "register", str(bundle))
    assert again.exit_code == 0, again.output
    assert again.output == "already registered: cli-ladder@1.0.0 (agent 5), off the ladder\n"
    flag = vsss("agents", "register", str(bundle), "--ladder")
    assert flag.exit_code == 0, flag.output
    assert flag.output == (
        "already registered: cli-ladder@1.0.0 (agent 5), off the ladder (its setting kept: "
        "--ladder applies to a new agent only)\n"
    )
    with db.session() as session:
        agents = session.scalars(select(Agent).where(Agent.name == "cli-ladder")).all()
        assert [(a.id, a.ladder) for a in agents] == [(5, False)]
        ladder = ensure_ladder(session)
        assert [a.label for a in roster(session, ladder)] == BUILTINS


def test_register_joins_the_ladder_by_default(db, tmp_path):
    result = vsss("agents", "register", str(scripted_bundle(tmp_path)))
    assert result.exit_code == 0, result.output
    assert result.output == "registered cli-ladder@1.0.0 (agent 5), on the ladder\n"
    with db.session() as session:
        assert session.get(Agent, 5).ladder is True


def test_register_a_bad_path_is_a_clear_error(db, tmp_path):
    (tmp_path / "empty").mkdir()
    missing = vsss("agents", "register", str(tmp_path / "nope"))
    assert missing.exit_code == 2
    assert isinstance(missing.exception, SystemExit) and "Traceback" not in missing.output
    assert missing.output.strip().endswith(f"{tmp_path / 'nope'}: no such file or directory")
    empty = vsss("agents", "register", str(tmp_path / "empty"))
    assert empty.exit_code == 2
    assert isinstance(empty.exception, SystemExit) and "Traceback" not in empty.output
    assert "no agent.toml at the top of the bundle" in empty.output
    with db.session() as session:
        assert session.scalar(select(func.count(Agent.id))) == len(BUILTINS)  # none added


# --- vsss worker --no-ladder, vsss serve --no-ladder ------------------------------------------


def test_worker_without_the_ladder_makes_none_and_plays_none(db):
    result = vsss("worker", "--once", "--no-ladder", "--workers", "1")
    assert result.exit_code == 0, result.output
    with db.session() as session:
        assert session.scalar(select(func.count(Tournament.id))) == 0  # no default ladder
    ladder = make_ladder(db)
    result = vsss("worker", "--once", "--no-ladder", "--workers", "1")
    assert result.exit_code == 0, result.output
    with db.session() as session:
        assert session.get(Tournament, ladder).status == "pending"
        assert session.scalar(select(func.count(Match.id))) == 0  # the ladder left alone


@pytest.mark.parametrize(
    ("ladder", "workers", "tail"),
    [
        (True, None, []),
        (False, None, ["--no-ladder"]),
        (False, 3, ["--workers", "3", "--no-ladder"]),
    ],
)
def test_the_worker_child_of_serve_is_told_to_leave_the_ladder(monkeypatch, ladder, workers, tail):
    from cli.serve import _WorkerChild

    monkeypatch.setattr(_WorkerChild, "_spawn", lambda self: None)  # no process
    monkeypatch.setattr(_WorkerChild, "_watch", lambda self: None)
    child = _WorkerChild(workers, ladder=ladder)
    assert child.command[2:] == ["cli", "worker", "--exit-with-parent", *tail]


@pytest.mark.parametrize(("args", "ladder"), [([], True), (["--no-ladder"], False)])
def test_serve_passes_the_ladder_setting_to_its_worker(monkeypatch, args, ladder):
    import cli.serve

    calls = []
    monkeypatch.setattr(cli.serve, "serve", lambda **kw: calls.append(kw))
    result = vsss("serve", "--port", "0", *args)
    assert result.exit_code == 0, result.output
    assert [c["ladder"] for c in calls] == [ladder]
