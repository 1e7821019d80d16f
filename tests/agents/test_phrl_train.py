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


def _record_d2(trainer: PhrlTrainer) -> list[tuple[np.ndarray, int]]:
    """The (observation, label) pairs the trainer adds to D2 from now on, as it adds them."""
    added: list[tuple[np.ndarray, int]] = []
    real_add = trainer.d2.add
    trainer.d2.add = lambda obs, label, episode=None: (
        added.append((obs.copy(), label)),
        real_add(obs, label, episode=episode),
    )
    return added


def test_d2_pairs_are_labelled_with_the_ball_zone_t_p_steps_later(tmp_path):
    cfg = TrainConfig(algo=AlgoConfig(batch_size=10_000), steps=400, warmup_steps=400,
                      eval_every=0, checkpoint_every=0, opponent="random")  # fmt: skip
    trainer = PhrlTrainer(cfg, tmp_path / "p", name="p", phrl=PhrlConfig(t_p=10))
    added = _record_d2(trainer)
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


@pytest.mark.parametrize("envs", [1, 3])
def test_in_match_mode_no_d2_pair_spans_a_restart(tmp_path, envs):
    # the evaluated game: kickoffs after goals and free-ball re-placements move the ball, so a
    # D2 pair whose T_p window holds one would label the play before it with a placement
    cfg = TrainConfig(algo=AlgoConfig(batch_size=10_000), steps=3000, warmup_steps=3000,
                      eval_every=0, checkpoint_every=0, opponent="random", arena="match",
                      envs=envs, rsoccer_share=0.0)  # fmt: skip
    trainer = PhrlTrainer(cfg, tmp_path / "p", name="p", phrl=PhrlConfig(t_p=10))
    seen: dict[int, list[tuple[int, bool, np.ndarray]]] = {}  # match -> (t, restart, row)
    begin, extras = trainer.begin_episode, trainer.extras

    def on_begin(obs, *, match=0):
        seen.setdefault(match, []).append((0, False, np.array(obs[0], dtype=np.float32)))
        return begin(obs, match=match)

    def on_extras(next_obs, done, *, demo, match=0, restart=False):
        t = seen[match][-1][0] + 1
        seen[match].append((t, restart, np.array(next_obs[0], dtype=np.float32)))
        return extras(next_obs, done, demo=demo, match=match, restart=restart)

    trainer.begin_episode, trainer.extras = on_begin, on_extras
    added = _record_d2(trainer)
    trainer.run()
    # the rule, from the log: a pair every 10 steps of an episode unless a restart came after
    # its observation, up to and including the step of its label
    expected, restarts = [], 0
    for log in seen.values():
        starts = [i for i, (t, _, _) in enumerate(log) if t == 0] + [len(log)]
        for a, b in zip(starts[:-1], starts[1:], strict=True):
            episode = log[a:b]
            restarts += sum(r for _, r, _ in episode)
            for i in range(0, len(episode) - 10, 10):
                if not any(r for _, r, _ in episode[i + 1 : i + 11]):
                    label = int(zone_label(episode[i + 10][2], ArenaConfig()))
                    expected.append((episode[i][2], label))
    assert restarts >= 2  # the run did restart play, so the cut was exercised
    key = lambda pairs: sorted((p[0].tobytes(), p[1]) for p in pairs)  # noqa: E731
    assert len(added) == len(expected) > 100 and key(added) == key(expected)


def test_demonstrations_are_relabelled_with_the_current_coach(tmp_path):
    from agents.phrl.coach import DEFENSE, OFFENSE, relabel_demonstrations
    from arena.zones import zone_centroid

    cfg = TrainConfig(algo=AlgoConfig(batch_size=10_000, bc_weight=1.0), steps=1,
                      warmup_steps=1, eval_every=0, checkpoint_every=0, opponent="random",
                      arena="match", demo_steps=1500)  # fmt: skip
    trainer = PhrlTrainer(cfg, tmp_path / "p", name="p")
    demos = trainer.demos = trainer._collect_demos()  # what `run` collects first
    n = len(demos)
    d = {"obs": demos.obs[:n], "next_obs": demos.next_obs[:n], "rewards": demos.rewards[:n],
         "done": demos.done[:n], "cond": demos.extra["cond"][:n]}  # fmt: skip
    # a predictor sure of one zone, far from where the play was
    probs = np.zeros((n, 36))
    probs[:, 0] = 1.0
    out = relabel_demonstrations(d, probs, probs, weight=1.0, cfg=ArenaConfig())
    fresh = out["cond"]
    defense = (d["cond"][:, 0, DEFENSE] == 1) & (fresh[:, 0, DEFENSE] == 1)
    offense = fresh[:, 0, OFFENSE] == 1
    assert defense.sum() > 100 and offense.sum() > 0
    # in defence every target is the ball, whatever the prediction: nothing changes, and
    # the Eq. 1 term read back from the stored g is the one the env paid
    np.testing.assert_allclose(fresh[defense], d["cond"][defense], atol=1e-6)
    np.testing.assert_allclose(out["rewards"][defense], d["rewards"][defense], atol=1e-4)
    # in offence the robots without the ball now head for zone 0's centroid
    i = int(np.flatnonzero(offense)[0])
    free = fresh[i, :, 2] == 0
    pos = d["obs"][i, :, 4:6] * 0.9
    want = (zone_centroid(0, ArenaConfig()) - pos[free]) / 0.9
    np.testing.assert_allclose(fresh[i, free, 3:5], np.clip(want, -2.4, 2.4), atol=1e-5)
    # the trainer relabels what it samples with its SPPN's predictions (here: zone 0)
    import torch

    trainer.sppn.probs = lambda x: torch.nn.functional.one_hot(
        torch.zeros(len(x), dtype=torch.long), 36
    ).float()
    seen = []
    real = trainer.learner.update
    trainer.learner.update = lambda batch, demo, actor=True: (
        seen.append(demo) or real(batch, demo, actor=actor)
    )
    trainer.buffer.add(d["obs"][0], demos.actions[0], d["rewards"][0], d["next_obs"][0], False,
                       cond=d["cond"][0], next_cond=d["cond"][0])  # fmt: skip
    sample = demos.sample(64, np.random.default_rng(0))
    trainer.update(dict(sample))
    want = relabel_demonstrations({k: v.numpy() for k, v in sample.items()}, probs[:64],
                                  probs[:64], weight=1.0, cfg=ArenaConfig())  # fmt: skip
    for key in ("cond", "next_cond", "rewards"):
        np.testing.assert_allclose(seen[0][key].numpy(), want[key], atol=1e-6)
    assert not np.array_equal(seen[0]["cond"].numpy(), sample["cond"].numpy())
