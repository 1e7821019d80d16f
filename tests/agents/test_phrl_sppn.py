"""P-HRL coach predictors: network shapes and gates, zone labels, the RN coach, the numpy
forward pass against torch, the D2 buffer's split and a few training steps."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from safetensors.numpy import load_file, save_file

from agents.phrl.d2 import PredictionBuffer
from agents.phrl.predict import (
    AWAY,
    BALL,
    HOME,
    RandomNearest,
    adjacent_zones,
    numpy_gates,
    numpy_probs,
    predictor_shapes,
    zone_label,
)
from agents.phrl.sppn import (
    SPPN,
    NNPredictor,
    cross_entropy_step,
    evaluate_predictor,
    predictor_state,
    topk_accuracy,
)
from arena.config import ArenaConfig
from arena.observe import POS_NORM_M

CFG = ArenaConfig()


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _obs(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1.0, 1.0, (n, 40)).astype(np.float32)


def _ball_obs(x_m: float, y_m: float) -> np.ndarray:
    obs = np.zeros(40, dtype=np.float32)
    obs[0:2] = (x_m / POS_NORM_M, y_m / POS_NORM_M)
    return obs


@pytest.mark.parametrize(("cls", "n_gates"), [(SPPN, 3), (NNPredictor, 1)])
def test_predictors_give_zone_logits_probs_and_gates(cls, n_gates):
    model = cls(0)
    obs = torch.from_numpy(_obs(5, 0))
    assert model(obs).shape == (5, 36)
    probs = model.probs(obs)
    assert probs.shape == (5, 36)
    torch.testing.assert_close(probs.sum(dim=1), torch.ones(5))
    assert model.gates(obs).shape == (5, n_gates)
    assert model(obs[0]).shape == (36,)
    with pytest.raises(ValueError, match="40"):
        model(obs[:, :39])


def test_nn_gate_is_fixed_at_one():
    torch.testing.assert_close(NNPredictor(0).gates(torch.zeros(4, 40)), torch.ones(4, 1))


def test_sppn_gates_are_non_negative_sum_to_one_and_depend_on_the_observation():
    gates = SPPN(0).gates(torch.from_numpy(_obs(64, 1)))
    assert (gates >= 0).all()
    torch.testing.assert_close(gates.sum(dim=1), torch.ones(64), atol=1e-6, rtol=0)
    assert gates.std(dim=0).min() > 0


def test_each_expert_reads_only_its_part_of_the_observation():
    model = SPPN(0)
    with torch.no_grad():  # gate everything onto the ball expert (the others get exp(-200))
        model.gate.layers[1].weight.zero_()
        model.gate.layers[1].bias.copy_(torch.tensor([-100.0, -100.0, 100.0]))
    obs = torch.from_numpy(_obs(8, 2))
    base = model(obs)
    for part, changes in ((HOME, False), (AWAY, False), (BALL, True)):
        moved = obs.clone()
        moved[:, part] += 0.5
        assert (not torch.equal(model(moved), base)) is changes


def test_initialisation_is_seeded_and_leaves_the_global_rng_alone():
    rng_state = torch.random.get_rng_state()
    a, b, c = SPPN(3), SPPN(torch.Generator().manual_seed(3)), SPPN(4)
    assert torch.equal(torch.random.get_rng_state(), rng_state)
    for name, value in a.state_dict().items():
        assert torch.equal(value, b.state_dict()[name])
    assert not torch.equal(a.fusion.layers[0].weight, c.fusion.layers[0].weight)


def test_state_names_and_shapes_follow_the_paper_sizes():
    state = predictor_state(SPPN(0))
    assert {k: v.shape for k, v in state.items()} == predictor_shapes("sppn")
    assert state["home.layers.0.weight"].shape == (128, 21)
    assert state["away.layers.0.weight"].shape == (128, 15)
    assert state["ball.layers.0.weight"].shape == (128, 4)
    assert state["gate.layers.1.weight"].shape == (3, 128)
    assert state["fusion.layers.2.weight"].shape == (36, 128)
    assert len(state) == 2 * (3 * 3 + 2 + 3)
    assert all(v.dtype == np.float32 for v in state.values())
    nn_state = predictor_state(NNPredictor(0))
    assert sorted(nn_state) == sorted(predictor_shapes("nn"))
    assert nn_state["expert.layers.0.weight"].shape == (128, 40)


# (x, y) in metres, team frame, and the zone by hand: column 0.25 m wide from x = -0.75,
# row 1.3 / 6 m wide from y = -0.65, index = column * 6 + row
ZONE_CASES = [
    ((-0.74, -0.64), 0),  # own corner at -y
    ((-0.74, 0.64), 5),  # own corner at +y
    ((0.74, -0.64), 30),  # opponent's corner at -y
    ((0.74, 0.64), 35),  # opponent's corner at +y
    ((0.01, 0.01), 21),  # the four zones around the centre spot
    ((-0.01, -0.01), 14),
    ((-0.01, 0.01), 15),
    ((0.01, -0.01), 20),
    ((-0.74, 0.10), 3),  # own goal line
    ((0.74, -0.10), 32),  # opponent's goal line
    ((0.30, 0.64), 29),  # +y side line
    ((-0.30, -0.64), 6),  # -y side line
    ((-0.80, 0.05), 3),  # inside the own goal: the nearest zone
    ((0.82, -0.05), 32),  # inside the opponent's goal
]


@pytest.mark.parametrize(("xy", "expected"), ZONE_CASES)
def test_zone_label_from_metres_and_from_an_observation(xy, expected):
    assert zone_label(np.array(xy), CFG) == expected
    assert zone_label(_ball_obs(*xy), CFG) == expected


def test_zone_label_batches_and_rejects_other_shapes():
    xy = np.array([xy for xy, _ in ZONE_CASES])
    np.testing.assert_array_equal(zone_label(xy, CFG), [z for _, z in ZONE_CASES])
    with pytest.raises(ValueError, match="got"):
        zone_label(np.zeros(3), CFG)


@pytest.mark.parametrize(
    ("zone", "expected"),
    [
        (0, [1, 6, 7]),
        (5, [4, 10, 11]),
        (30, [24, 25, 31]),
        (35, [28, 29, 34]),
        (3, [2, 4, 8, 9, 10]),  # own goal line
        (18, [12, 13, 19, 24, 25]),  # -y side line
        (21, [14, 15, 16, 20, 22, 26, 27, 28]),
    ],
)
def test_adjacent_zones(zone, expected):
    np.testing.assert_array_equal(adjacent_zones(zone), expected)


def test_adjacent_zones_rejects_indices_off_the_grid():
    for bad in (-1, 36):
        with pytest.raises(ValueError, match="0..35"):
            adjacent_zones(bad)


@pytest.mark.parametrize(
    ("xy", "own", "n_adjacent"),
    [((-0.74, -0.64), 0, 3), ((-0.74, 0.10), 3, 5), ((0.01, 0.01), 21, 8)],
)
def test_random_nearest_picks_adjacent_zones_only(xy, own, n_adjacent):
    coach = RandomNearest(CFG)
    rng = np.random.default_rng(0)
    obs = _ball_obs(*xy)
    firsts = set()
    for _ in range(30):
        ranked = coach.ranked(obs, rng)
        assert len(ranked) == n_adjacent and own not in ranked
        cols, rows = np.divmod(ranked, 6)
        assert np.all(np.maximum(abs(cols - own // 6), abs(rows - own % 6)) == 1)
        firsts.add(int(ranked[0]))
        probs = coach.probs(obs, rng)
        assert probs.shape == (36,) and probs.sum() == 1.0
        chosen = np.flatnonzero(probs)
        assert len(chosen) == 2 and np.all(probs[chosen] == 0.5)
        assert set(chosen) <= set(adjacent_zones(own))
    assert len(firsts) > 1  # the top-1 pick is random
    again = RandomNearest(CFG).ranked(obs, np.random.default_rng(7))
    np.testing.assert_array_equal(again, coach.ranked(obs, np.random.default_rng(7)))


@pytest.mark.parametrize("cls", [SPPN, NNPredictor])
def test_numpy_forward_matches_torch(cls, tmp_path):
    model = cls(5)
    path = tmp_path / "coach.safetensors"
    save_file(predictor_state(model), str(path))
    state = load_file(str(path))
    obs = _obs(16, 3)
    with torch.no_grad():
        probs = model.probs(torch.from_numpy(obs)).double().numpy()
        gates = model.gates(torch.from_numpy(obs)).double().numpy()
    out = numpy_probs(state, obs, cls.kind)
    assert out.dtype == np.float64 and out.shape == (16, 36)
    np.testing.assert_allclose(out, probs, atol=1e-6, rtol=0)
    np.testing.assert_allclose(numpy_probs(state, obs[3], cls.kind), probs[3], atol=1e-6, rtol=0)
    np.testing.assert_allclose(numpy_gates(state, obs, cls.kind), gates, atol=1e-6, rtol=0)
    assert numpy_gates(state, obs[0], cls.kind).shape == gates.shape[1:]


def test_numpy_forward_rejects_bad_states_and_inputs():
    state = predictor_state(SPPN(0))
    obs = _obs(2, 0)
    with pytest.raises(ValueError, match="missing"):
        numpy_probs({k: v for k, v in state.items() if k != "gate.layers.0.bias"}, obs, "sppn")
    with pytest.raises(ValueError, match="unexpected"):
        numpy_probs({**state, "extra": np.zeros(1)}, obs, "sppn")
    bad = dict(state, **{"home.layers.0.weight": state["home.layers.0.weight"].T})
    with pytest.raises(ValueError, match=r"home.layers.0.weight must have shape \(128, 21\)"):
        numpy_probs(bad, obs, "sppn")
    with pytest.raises(ValueError, match="missing"):
        numpy_probs(state, obs, "nn")  # an SPPN state is not an NN one
    with pytest.raises(ValueError, match="unknown predictor kind"):
        numpy_gates(state, obs, "moe")
    for wrong in (obs[:, :39], obs[None], np.zeros(())):
        with pytest.raises(ValueError, match="obs must have shape"):
            numpy_probs(state, wrong, "sppn")


def test_topk_accuracy_on_a_hand_made_example():
    scores = torch.tensor([[0.1, 0.7, 0.2], [0.5, 0.3, 0.2], [0.2, 0.3, 0.5], [0.6, 0.1, 0.3]])
    labels = torch.tensor([1, 1, 0, 2])
    assert topk_accuracy(scores, labels, 1) == 0.25
    assert topk_accuracy(scores, labels, 2) == 0.75
    assert topk_accuracy(scores.numpy(), labels.numpy(), 3) == 1.0
    for k in (0, 4):
        with pytest.raises(ValueError, match="k must be"):
            topk_accuracy(scores, labels, k)


@pytest.mark.parametrize("cls", [SPPN, NNPredictor])
def test_cross_entropy_steps_learn_a_separable_labelling(cls):
    obs = torch.from_numpy(_obs(64, 4))
    labels = torch.where(obs[:, 0] > 0, 28, 7)  # ball in the attacking or the defensive half
    model = cls(0)
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    before = evaluate_predictor(model, obs, labels)
    assert all(p.grad is None for p in model.parameters())  # evaluation made no gradients
    first = cross_entropy_step(model, optimizer, obs, labels)
    assert first == pytest.approx(before["loss"], abs=1e-6)
    for _ in range(59):
        cross_entropy_step(model, optimizer, obs, labels)
    after = evaluate_predictor(model, obs, labels)
    assert after["loss"] < before["loss"] / 4
    assert after["top1"] > before["top1"] and after["top1"] >= 0.95
    assert after["top2"] >= after["top1"]


def _numbered(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Pairs whose observation is filled with their order of addition."""
    return np.repeat(np.arange(n, dtype=np.float32)[:, None], 40, axis=1), np.arange(n) % 36


