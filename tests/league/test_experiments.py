"""`vsss experiment paper` end to end on tiny bundles and short matches."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from agents.marl.algo import AlgoConfig
from agents.marl.train import TrainConfig, Trainer
from agents.phrl.adapt import AdaptConfig, adapt_coach
from agents.phrl.predict import (
    ball_extrapolation,
    baseline_accuracies,
    baseline_hits,
    zone_label,
)
from agents.phrl.train import PhrlConfig, PhrlTrainer
from analytics.stats import wilson_interval
from arena.config import ArenaConfig
from arena.observe import OBS_SIZE
from league.experiments import (
    PREDICTORS,
    CoachPredictions,
    Gauntlet,
    PaperSetup,
    accuracy_ci,
    rq1,
    rq2,
    rq3,
)
from league.experiments_report import write_report


def _tiny(trainer_cls, algo: str, out, **kw):
    cfg = TrainConfig(algo=AlgoConfig(algo=algo, batch_size=32), steps=150, warmup_steps=100,
                      eval_every=0, checkpoint_every=0, opponent="random")  # fmt: skip
    trainer_cls(cfg, out, name=out.name, **kw).run()
    return out


@pytest.mark.slow
def test_the_paper_experiments_run_and_write_their_document(league_env, tmp_path):
    short = ArenaConfig(match_steps=60)
    phrl = _tiny(PhrlTrainer, "maddpg", tmp_path / "phrl", phrl=PhrlConfig(sppn_batch=4))
    nn, _ = adapt_coach(phrl, tmp_path / "phrl-nn", opponents=["random"], matches=2, coach="nn",
                        adapt=AdaptConfig(epochs=1), cfg=short)  # fmt: skip
    rn, _ = adapt_coach(phrl, tmp_path / "phrl-rn", opponents=["random"], matches=1, coach="rn")
    setup = PaperSetup(phrl=phrl, phrl_nn=nn, phrl_rn=rn,
                       matd3=_tiny(Trainer, "matd3", tmp_path / "matd3"),
                       maddpg=_tiny(Trainer, "maddpg", tmp_path / "maddpg"),
                       matches=2, workers=1, match_steps=60)  # fmt: skip
    first = rq1(setup)
    assert first.table["wins"] + first.table["draws"] + first.table["losses"] == 2
    assert len(first.kpis) == 2 and len(first.goal_diff) == 2
    assert 1 <= first.distinct <= 2  # the standard profile by default
    second = rq2(setup, tmp_path / "work")
    for method in ("P-HRL (coach adapted)", "MATD3 (fine-tuned)"):
        assert sorted(second[method]) == [0, 5, 10]
    # the fine-tuned MATD3 played 10 matches' worth of env steps against MADDPG
    tuned = Trainer.resume(tmp_path / "work" / "matd3-finetune")
    assert tuned.step == 150 + 10 * 60 and tuned.cfg.opponent == str(setup.maddpg)
    third = rq3(setup)
    assert set(third) == {"SPPN", "NN", "RN"} and all(r.pairs > 0 for r in third.values())
    assert all(1 <= r.matches <= 2 and r.t_p == 30 for r in third.values())
    doc = write_report(setup, first, second, third, tmp_path / "docs" / "results.md",
                       notes="Because the bundles are tiny.")  # fmt: skip
    text = doc.read_text()
    for heading in ("## RQ1", "## RQ2", "## RQ3 (Table II)", "Because the bundles are tiny."):
        assert heading in text
    assert "--variation standard" in text and "under the `standard` variation profile" in text
    assert "Distinct games (different trajectories) per comparison: " in text
    rows = _accuracy_rows(text)
    for coach, result in third.items():  # our measured accuracy, each beside the paper's
        for k in (1, 2):
            matches, pairs, *cells, _paper = rows[coach, f"top-{k}"]
            assert (int(matches), int(pairs)) == (result.matches, result.pairs)
            assert cells == [_cell(result.accuracy(p, k)) for p in PREDICTORS]
            assert cells[0].startswith(f"{result.hits('coach', k).mean():.2f} [")
    assert (tmp_path / "docs" / "results" / "rq2-goal-difference.png").stat().st_size > 1000


def _cell(stats: tuple[float, float, float]) -> str:
    return "{:.2f} [{:.2f}, {:.2f}]".format(*stats)


def _accuracy_rows(text: str) -> dict[tuple[str, str], list[str]]:
    """The RQ3 accuracy table's rows, by (coach, "top-k"): matches, pairs, the cells."""
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.split("|")[1:-1]]
        if line.startswith("| ") and len(cells) > 4 and cells[3].startswith("top-"):
            rows[cells[0], cells[3]] = [cells[1], cells[2], *cells[4:]]
    return rows


