"""Coach-only training: the collected pairs, frozen controllers, and the ablation coaches."""

from __future__ import annotations

import numpy as np
import pytest

from agents.bundle import load_bundle, validate_bundle
from agents.phrl.adapt import AdaptConfig, adapt_coach, collect_pairs
from agents.phrl.predict import zone_label
from arena.config import ArenaConfig

SHORT = ArenaConfig(match_steps=300)


def test_pairs_are_every_t_p_steps_labelled_with_the_next_ball_zone(phrl_bundle):
    data = collect_pairs(phrl_bundle, ["random"], 2, cfg=SHORT)
    # 300 steps: observations at steps 0, 30, ..., 300, i.e. 10 labelled pairs per match
    # (fewer only if a goal cut a window)
    total = len(data) + data.n_held_out
    # one of the two matches is held out whole (an episode-level hold-out)
    assert 14 <= total <= 20 and len(set(data.episodes(held_out=True).tolist())) == 1
    assert set(data.episodes(held_out=True).tolist()).isdisjoint(data.episodes().tolist())
    obs, labels = data.sample(64, np.random.default_rng(0))
    assert obs.shape == (64, 40) and int(labels.min()) >= 0 and int(labels.max()) < 36
    # the stored observations are real ones: not all the ball in one zone
    assert len(np.unique(zone_label(obs.numpy(), SHORT))) > 1


@pytest.mark.parametrize("coach", ["sppn", "nn", "rn", "sppn-decel"])
def test_a_coach_trains_on_frozen_controllers(phrl_bundle, tmp_path, coach):
    stride = 10 if coach == "sppn-decel" else None
    out, record = adapt_coach(phrl_bundle, tmp_path / coach, opponents=["random", "still"],
                              matches=2, coach=coach, adapt=AdaptConfig(epochs=3),
                              cfg=SHORT, stride=stride)  # fmt: skip
    new, old = validate_bundle(out), load_bundle(phrl_bundle)
    assert new.manifest.architecture["coach"] == coach
    assert record["stride"] == (stride or 30) and record["variation"] == "deterministic"
    assert new.files["controller.safetensors"] == old.files["controller.safetensors"]
    assert new.manifest.training["from_sha256"] == old.sha256
    if coach == "rn":
        assert "coach.safetensors" not in new.files and "pairs" not in record
    else:
        assert record["pairs"] > 0 and 0 <= record["after_top1"] <= record["after_top2"] <= 1
        assert new.files["coach.safetensors"] != old.files["coach.safetensors"]


def test_adapting_needs_a_phrl_bundle_and_a_known_coach(phrl_bundle, tmp_path):
    from agents.registry import shipped_bundles

    mlp = next(p for p in shipped_bundles() if p.name.startswith("maddpg"))
    with pytest.raises(ValueError, match="is a mlp bundle, not a P-HRL"):
        adapt_coach(mlp, tmp_path / "x", opponents=["random"], matches=1)
    with pytest.raises(ValueError, match="unknown coach 'oracle'"):
        adapt_coach(phrl_bundle, tmp_path / "y", opponents=["random"], matches=1,
                    coach="oracle")  # fmt: skip
    with pytest.raises(ValueError, match="at least one match"):
        collect_pairs(phrl_bundle, ["random"], 0)


def test_no_pair_spans_a_restart() -> None:
    """A free ball's re-placement moves the ball as a goal's kickoff does: the window it cuts
    gives no pair (only a goal did before), and the re-placed state starts the next one."""
    from agents.phrl.d2 import PredictionBuffer, WindowPairs

    buffer = PredictionBuffer(100, holdout_every=1000)
    windows = WindowPairs(3, SHORT, buffer)
    rows = np.zeros((13, 40), dtype=np.float32)
    rows[:, 0] = np.linspace(-0.9, 0.9, 13)  # the ball's x, normalised: a zone per step
    restarts = {7, 9}  # a free ball mid-window, then one on a window's own step
    for step, row in enumerate(rows):
        windows.see(step, row, restart=step in restarts)
    # windows 0-3 and 3-6 are whole; 6-9 is cut at 7; the state re-placed at 9 starts 9-12
    assert len(buffer) == 3
    obs, labels = buffer.sample(300, np.random.default_rng(0))
    starts = {round(float(x), 4) for x in obs[:, 0]}
    assert starts == {round(float(rows[k, 0]), 4) for k in (0, 3, 9)}
    expected = {int(zone_label(rows[k], SHORT)) for k in (3, 6, 12)}
    assert {int(v) for v in labels} == expected
