"""P-HRL training (Algorithm 1): D2's labels, the subtask conditioning in D1, and a smoke run."""

from __future__ import annotations

import numpy as np
import pytest

from agents.bundle import validate_bundle
from agents.marl.algo import AlgoConfig
from agents.marl.train import TrainConfig
from agents.phrl.coach import COND_DIM
from agents.phrl.predict import zone_label
from agents.phrl.train import PhrlConfig, PhrlTrainer
from agents.play import play_match
from agents.registry import make_team
from arena.config import ArenaConfig


def test_d2_pairs_are_labelled_with_the_ball_zone_t_p_steps_later(tmp_path):
    cfg = TrainConfig(algo=AlgoConfig(batch_size=10_000), steps=400, warmup_steps=400,
                      eval_every=0, checkpoint_every=0, opponent="random")  # fmt: skip
    trainer = PhrlTrainer(cfg, tmp_path / "p", name="p", phrl=PhrlConfig(t_p=10))
    added: list[tuple[np.ndarray, int]] = []
    real_add = trainer.d2.add
    trainer.d2.add = lambda obs, label, episode=None: (
        added.append((obs.copy(), label)),
        real_add(obs, label, episode=episode),
    )
    trainer.run()
    assert len(added) >= 30  # about one pair per 10 steps, less one per episode
    cfg_arena = ArenaConfig()
    # within an episode, a pair's label is the zone of the ball in the next pair's observation
    chained = [(a, b) for a, b in zip(added[:-1], added[1:], strict=True)]
    matches = [la == int(zone_label(ob, cfg_arena)) for (_, la), (ob, _) in chained]
    assert np.mean(matches) > 0.9  # all but the pairs that straddle an episode end
    # whole episodes are held out: no episode has pairs on both sides
    held = set(trainer.d2.episodes(held_out=True).tolist())
    train = set(trainer.d2.episodes().tolist())
    assert held.isdisjoint(train) and all(trainer.d2.holds_out(e) for e in held)
    assert not any(trainer.d2.holds_out(e) for e in train)
    # D1 carries g and g' with every transition
    cond = trainer.buffer.extra["cond"][: len(trainer.buffer)]
    assert cond.shape[1:] == (3, COND_DIM) and set(np.unique(cond[:, :, :2].sum(-1))) == {1.0}
    np.testing.assert_array_equal(trainer.buffer.extra["next_cond"][0], cond[1])


def test_phrl_controllers_must_be_maddpg(tmp_path):
    with pytest.raises(ValueError, match="MADDPG"):
        PhrlTrainer(TrainConfig(algo=AlgoConfig(algo="matd3")), tmp_path, name="x")


@pytest.mark.slow
def test_a_short_phrl_run_writes_a_bundle_that_validates_plays_and_resumes(tmp_path):
    cfg = TrainConfig(algo=AlgoConfig(batch_size=64), steps=900, warmup_steps=300,
                      log_every=300, eval_every=900, eval_matches=2, checkpoint_every=450,
                      opponent="mixed", demo_steps=200, demo_batch=16)  # fmt: skip
    out = tmp_path / "phrl"
    PhrlTrainer(cfg, out, name="phrl", phrl=PhrlConfig(sppn_batch=8)).run()
    manifest = validate_bundle(out).manifest
    assert manifest.kind == "phrl" and manifest.training["method"] == "phrl"
    assert manifest.training["command"].startswith("vsss train phrl --steps 900")
    report = play_match(make_team(out), make_team("random"), cfg=ArenaConfig(match_steps=200))
    assert report.steps == 200 and report.faults == {"blue": 0, "yellow": 0}
    header, *rows = (out / "training" / "metrics.csv").read_text().splitlines()
    assert header.endswith("sppn_loss,sppn_top1,sppn_top2,d2_pairs") and len(rows) == 3
    assert rows[-1].split(",")[-4] != "nan"  # the SPPN trained
    resumed = PhrlTrainer.resume(out, steps=1000)
    assert resumed.phrl.sppn_batch == 8 and resumed.step == 900
    before = {k: v.clone() for k, v in resumed.sppn.state_dict().items()}
    fresh = PhrlTrainer(cfg, tmp_path / "fresh", name="fresh")
    assert any(not np.array_equal(before[k], v) for k, v in fresh.sppn.state_dict().items())
    resumed.run()
    assert validate_bundle(out).manifest.version == "1.1.0"