def test_accuracy_intervals_resample_whole_matches():
    episodes = np.repeat(np.arange(10), 20)
    # matches that agree within themselves: 5 all right, 5 all wrong, 200 pairs in all
    agreeing = episodes < 5
    mean, low, high = accuracy_ci(agreeing, episodes)
    wilson_low, wilson_high = wilson_interval(float(agreeing.sum()), len(agreeing))
    assert mean == 0.5 and low < mean < high
    # 10 independent matches, not 200 independent pairs: wider than Wilson on both sides
    assert low < wilson_low - 0.1 and high > wilson_high + 0.1
    assert accuracy_ci(agreeing, episodes) == (mean, low, high)  # the fixed seed
    # the same 100 hits spread evenly: every match scores 0.5, and so does every resample
    even = np.tile(np.arange(20) % 2 == 0, 10)
    assert accuracy_ci(even, episodes) == (0.5, 0.5, 0.5)


def test_baseline_hits_are_per_pair_and_average_to_baseline_accuracies():
    cfg, rng = ArenaConfig(), np.random.default_rng(3)
    obs = rng.uniform(-0.9, 0.9, size=(400, OBS_SIZE))
    labels = zone_label(ball_extrapolation(obs, cfg, t_p=30), cfg)
    labels[::3] = rng.integers(0, 36, size=len(labels[::3]))  # some the baselines miss
    hits = baseline_hits(obs, labels, cfg=cfg, t_p=30)
    assert all(v.shape == (400,) for v in hits.values())
    # the labels are where constant deceleration puts the ball, except every third one
    kept = np.ones(400, dtype=bool)
    kept[::3] = False
    assert hits["decel_top1"][kept].all() and not hits["decel_top1"][~kept].all()
    assert np.all(hits["persistence_top2"] >= hits["persistence_top1"])
    expected = baseline_accuracies(obs, labels, cfg=cfg, t_p=30)
    assert {k: float(v.mean()) for k, v in hits.items()} == expected


