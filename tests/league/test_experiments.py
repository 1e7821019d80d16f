"""`vsss experiment paper` end to end on tiny bundles and short matches."""

from __future__ import annotations

import pytest

from agents.marl.algo import AlgoConfig
from agents.marl.train import TrainConfig, Trainer
from agents.phrl.adapt import AdaptConfig, adapt_coach
from agents.phrl.train import PhrlConfig, PhrlTrainer
from analytics.stats import wilson_interval
from arena.config import ArenaConfig
from league.experiments import PaperSetup, rq1, rq2, rq3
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
    assert set(third) == {"SPPN", "NN", "RN"} and all(r["pairs"] > 0 for r in third.values())
    doc = write_report(setup, first, second, third, tmp_path / "docs" / "results.md",
                       notes="Because the bundles are tiny.")  # fmt: skip
    text = doc.read_text()
    for heading in ("## RQ1", "## RQ2", "## RQ3 (Table II)", "Because the bundles are tiny."):
        assert heading in text
    assert "--variation standard" in text and "under the `standard` variation profile" in text
    assert "Distinct games (different trajectories) per comparison: " in text
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]]
            for line in text.splitlines() if line.startswith("| ")}  # fmt: skip
    for coach, result in third.items():  # our measured accuracy, each beside the paper's
        top1, top2, pairs = rows[coach][1], rows[coach][2], rows[coach][3]
        hits = result["top1"]
        low, high = wilson_interval(float(hits.sum()), len(hits))
        assert top1 == f"{hits.mean():.2f} [{low:.2f}, {high:.2f}]"
        assert top2.startswith(f"{result['top2'].mean():.2f} [")
        assert int(pairs) == result["pairs"]
    assert (tmp_path / "docs" / "results" / "rq2-goal-difference.png").stat().st_size > 1000
