"""`vsss train clone` and `vsss train matd3 --init`: bad input is a clear error, exit 2."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from agents.bundle import validate_bundle
from cli import app


def vsss(*args: str):
    return CliRunner().invoke(app, list(args))


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--expert", "champion"], "neither a built-in team"),
        (["--opponents", "scripted,nobody"], "nobody"),
        (["--iterations", "0"], "iterations must be at least 1"),
        (["--beta", "2"], "beta must be in [0, 1]"),
        (["--variation", "wild"], "unknown variation profile"),
        (["--opponents", " , "], "at least one opponent"),
        (["--features", "polar"], "features must be one of rsoccer, egocentric"),
    ],
)
def test_clone_refuses_bad_options(tmp_path, args, message):
    result = vsss("train", "clone", "--out", str(tmp_path / "c"), *args)
    assert result.exit_code == 2, result.output
    assert message in " ".join(result.output.split())
    assert not (tmp_path / "c").exists()


def test_clone_refuses_a_used_directory(tmp_path):
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "keep.txt").write_text("mine")
    result = vsss("train", "clone", "--out", str(tmp_path / "c"))
    assert result.exit_code == 2 and "not empty" in result.output
    assert (tmp_path / "c" / "keep.txt").read_text() == "mine"


def test_init_must_be_an_mlp_bundle(tmp_path):
    result = vsss("train", "matd3", "--init", str(tmp_path), "--out", str(tmp_path / "o"))
    assert result.exit_code == 2 and "no agent.toml" in " ".join(result.output.split())
    # a bundle of another kind: the scripted bundle that ships
    from agents.registry import SHIPPED_DIR

    result = vsss("train", "matd3", "--init", str(SHIPPED_DIR / "scripted-v1"),
                  "--out", str(tmp_path / "p"))  # fmt: skip
    assert result.exit_code == 2 and "an mlp bundle is needed" in " ".join(result.output.split())
    # P-HRL's controllers take the coach's subtask: no clone of plain actors can start them
    result = vsss("train", "phrl", "--init", str(SHIPPED_DIR / "dagger-v1"), "--steps", "10",
                  "--out", str(tmp_path / "q"))  # fmt: skip
    assert result.exit_code == 2 and "--init cannot start them" in " ".join(result.output.split())


@pytest.mark.parametrize(
    ("flag", "value", "message"),
    [("--patience", "0", "patience must be an integer >= 1"),
     ("--weight-decay", "-1", "weight_decay must be finite and >= 0")],
)  # fmt: skip
def test_phrl_adapt_refuses_bad_fitting_options(tmp_path, flag, value, message):
    from agents.registry import SHIPPED_DIR

    result = vsss("train", "phrl-adapt", "--from", str(SHIPPED_DIR / "phrl-v1"), "--opponent",
                  "random", flag, value, "--out", str(tmp_path / "a"))  # fmt: skip
    assert result.exit_code == 2 and message in " ".join(result.output.split())


def test_evaluate_says_why_when_no_match_finished(league_env, tmp_path, monkeypatch):
    """A bundle changed on disk after it was registered (a curve drawn into its training/
    folder, say): every match fails, and the command says so instead of a traceback."""
    import shutil

    import cli.tournaments as tournaments
    from agents.registry import SHIPPED_DIR

    bundle = tmp_path / "mine"
    shutil.copytree(SHIPPED_DIR / "scripted-v1", bundle)
    real = tournaments.play_tournament

    def touch_then_play(tid, **kwargs):
        (bundle / "notes.txt").write_text("changed after registering")
        return real(tid, **kwargs)

    monkeypatch.setattr(tournaments, "play_tournament", touch_then_play)
    result = vsss("evaluate", str(bundle), "--against", "random", "--matches", "2",
                  "--steps", "50", "--workers", "1")  # fmt: skip
    text = " ".join(result.output.split())
    assert result.exit_code == 1, result.output
    assert "no match finished (2 failed)" in text and "changed since it was registered" in text
    assert "Traceback" not in result.output


@pytest.mark.parametrize(
    ("algo", "args", "message"),
    [("phrl", ["--subtask-weight", "nan"], "subtask_weight must be a finite number >= 0"),
     ("phrl", ["--subtask-weight", "-1"], "subtask_weight must be a finite number >= 0"),
     ("matd3", ["--subtask-weight", "0.5"], "--subtask-weight is P-HRL's"),
     ("phrl", ["--subtask-weight", "0.5", "--resume"], "a resumed run keeps its own"),
     ("phrl", ["--coach", "oracle"], "the coach must be one of sppn, nn, sppn-decel"),
     ("phrl", ["--coach", "rn"], "the coach must be one of sppn, nn, sppn-decel"),
     ("maddpg", ["--coach", "sppn"], "--coach is P-HRL's"),
     ("phrl", ["--coach", "nn", "--resume"], "a resumed run keeps its own")],
)  # fmt: skip
def test_the_subtask_weight_is_p_hrl_s_and_checked(tmp_path, algo, args, message):
    out = tmp_path / "run"
    result = vsss("train", algo, "--out", str(out), "--steps", "10", *args)
    assert result.exit_code == 2 and message in " ".join(result.output.split())
    assert not out.exists()  # nothing written


def test_a_p_hrl_run_records_its_subtask_weight_and_coach(tmp_path):
    import json

    out = tmp_path / "run"
    result = vsss("train", "phrl", "--out", str(out), "--steps", "40", "--warmup", "40",
                  "--eval-every", "0", "--opponent", "random",
                  "--subtask-weight", "0.25", "--coach", "sppn-decel")  # fmt: skip
    assert result.exit_code == 0, result.output
    state = json.loads((out / "training" / "state.json").read_text())
    assert state["extra"]["phrl"]["subtask_weight"] == 0.25
    assert state["extra"]["phrl"]["coach"] == "sppn-decel"
    manifest = validate_bundle(out).manifest
    assert manifest.architecture["coach"] == "sppn-decel"
    # the recorded command reproduces the run, the coach's options with it
    assert "--coach sppn-decel --subtask-weight 0.25 --out run" in manifest.training["command"]