def _gauntlet(rng: np.random.Generator, n: int) -> Gauntlet:
    def kpis() -> pd.DataFrame:
        names = ("goals", "possession", "passes", "interceptions")
        return pd.DataFrame({k: rng.integers(0, 5, size=n).astype(float) for k in names})

    table = pd.Series({"wins": n // 2, "draws": 0, "losses": n - n // 2})
    return Gauntlet("us", "them", table, kpis(), kpis(), rng.normal(size=n), n)


def _predictions(rng: np.random.Generator, coach: str, episodes: np.ndarray) -> CoachPredictions:
    """Baselines right about a third of the time, at least once in every match; the coach
    always right (SPPN), as right as the better baseline (NN) or never right (RN)."""
    first = np.r_[True, episodes[1:] != episodes[:-1]]
    base = {f"{name}_top{k}": (rng.random(len(episodes)) < 0.15 * k + 0.05 * j) | first
            for j, name in enumerate(("persistence", "decel")) for k in (1, 2)}  # fmt: skip
    base["persistence_top2"] |= base["persistence_top1"]
    base["decel_top2"] |= base["decel_top1"]
    if coach == "SPPN":
        top = {"top1": np.ones(len(episodes), bool), "top2": np.ones(len(episodes), bool)}
    elif coach == "NN":
        top = {"top1": base["decel_top1"].copy(), "top2": base["decel_top2"].copy()}
    else:
        top = {"top1": np.zeros(len(episodes), bool), "top2": np.zeros(len(episodes), bool)}
    return CoachPredictions(_gauntlet(rng, 4), episodes, 30, **top, **base)


def test_the_report_sets_each_coach_beside_both_baselines(tmp_path):
    rng = np.random.default_rng(0)
    setup = PaperSetup(matches=10, match_steps=60)
    rq2_results = {m: {k: _gauntlet(rng, 4) for k in (0, 5, 10)}
                   for m in ("P-HRL (coach adapted)", "MATD3 (fine-tuned)")}  # fmt: skip
    # RN's pairs come from 8 of the 10 matches, with more pairs in some than in others
    ten, uneven = np.repeat(np.arange(10), 20), np.repeat(np.arange(8), np.arange(8) + 3)
    rq3_results = {"SPPN": _predictions(rng, "SPPN", ten), "NN": _predictions(rng, "NN", ten),
                   "RN": _predictions(rng, "RN", uneven)}  # fmt: skip
    doc = write_report(setup, _gauntlet(rng, 4), rq2_results, rq3_results, tmp_path / "r.md")
    text = doc.read_text()
    rq3_text = text[text.index("## RQ3") :]
    assert ("| coach | matches | pairs | accuracy | coach (ours) | persistence | constant "
            "deceleration | coach (paper) |") in rq3_text  # fmt: skip
    assert "Wilson" not in rq3_text and "For scale" not in rq3_text
    rows = _accuracy_rows(text)
    assert sorted(rows) == [(c, f"top-{k}") for c in ("NN", "RN", "SPPN") for k in (1, 2)]
    assert rows["RN", "top-1"][:2] == ["8", str(sum(range(3, 11)))]
    assert rows["SPPN", "top-2"][:2] == ["10", "200"] and rows["SPPN", "top-2"][-1] == "0.85 ± 0.04"
    for coach, result in rq3_results.items():
        for k in (1, 2):
            assert rows[coach, f"top-{k}"][2:-1] == [
                _cell(accuracy_ci(result.hits(p, k), result.episodes)) for p in PREDICTORS
            ]
    # the text under the table follows from the figures: coach minus the better baseline
    sppn = rq3_results["SPPN"]
    best = max(("persistence", "decel"), key=lambda p: sppn.hits(p, 1).mean())
    diff = accuracy_ci(1.0 - sppn.hits(best, 1), sppn.episodes)
    name = {"persistence": "persistence", "decel": "constant deceleration"}[best]
    assert (f"- SPPN, top-1: 1.00 against {sppn.hits(best, 1).mean():.2f} for {name}, "
            f"{diff[0]:+.2f} [{diff[1]:+.2f}, {diff[2]:+.2f}]: the coach predicts "
            "better.") in rq3_text  # fmt: skip
    for k in (1, 2):
        assert f"- NN, top-{k}: " in rq3_text and f"- RN, top-{k}: " in rq3_text
    assert rq3_text.count("+0.00 [+0.00, +0.00]: no clear difference") == 2  # NN, as decel
    assert rq3_text.count(": the baseline predicts better.") == 2  # RN, never right


def test_coach_predictions_need_one_hit_per_pair():
    rng = np.random.default_rng(1)
    good = _predictions(rng, "NN", np.repeat(np.arange(3), 4))
    assert (good.pairs, good.matches) == (12, 3)
    with pytest.raises(ValueError, match="decel top-2 hits"):
        CoachPredictions(good.games, good.episodes, 30, good.top1, good.top2,
                         good.persistence_top1, good.persistence_top2, good.decel_top1,
                         good.decel_top2[:-1])  # fmt: skip
    with pytest.raises(ValueError, match="expected a predictor"):
        good.hits("stay", 1)
