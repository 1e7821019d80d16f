"""`vsss experiment paper` end to end on tiny bundles and short matches."""

from __future__ import annotations

from pathlib import Path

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


def _tiny(trainer_cls, algo: str, out, seed: int = 0, **kw):
    cfg = TrainConfig(algo=AlgoConfig(algo=algo, batch_size=32), steps=150, warmup_steps=100,
                      eval_every=0, checkpoint_every=0, opponent="random", seed=seed)  # fmt: skip
    trainer_cls(cfg, out, name=out.name, **kw).run()
    return out


@pytest.mark.slow
def test_the_paper_experiments_run_and_write_their_document(league_env, tmp_path):
    short = ArenaConfig(match_steps=60)
    phrl = tuple(_tiny(PhrlTrainer, "maddpg", tmp_path / f"phrl-s{i}", seed=i,
                       phrl=PhrlConfig(sppn_batch=4)) for i in range(2))  # fmt: skip
    nn, _ = adapt_coach(phrl[0], tmp_path / "phrl-nn", opponents=["random"], matches=2,
                        coach="nn", adapt=AdaptConfig(epochs=1), cfg=short)  # fmt: skip
    rn, _ = adapt_coach(phrl[0], tmp_path / "phrl-rn", opponents=["random"], matches=1,
                        coach="rn")  # fmt: skip
    sd, _ = adapt_coach(phrl[0], tmp_path / "phrl-sd", opponents=["random"], matches=2,
                        coach="sppn-decel", adapt=AdaptConfig(epochs=1), cfg=short,
                        stride=10)  # fmt: skip
    matd3 = tuple(_tiny(Trainer, "matd3", tmp_path / f"matd3-s{i}", seed=i) for i in range(2))
    setup = PaperSetup(phrl=phrl, phrl_nn=nn, phrl_rn=rn, phrl_sd=sd, matd3=matd3,
                       maddpg=_tiny(Trainer, "maddpg", tmp_path / "maddpg"),
                       matches=2, workers=1, match_steps=60)  # fmt: skip
    first = rq1(setup)
    assert [(g.label.split("@")[0], g.opponent.split("@")[0]) for g in first] == [
        ("phrl-s0", "matd3-s0"), ("phrl-s1", "matd3-s1")]  # fmt: skip
    for g in first:
        assert g.table["wins"] + g.table["draws"] + g.table["losses"] == 2
        assert len(g.kpis) == 2 and len(g.goal_diff) == 2 and len(g.units) == 2
        assert 1 <= g.distinct <= 2  # the standard profile by default
        # one KPI row per game, in the order of the games: the goals agree with the score
        np.testing.assert_array_equal(g.per_match("goals") - g.per_match("opponent_goals"),
                                      g.goal_diff)  # fmt: skip
    second = rq2(setup, tmp_path / "work")
    for method in ("P-HRL (coach adapted)", "MATD3 (fine-tuned)"):
        assert sorted(second[method]) == [0, 5, 10]
        assert all(len(games) == 2 for games in second[method].values())
    # each seed's fine-tuned MATD3 played 10 matches' worth of env steps against MADDPG
    for i in range(2):
        tuned = Trainer.resume(tmp_path / "work" / f"seed-{i}" / "matd3-finetune")
        assert tuned.step == 150 + 10 * 60 and tuned.cfg.opponent == str(setup.maddpg)
        assert tuned.cfg.seed == i
    third = rq3(setup)
    assert set(third) == {"SPPN", "NN", "RN", "SPPN+decel"}
    assert all(r.pairs > 0 for r in third.values())
    assert all(1 <= r.matches <= 2 and r.t_p == 30 for r in third.values())
    doc = write_report(setup, first, second, third, tmp_path / "docs" / "results.md",
                       notes="Because the bundles are tiny.")  # fmt: skip
    text = doc.read_text()
    for heading in ("## RQ1", "## RQ2", "## RQ3 (Table II)", "Because the bundles are tiny."):
        assert heading in text
    assert "--variation standard" in text and "under the `standard` variation profile" in text
    assert "with 2 training seed(s) of each method" in text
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


