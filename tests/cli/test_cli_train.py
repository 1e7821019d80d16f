"""`vsss train` and `vsss evaluate` from the command line."""

from __future__ import annotations

import pandas as pd
import pytest
from typer.testing import CliRunner

from agents.bundle import validate_bundle
from analytics.matchups import matchup_table
from cli import app


def vsss(*args: str):
    return CliRunner().invoke(app, list(args))


@pytest.mark.slow
def test_train_then_resume_then_evaluate(league_env, tmp_path):
    out = tmp_path / "tiny"
    args = ["--steps", "400", "--warmup", "300", "--eval-every", "0", "--out", str(out)]
    result = vsss("train", "maddpg", *args, "--opponent", "random")
    assert result.exit_code == 0, result.output
    assert "bundle written" in result.output and "400 steps" in result.output
    assert validate_bundle(out).manifest.training["method"] == "maddpg"
    again = vsss("train", "maddpg", *args)
    assert again.exit_code == 2 and "not empty: pass --resume" in again.output
    resumed = vsss("train", "maddpg", "--steps", "500", "--resume", "--out", str(out))
    assert resumed.exit_code == 0, resumed.output
    assert validate_bundle(out).manifest.training["env_steps"] == 500
    evaluated = vsss("evaluate", str(out), "--matches", "2", "--steps", "100", "--workers", "1")
    assert evaluated.exit_code == 0, evaluated.output
    assert "| random | " in evaluated.output and "| scripted | " in evaluated.output


@pytest.mark.slow
def test_training_metrics_stream_to_a_rerun_recording(league_env, tmp_path):
    from rerun.chunk import RrdReader

    rrd = tmp_path / "metrics.rrd"
    args = ["--steps", "300", "--warmup", "100", "--eval-every", "300", "--eval-matches", "2"]
    out = str(tmp_path / "run")
    result = vsss("train", "matd3", *args, "--out", out, "--rerun", str(rrd))
    assert result.exit_code == 0, result.output
    chunks = RrdReader(rrd).stream().to_chunks()
    rows: dict[str, int] = {}
    for chunk in chunks:
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    assert rows["/train/return"] == 1 and rows["/train/critic_loss"] == 1  # one log, at 300
    assert rows["/eval/scripted/wins"] == 1 and "/eval/scripted/goals_for" in rows
    assert rows["/eval/random/wins"] == 1


def test_resuming_a_folder_without_a_run_is_a_clear_error(league_env, tmp_path):
    result = vsss("train", "matd3", "--resume", "--out", str(tmp_path))
    assert result.exit_code == 2 and "no resumable training state" in result.output


def test_the_matchup_table_counts_both_colours_with_intervals():
    games = pd.DataFrame(
        {
            "blue": ["a", "b", "a", "c"],
            "yellow": ["b", "a", "c", "a"],
            "goals_blue": [2, 0, 1, 1],
            "goals_yellow": [0, 0, 1, 3],
            "points_blue": [1.0, 0.5, 0.5, 0.0],
        }
    )
    table = matchup_table(games, "a", n_boot=200).set_index("opponent")
    assert table.loc["b", ["games", "wins", "draws", "losses"]].tolist() == [2, 1, 1, 0]
    assert table.loc["c", ["wins", "draws", "losses", "goals_for", "goals_against"]].tolist() == [
        1, 1, 0, 4, 2
    ]  # fmt: skip
    assert table.loc["b", "goal_diff"] == 1.0 and table.loc["c", "goal_diff"] == 1.0
    assert table.loc["b", "win_low"] < 0.5 < table.loc["b", "win_high"]
    with pytest.raises(ValueError, match="no finished games"):
        matchup_table(games, "z")


@pytest.mark.slow
def test_train_phrl_then_adapt_its_coach(league_env, tmp_path):
    out = tmp_path / "phrl"
    args = ["--steps", "400", "--warmup", "300", "--eval-every", "0", "--out", str(out)]
    result = vsss("train", "phrl", *args, "--opponent", "random")
    assert result.exit_code == 0, result.output
    assert validate_bundle(out).manifest.kind == "phrl"
    adapted = tmp_path / "phrl-nn"
    flags = ["--matches", "2", "--coach", "nn", "--epochs", "1", "--out", str(adapted)]
    result = vsss("train", "phrl-adapt", "--from", str(out), "--opponent", "scripted", *flags)
    assert result.exit_code == 0, result.output
    assert "nn coach, 2 matches, held-out top-1" in result.output
    assert "baselines on the same pairs: persistence top-1" in " ".join(result.output.split())
    assert validate_bundle(adapted).manifest.architecture["coach"] == "nn"
    again = vsss("train", "phrl-adapt", "--from", str(out), "--opponent", "scripted",
                 "--out", str(adapted))  # fmt: skip
    assert again.exit_code == 2 and "is not empty" in again.output
    bad = vsss("train", "phrl-adapt", "--from", str(out), "--opponent", "nobody",
               "--out", str(tmp_path / "z"))  # fmt: skip
    assert bad.exit_code == 2 and "neither a built-in team" in bad.output
    mixed = tmp_path / "phrl-sd"
    flags = ["--matches", "2", "--coach", "sppn-decel", "--stride", "15", "--epochs", "1"]
    result = vsss("train", "phrl-adapt", "--from", str(out), "--opponent", "scripted", *flags,
                  "--out", str(mixed))  # fmt: skip
    assert result.exit_code == 0, result.output
    manifest = validate_bundle(mixed).manifest
    assert manifest.architecture["coach"] == "sppn-decel"
    assert (manifest.training["stride"], manifest.training["variation"]) == (15, "standard")
    for option, value, message in (
        ("--stride", "0", "stride must be an integer between 1"),
        ("--stride", "31", "between 1 and T_p = 30"),
        ("--variation", "wild", "unknown variation profile 'wild'"),
    ):
        bad = vsss("train", "phrl-adapt", "--from", str(out), "--opponent", "scripted",
                   option, value, "--out", str(tmp_path / "w"))  # fmt: skip
        assert bad.exit_code == 2 and message in " ".join(bad.output.split()), bad.output
        assert not (tmp_path / "w").exists()
