"""The league's commands: create, run, status, list, leaderboard and reports, and their errors."""

from __future__ import annotations

import json

import pandas as pd
import pytest
from typer.testing import CliRunner

from cli import app


def vsss(*args: str):
    return CliRunner().invoke(app, list(args))


@pytest.fixture
def played(league_env):
    """A small finished round robin (tournament 1) on a fresh database."""
    created = vsss(
        "tournament", "create", "--agents", "random,still,scripted", "--matches-per-pair", "2",
        "--steps", "80", "--seed", "3",
    )  # fmt: skip
    assert created.exit_code == 0, created.output
    assert "tournament 1 created: 6 matches planned" in created.output
    ran = vsss("tournament", "run", "1", "--workers", "1", "--batch-size", "2")
    assert ran.exit_code == 0, ran.output
    return ran


def test_run_prints_the_tournament_leaderboard(played):
    assert "finished, 6/6 matches (0 failed)" in played.output
    assert "leaderboard, tournament 1" in played.output


def test_status_and_list_show_progress(played):
    result = vsss("tournament", "status", "1")
    assert result.exit_code == 0, result.output
    assert "finished" in result.output and "6 finished, 0 failed" in result.output
    assert "random, still, scripted" in result.output
    result = vsss("tournament", "list")
    assert result.exit_code == 0 and "round-robin" in result.output


def test_leaderboard_as_csv_and_json(played):
    result = vsss("leaderboard", "--format", "csv")
    assert result.exit_code == 0, result.output
    import io

    board = pd.read_csv(io.StringIO(result.output))
    assert sorted(board["agent"]) == ["random", "scripted", "still"]
    assert board["games"].tolist() == [4, 4, 4]
    assert (board["elo_low"] <= board["elo"]).all() and (board["elo"] <= board["elo_high"]).all()
    rows = json.loads(vsss("leaderboard", "--tournament", "1", "--format", "json").output)
    assert {r["agent"] for r in rows} == {"random", "scripted", "still"}


def test_match_report_in_every_format(played):
    result = vsss("report", "match", "1")
    assert result.exit_code == 0, result.output
    for word in ("teams", "robots", "events", "possession", "distance_m", "kickoff"):
        assert word in result.output
    data = json.loads(vsss("report", "match", "1", "--format", "json").output)
    assert data["match_id"] == 1 and data["steps"] == 80 and len(data["robots"]) == 6
    assert [t["side"] for t in data["teams"]] == ["blue", "yellow"]
    assert sum(t["goals"] for t in data["teams"]) == sum(data["score"])
    assert data["events"][0]["kind"] == "kickoff"
    csv = vsss("report", "match", "1", "--format", "csv").output
    assert csv.splitlines()[0].startswith("agent,side,goals")


def test_tournament_report_has_head_to_head(played):
    result = vsss("report", "tournament", "1")
    assert result.exit_code == 0, result.output
    assert "row vs column" in result.output
    data = json.loads(vsss("report", "tournament", "1", "--format", "json").output)
    assert data["status"] == "finished" and len(data["leaderboard"]) == 3
    assert set(data["head_to_head_points"]) == {"random", "scripted", "still"}


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["tournament", "create", "--agents", "random,nobody"], "unknown agent 'nobody'"),
        (["tournament", "create", "--agents", "random,random"], "same agent"),
        (["tournament", "create", "--agents", ","], "participant list is empty"),
        (["tournament", "create", "--agents", "random"], "at least 2 agents"),
        (
            ["tournament", "create", "--agents", "random,still", "--matches-per-pair", "0"],
            "matches_per_pair",
        ),
        (["tournament", "create", "--agents", "a,b", "--format", "swiss"], "swiss"),
        (["tournament", "run", "42"], "no tournament with id 42"),
        (["tournament", "status", "42"], "no tournament with id 42"),
        (["report", "match", "42"], "no match with id 42"),
        (["report", "tournament", "42"], "no tournament with id 42"),
        (["tournament", "run", "1", "--workers", "0"], "workers must be at least 1"),
    ],
)
def test_bad_input_is_a_clear_error_not_a_traceback(league_env, args, message):
    result = vsss(*args)
    assert result.exit_code != 0
    assert message in result.output
    assert "Traceback" not in result.output


def test_an_empty_league_has_an_empty_leaderboard(league_env):
    result = vsss("leaderboard")
    assert result.exit_code == 0 and "no finished matches" in result.output


def test_an_sprt_result_with_open_intervals_prints(capsys):
    from cli.tournaments import print_sprt

    result = {"agent": "a", "opponent": "b", "decision": None, "pairs": 0,
              "pentanomial": [0, 0, 0, 0, 0], "llr": 0.0, "lower": -2.94, "upper": 2.94,
              "elo": None, "elo_low": None, "elo_high": None}  # fmt: skip
    print_sprt(result)  # stored JSON has None where the interval is infinite
    out = capsys.readouterr().out
    assert "undecided" in out and "Elo n/a [n/a, n/a]" in out


def test_cancel_stops_a_pending_tournament_and_refuses_twice(league_env):
    created = vsss("tournament", "create", "--agents", "random,still", "--matches-per-pair", "2")
    assert created.exit_code == 0, created.output
    result = vsss("tournament", "cancel", "1")
    assert (result.exit_code, result.output) == (0, "tournament 1: cancelled\n")
    status = vsss("tournament", "status", "1")
    assert "cancelled" in status.output and "2 pending (of 2 planned)" in status.output
    again = vsss("tournament", "cancel", "1")
    assert again.exit_code == 2 and "tournament 1 is already cancelled" in again.output
    missing = vsss("tournament", "cancel", "9")
    assert missing.exit_code == 2 and "no tournament with id 9" in missing.output
    assert "Traceback" not in again.output + missing.output