def _gauntlet(rng: np.random.Generator, n: int, label: str = "us") -> Gauntlet:
    def kpis() -> pd.DataFrame:
        names = ("goals", "possession", "passes", "interceptions")
        return pd.DataFrame({k: rng.integers(0, 5, size=n).astype(float) for k in names})

    diff = rng.integers(-2, 3, size=n).astype(float)
    table = pd.Series({"wins": int((diff > 0).sum()), "draws": int((diff == 0).sum()),
                       "losses": int((diff < 0).sum())})  # fmt: skip
    return Gauntlet(label, "them", table, kpis(), kpis(), diff, n, np.arange(n) // 2)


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
    rq2_results = {m: {k: [_gauntlet(rng, 4)] for k in (0, 5, 10)}
                   for m in ("P-HRL (coach adapted)", "MATD3 (fine-tuned)")}  # fmt: skip
    # RN's pairs come from 8 of the 10 matches, with more pairs in some than in others
    ten, uneven = np.repeat(np.arange(10), 20), np.repeat(np.arange(8), np.arange(8) + 3)
    rq3_results = {"SPPN": _predictions(rng, "SPPN", ten), "NN": _predictions(rng, "NN", ten),
                   "RN": _predictions(rng, "RN", uneven)}  # fmt: skip
    doc = write_report(setup, [_gauntlet(rng, 4)], rq2_results, rq3_results, tmp_path / "r.md")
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


def test_rq1_and_rq2_show_each_seed_and_pool_them_over_seeds_and_pairs(tmp_path):
    from league.experiments import pooled

    rng = np.random.default_rng(3)
    rq1_results = [_gauntlet(rng, 10, f"phrl-s{i}") for i in range(3)]
    rq2_results = {m: {k: [_gauntlet(rng, 10) for _ in range(3)] for k in (0, 5, 10)}
                   for m in ("P-HRL (coach adapted)", "MATD3 (fine-tuned)")}  # fmt: skip
    episodes = np.repeat(np.arange(10), 5)
    rq3_results = {c: _predictions(rng, c, episodes) for c in ("SPPN", "NN", "RN")}
    setup = PaperSetup(phrl=("a", "b", "c"), matd3=("d", "e", "f"), matches=10, match_steps=60)
    text = write_report(setup, rq1_results, rq2_results, rq3_results, tmp_path / "r.md").read_text()
    rq1_text = text[text.index("## RQ1") : text.index("## RQ2")]
    for i, g in enumerate(rq1_results):  # one row per seed pair, its interval over its pairs
        mean, lo, hi = pooled([g], "goal_diff")
        assert f"| {i} | `phrl-s{i}` | `them` | 10 | " in rq1_text
        assert f"| {mean:+.2f} [{lo:+.2f}, {hi:+.2f}] |" in rq1_text
    mean, lo, hi = pooled(rq1_results, "goal_diff")
    assert f"| goal difference per match | {mean:+.2f} [{lo:+.2f}, {hi:+.2f}] |" in rq1_text
    wins = sum(int(g.table["wins"]) for g in rq1_results)
    assert f"| W / D / L | {wins} (" in rq1_text
    rq2_text = text[text.index("## RQ2") : text.index("## RQ3")]
    games = rq2_results["MATD3 (fine-tuned)"][5]
    per_seed = ", ".join(f"{g.goal_diff.mean():+.2f}" for g in games)
    mean, lo, hi = pooled(games, "goal_diff")
    assert "| MATD3 (fine-tuned) | 5 | " in rq2_text
    assert f"| {per_seed} | {mean:+.2f} [{lo:+.2f}, {hi:+.2f}] |" in rq2_text
    assert "of the 3 training seeds" in rq2_text


def test_paper_setup_pairs_the_seeds():
    setup = PaperSetup(phrl="x", matd3=["y"])
    assert setup.phrl == (Path("x"),) and setup.matd3 == (Path("y"),) and setup.seeds == 1
    with pytest.raises(ValueError, match="got 2 and 1"):
        PaperSetup(phrl=("a", "b"), matd3=("c",))
    with pytest.raises(ValueError, match="got 0 and 0"):
        PaperSetup(phrl=(), matd3=())


def test_the_default_setup_is_the_shipped_seeds_of_the_paper(tmp_path):
    # the first P-HRL seed's controllers carry RQ3's NN, RN and SPPN-over-deceleration
    # coaches; every default is a valid bundle, so a plain `vsss experiment paper` runs
    from agents.bundle import validate_bundle

    setup = PaperSetup()
    assert setup.seeds == 3
    kinds = {p.name: validate_bundle(p).manifest.kind for p in setup.bundles}
    assert kinds == {"phrl-s0": "phrl", "phrl-s1": "phrl", "phrl-s2": "phrl",
                     "phrl-s0-nn": "phrl", "phrl-s0-rn": "phrl", "phrl-s0-sd": "phrl",
                     "matd3-s0": "mlp", "matd3-s1": "mlp", "matd3-s2": "mlp",
                     "maddpg-s0b": "mlp"}  # fmt: skip
    for m in setup.matd3:  # RQ2 resumes each MATD3 run
        assert (m / "training" / "state.safetensors").is_file()
