"""`vsss train ... --envs N`: collecting from N matches at once, from the command line."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from agents.bundle import validate_bundle
from cli import app


def vsss(*args: str):
    return CliRunner().invoke(app, list(args))


@pytest.mark.slow
@pytest.mark.parametrize("method", ["matd3", "phrl"])
def test_train_with_envs_then_resume_keeps_the_run_s_envs(league_env, tmp_path, method):
    out = tmp_path / "vec"
    args = ["--steps", "400", "--warmup", "300", "--eval-every", "0", "--out", str(out)]
    result = vsss("train", method, *args, "--envs", "4", "--opponent", "random")
    assert result.exit_code == 0, result.output
    assert "400 steps" in result.output
    training = validate_bundle(out).manifest.training
    assert training["envs"] == 4 and f"{method} --steps 400" in training["command"]
    # the CLI's defaults that differ from TrainConfig's are on record: the command reproduces
    # (the CLI trains every method in the evaluated game; TrainConfig's own default is rsoccer)
    assert training["command"].endswith(
        "--warmup 300 --envs 4 --arena match --eval-every 0 --eval-matches 40 --out vec"
    )
    state = json.loads((out / "training" / "state.json").read_text())
    assert state["config"]["envs"] == 4
    resumed = vsss("train", method, "--steps", "500", "--resume", "--out", str(out))
    assert resumed.exit_code == 0, resumed.output
    training = validate_bundle(out).manifest.training
    assert training["env_steps"] == 500 and training["envs"] == 4  # the run's, not the default


def test_envs_must_be_positive(league_env, tmp_path):
    result = vsss("train", "maddpg", "--envs", "0", "--out", str(tmp_path / "x"))
    assert result.exit_code == 2 and "envs must be at least 1" in result.output
