"""P-HRL training (Algorithm 1): D2's labels, the subtask conditioning in D1, and a smoke run."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from agents.bundle import validate_bundle
from agents.marl.algo import AlgoConfig
from agents.marl.train import TrainConfig
from agents.phrl.coach import COND_DIM
from agents.phrl.d2 import PredictionBuffer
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
    # one window per T_p steps, so each pair's label is the next pair's ball
    phrl = PhrlConfig(t_p=10, d2_stride=10)
    trainer = PhrlTrainer(cfg, tmp_path / "p", name="p", phrl=phrl)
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
    # the SPPN refitted every 300 steps, once a held-out episode has come: every second
    # episode here, as the run is too short for ten
    trainer = PhrlTrainer(cfg, out, name="phrl", phrl=PhrlConfig(sppn_batch=8, sppn_fit_every=300))
    trainer.d2 = PredictionBuffer(10_000, holdout_every=2)
    trainer.run()
    manifest = validate_bundle(out).manifest
    assert manifest.kind == "phrl" and manifest.training["method"] == "phrl"
    assert manifest.training["command"].startswith("vsss train phrl --steps 900")
    report = play_match(make_team(out), make_team("random"), cfg=ArenaConfig(match_steps=200))
    assert report.steps == 200 and report.faults == {"blue": 0, "yellow": 0}
    with (out / "training" / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 3 and rows[-1]["sppn_loss"] != "nan"  # the SPPN trained
    # its held-out accuracy is recorded beside the baselines' on the same pairs
    assert all(0 <= float(rows[-1][k]) <= 1 for k in ("sppn_top1", "decel_top1",
                                                       "persistence_top1"))  # fmt: skip
    resumed = PhrlTrainer.resume(out, steps=1000)
    assert resumed.phrl.sppn_batch == 8 and resumed.step == 900
    before = {k: v.clone() for k, v in resumed.sppn.state_dict().items()}
    fresh = PhrlTrainer(cfg, tmp_path / "fresh", name="fresh")
    assert any(not np.array_equal(before[k], v) for k, v in fresh.sppn.state_dict().items())
    resumed.run()
    assert validate_bundle(out).manifest.version == "1.1.0"


@pytest.mark.parametrize(("envs", "stride"), [(1, 10), (3, 10), (3, 1)])
def test_in_match_mode_no_d2_pair_spans_a_restart(tmp_path, envs, stride):
    # the evaluated game: kickoffs after goals and free-ball re-placements move the ball, so a
    # D2 pair whose T_p window holds one would label the play before it with a placement
    cfg = TrainConfig(algo=AlgoConfig(batch_size=10_000), steps=3000, warmup_steps=3000,
                      eval_every=0, checkpoint_every=0, opponent="random", arena="match",
                      envs=envs, rsoccer_share=0.0)  # fmt: skip
    phrl = PhrlConfig(t_p=10, d2_stride=stride)
    trainer = PhrlTrainer(cfg, tmp_path / "p", name="p", phrl=phrl)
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
    # the rule, from the log: a pair every `stride` steps of an episode unless a restart came
    # after its observation, up to and including the step of its label 10 steps on
    expected, restarts = [], 0
    for log in seen.values():
        starts = [i for i, (t, _, _) in enumerate(log) if t == 0] + [len(log)]
        for a, b in zip(starts[:-1], starts[1:], strict=True):
            episode = log[a:b]
            restarts += sum(r for _, r, _ in episode)
            for i in range(0, len(episode) - 10, stride):
                if not any(r for _, r, _ in episode[i + 1 : i + 11]):
                    label = int(zone_label(episode[i + 10][2], ArenaConfig()))
                    expected.append((episode[i][2], label))
    assert restarts >= 2  # the run did restart play, so the cut was exercised
    key = lambda pairs: sorted((p[0].tobytes(), p[1]) for p in pairs)  # noqa: E731
    assert len(added) == len(expected) > 100 * (10 // stride) and key(added) == key(expected)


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


def _persistent_pairs(trainer: PhrlTrainer, episodes: range, rng: np.random.Generator) -> None:
    """Add 200 pairs per episode whose label is the zone the ball is in now (learnable)."""
    for e in episodes:
        obs = rng.uniform(-1, 1, size=(200, 40)).astype(np.float32)
        labels = np.array([zone_label(o, ArenaConfig()) for o in obs])
        trainer.d2.add(obs, labels, episode=e)


def test_the_sppn_is_refitted_with_early_stopping_on_held_out_episodes(tmp_path, monkeypatch):
    import torch

    import agents.phrl.train as phrl_train
    from agents.phrl.sppn import evaluate_predictor

    cfg = TrainConfig(algo=AlgoConfig(batch_size=64), steps=1, warmup_steps=1, eval_every=0,
                      checkpoint_every=0, opponent="random")  # fmt: skip
    phrl = PhrlConfig(sppn_fit_every=100, sppn_epochs=40, sppn_patience=3,
                      sppn_weight_decay=1e-3)  # fmt: skip
    trainer = PhrlTrainer(cfg, tmp_path / "p", name="p", phrl=phrl)
    fits = []
    real_fit = phrl_train.fit_predictor
    monkeypatch.setattr(
        phrl_train,
        "fit_predictor",
        lambda model, data, fit: fits.append(fit) or real_fit(model, data, fit),
    )
    rng = np.random.default_rng(0)
    _persistent_pairs(trainer, range(9), rng)  # episodes 0-8: none held out
    before = {k: v.clone() for k, v in trainer.sppn.state_dict().items()}
    trainer.step = 100
    trainer._refit()  # no held-out episode yet: early stopping could not work, so it waits
    assert not fits and trainer._next_fit == 100
    assert all(torch.equal(before[k], v) for k, v in trainer.sppn.state_dict().items())
    _persistent_pairs(trainer, range(9, 30), rng)  # episodes 9, 19 and 29 are held out
    held = trainer.d2.held_out()
    start = evaluate_predictor(trainer.sppn, *held)
    trainer._refit()
    assert len(fits) == 1 and fits[0].weight_decay == 1e-3 and fits[0].patience == 3
    assert trainer._next_fit == 200
    after = evaluate_predictor(trainer.sppn, *held)
    assert after["top1"] > start["top1"] + 0.2
    # the weights kept are the best epoch's, whose held-out loss is the one recorded
    assert after["loss"] == pytest.approx(trainer._sppn_loss, rel=1e-6)


def test_a_run_saved_before_the_refits_resumes_as_it_trained(tmp_path):
    import json

    cfg = TrainConfig(algo=AlgoConfig(batch_size=64), steps=10, warmup_steps=10, eval_every=0,
                      checkpoint_every=0, opponent="random")  # fmt: skip
    out = tmp_path / "old"
    PhrlTrainer(cfg, out, name="old").run()
    path = out / "training" / "state.json"
    meta = json.loads(path.read_text())
    for key in ("d2_stride", "sppn_fit_every", "sppn_epochs", "sppn_weight_decay",
                "sppn_patience", "relabel_demos", "coach"):  # fmt: skip
        del meta["extra"]["phrl"][key]
    del meta["extra"]["sppn_fits"], meta["extra"]["sppn_next_fit"]
    path.write_text(json.dumps(meta))
    resumed = PhrlTrainer.resume(out, steps=20)
    # one window per T_p and one SPPN step per controller update, as such runs trained
    assert resumed.phrl.d2_stride == resumed.phrl.t_p and resumed.phrl.sppn_fit_every == 0
    assert not resumed.phrl.relabel_demos and resumed.phrl.coach == "sppn"
    # a run saved with them keeps its own
    PhrlTrainer(cfg, tmp_path / "new", name="new").run()
    new = PhrlTrainer.resume(tmp_path / "new", steps=20)
    assert new.phrl == PhrlConfig() and new.phrl.d2_stride == 1 and new.phrl.sppn_fit_every


def test_a_run_with_the_mixed_coach_trains_exports_and_resumes_it(tmp_path):
    import torch

    from agents.phrl.sppn import DecelSPPN

    cfg = TrainConfig(algo=AlgoConfig(batch_size=64), steps=10, warmup_steps=10, eval_every=0,
                      checkpoint_every=0, opponent="random")  # fmt: skip
    out = tmp_path / "mixed"
    trainer = PhrlTrainer(cfg, out, name="mixed", phrl=PhrlConfig(coach="sppn-decel", t_p=20))
    assert isinstance(trainer.sppn, DecelSPPN) and trainer.sppn.t_p == 20
    trainer.run()
    manifest = validate_bundle(out).manifest
    assert manifest.architecture["coach"] == "sppn-decel"
    assert manifest.training["coach"] == "sppn-decel" and "--coach sppn-decel" in (
        manifest.training["command"])  # fmt: skip
    resumed = PhrlTrainer.resume(out, steps=20)
    assert isinstance(resumed.sppn, DecelSPPN) and resumed.sppn.t_p == 20
    for key, value in trainer.sppn.state_dict().items():
        assert torch.equal(resumed.sppn.state_dict()[key], value), key
    assert resumed.eval_team().coach_kind == "sppn-decel"


@pytest.mark.parametrize(
    ("field", "value"),
    [("d2_stride", 0), ("d2_stride", 31), ("sppn_fit_every", -1), ("sppn_epochs", 0),
     ("sppn_patience", 0), ("sppn_weight_decay", float("nan")), ("sppn_weight_decay", -1.0),
     ("coach", "rn"), ("coach", "")],
)  # fmt: skip
def test_bad_sppn_settings_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        PhrlConfig(**{field: value})