def test_prediction_buffer_holds_out_every_tenth_pair_deterministically():
    obs, labels = _numbered(25)
    one_by_one = PredictionBuffer(100)
    for o, y in zip(obs, labels, strict=True):
        one_by_one.add(o, int(y))
    batched = PredictionBuffer(100)
    for start in range(0, 25, 7):
        batched.add(obs[start : start + 7], labels[start : start + 7])
    for buf in (one_by_one, batched):
        assert (len(buf), buf.n_held_out) == (23, 2)
        held_obs, held_labels = buf.held_out()
        np.testing.assert_array_equal(held_obs[:, 0].numpy(), [9, 19])
        np.testing.assert_array_equal(held_labels.numpy(), [9, 19])
        sample_obs, sample_labels = buf.sample(500, np.random.default_rng(0))
        assert sample_obs.dtype == torch.float32 and sample_labels.dtype == torch.int64
        assert sample_obs.shape == (500, 40) and sample_labels.shape == (500,)
        drawn = set(sample_obs[:, 0].tolist())
        assert drawn == set(range(25)) - {9, 19}  # training pairs only, all of them
    a = one_by_one.sample(8, np.random.default_rng(1))
    b = batched.sample(8, np.random.default_rng(1))
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])


def test_prediction_buffer_rings_when_full():
    buf = PredictionBuffer(20)
    buf.add(*_numbered(50))
    assert (len(buf), buf.n_held_out) == (20, 2)
    assert set(buf.held_out()[0][:, 0].tolist()) == {39, 49}
    kept = set(buf.sample(1000, np.random.default_rng(0))[0][:, 0].tolist())
    training = [i for i in range(50) if (i + 1) % 10]
    assert kept == set(training[-20:])


def test_prediction_buffer_rejects_bad_pairs():
    buf = PredictionBuffer(10)
    with pytest.raises(ValueError, match="no training pairs"):
        buf.sample(1, np.random.default_rng(0))
    with pytest.raises(ValueError, match="zone indices"):
        buf.add(np.zeros(40), 36)
    with pytest.raises(ValueError, match="expected obs"):
        buf.add(np.zeros(39), 0)
    with pytest.raises(ValueError, match="expected obs"):
        buf.add(np.zeros((2, 40)), np.zeros(3, dtype=int))
