"""Mutual training (`agents.rarl`, `vsss train rarl`): runs take turns against each other."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from agents.bundle import validate_bundle
from agents.marl.algo import AlgoConfig
from agents.marl.train import TrainConfig, Trainer
from agents.phrl.train import PhrlConfig, PhrlTrainer
from agents.rarl import alternate, run_method, run_state
from cli import app


def _tiny(trainer_cls, algo: str, out, **kw):
    cfg = TrainConfig(algo=AlgoConfig(algo=algo, batch_size=32), steps=150, warmup_steps=100,
                      eval_every=0, checkpoint_every=0, opponent="random")  # fmt: skip
    trainer_cls(cfg, out, name=out.name, **kw).run()
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("rarl")
    phrl = _tiny(PhrlTrainer, "maddpg", root / "phrl", phrl=PhrlConfig(sppn_batch=4))
    return phrl, _tiny(Trainer, "matd3", root / "matd3")


def test_the_runs_take_turns_each_against_the_other(runs):
    phrl, matd3 = runs
    assert (run_method(phrl), run_method(matd3)) == ("phrl", "matd3")
    heard = []
    stages = alternate(phrl, matd3, stages=3, steps=40, on_stage=heard.append)
    assert heard == stages
    assert [(s.learner.name, s.opponent.name, s.from_step, s.to_step) for s in stages] == [
        ("phrl", "matd3", 150, 190),
        ("matd3", "phrl", 150, 190),
        ("phrl", "matd3", 190, 230),
    ]
    for run, other, steps in ((phrl, matd3, 230), (matd3, phrl, 190)):
        state = run_state(run)
        assert state["step"] == steps
        # each run's own record says what it trained against, stage by stage
        assert state["stages"][0]["opponent"] == "random"
        assert {s["opponent"] for s in state["stages"][1:]} == {str(other.resolve())}
        assert validate_bundle(run).manifest.training["env_steps"] == steps
    assert validate_bundle(phrl).manifest.kind == "phrl"


def test_bad_runs_and_counts_are_refused_before_any_training(runs, tmp_path):
    phrl, matd3 = runs
    before = run_state(phrl)["step"]
    with pytest.raises(ValueError, match="holds no resumable training run"):
        alternate(phrl, tmp_path, stages=2, steps=10)
    with pytest.raises(ValueError, match="two different runs"):
        alternate(phrl, phrl, stages=2, steps=10)
    with pytest.raises(ValueError, match="stages must be between 1 and 20"):
        alternate(phrl, matd3, stages=21, steps=10)
    with pytest.raises(ValueError, match="at least 1"):
        alternate(phrl, matd3, stages=1, steps=0)
    assert run_state(phrl)["step"] == before
    result = CliRunner().invoke(app, ["train", "rarl", "--first", str(phrl), "--second",
                                      str(tmp_path)])  # fmt: skip
    assert result.exit_code == 2 and "holds no resumable training run" in result.output


def test_a_resumed_stage_may_turn_the_periodic_evaluation_off(runs):
    _, matd3 = runs
    assert Trainer.resume(matd3).cfg.eval_every == 0  # the tiny run's own
    trainer = Trainer.resume(matd3, steps=run_state(matd3)["step"] + 10, eval_every=25_000)
    assert trainer.cfg.eval_every == 25_000
    assert Trainer.resume(matd3, eval_every=0).cfg.eval_every == 0
