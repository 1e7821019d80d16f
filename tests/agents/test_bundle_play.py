"""Exported network bundles play whole matches, alone and in lockstep, from the command line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from agents.base import observe_team
from agents.export import export_mlp_bundle, export_onnx_bundle
from agents.play import play_match
from agents.registry import make_team
from arena.config import ArenaConfig
from arena.match import Match
from cli import app


def actor() -> torch.nn.Sequential:
    torch.manual_seed(0)
    return torch.nn.Sequential(
        torch.nn.Linear(40, 32), torch.nn.ReLU(), torch.nn.Linear(32, 2), torch.nn.Tanh()
    )


@pytest.fixture(params=["mlp", "onnx"])
def bundle(request: pytest.FixtureRequest, tmp_path: Path) -> Path:
    export = export_mlp_bundle if request.param == "mlp" else export_onnx_bundle
    return export(
        actor(),
        tmp_path / request.param,
        name=f"net-{request.param}",
        version="0.1",
        author="tests",
    )


def test_network_bundle_plays_a_full_match_without_faults(bundle: Path) -> None:
    report = play_match(make_team(bundle), make_team("random"), cfg=ArenaConfig(match_steps=300))
    assert report.ended == "full_time" and report.steps == 300
    assert report.faults == {"blue": 0, "yellow": 0}


def test_network_bundle_batches_four_matches_in_one_pass(bundle: Path) -> None:
    team = make_team(bundle)
    seeds = [1, 2, 3, 4]
    team.reset_batch(seeds)
    results = [Match(ArenaConfig(match_steps=20)).reset(seed=s) for s in seeds]
    observations = [observe_team(r, "yellow", privileged=False) for r in results]
    batched = team.act_batch(observations)
    single = np.stack([team.act(o) for o in observations])
    assert batched.shape == (4, 3, 2)
    np.testing.assert_allclose(batched, single, rtol=0, atol=1e-6)


def test_vsss_match_takes_a_bundle_path(bundle: Path) -> None:
    args = ["match", str(bundle), "scripted", "--steps", "200"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "full time" in result.output
