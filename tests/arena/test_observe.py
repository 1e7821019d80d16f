"""Observation layout, normalisation and action decoding (rSoccer VSSMA, spec §3 and §4)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from arena.config import ArenaConfig
from arena.observe import (
    _INDEX,
    _PAIR_INDEX,
    ANG_VEL_NORM_DEGPS,
    DEFAULT_MAX_SPEED_MPS,
    NORM_BOUND,
    OBS_SIZE,
    POS_NORM_M,
    _divisor,
    action_to_wheels,
    batch_observations,
    observation,
    observations,
    validate_actions,
)
from arena.state import WorldState

V = 1.198  # speed normaliser (rSoccer max_v)
P = 0.9  # position normaliser
W = 180.0 / math.pi / 1716.0  # rad/s -> deg/s, then / 1716
S3 = math.sqrt(3.0) / 2.0

BALL = [0.30, -0.20, 0.50, -0.40]
# rows blue_0..2, yellow_0..2: x, y, theta, vx, vy, omega; angles with known sin / cos
ROBOTS = [
    [0.10, 0.20, 0.0, 0.30, -0.10, 2.0],
    [-0.25, 0.05, math.pi / 2, -0.60, 0.20, -1.5],
    [0.40, -0.35, math.pi / 6, 0.12, 0.24, 0.5],
    [-0.45, 0.30, math.pi, 0.90, -0.30, 3.0],
    [0.60, -0.10, -math.pi / 2, -0.36, 0.48, -4.0],
    [0.05, 0.55, -math.pi / 3, 0.20, 0.70, 1.0],
]

# Hand-normalised 7-vectors x/P, y/P, sin θ, cos θ, vx/V, vy/V, ω·W in the WORLD frame
# (sin/cos of 0, π/2, π/6, π, −π/2, −π/3 written out).
WORLD7 = [
    [0.10 / P, 0.20 / P, 0.0, 1.0, 0.30 / V, -0.10 / V, 2.0 * W],
    [-0.25 / P, 0.05 / P, 1.0, 0.0, -0.60 / V, 0.20 / V, -1.5 * W],
    [0.40 / P, -0.35 / P, 0.5, S3, 0.12 / V, 0.24 / V, 0.5 * W],
    [-0.45 / P, 0.30 / P, 0.0, -1.0, 0.90 / V, -0.30 / V, 3.0 * W],
    [0.60 / P, -0.10 / P, -1.0, 0.0, -0.36 / V, 0.48 / V, -4.0 * W],
    [0.05 / P, 0.55 / P, -S3, 0.5, 0.20 / V, 0.70 / V, 1.0 * W],
]
# Mirroring in x negates x, cos θ (θ -> π − θ), vx and ω.
MIRROR7 = np.array([-1, 1, 1, -1, -1, 1, -1])
MIRROR_BALL = np.array([-1, 1, -1, 1])
OPP5 = [0, 1, 4, 5, 6]  # opponents carry x, y, vx, vy, ω (no orientation)


def make_state(ball=BALL, robots=ROBOTS, swapped: bool = False) -> WorldState:
    return WorldState(7, 0.175, np.array(ball, float), np.array(robots, float), swapped=swapped)


def expected_rows(own: int, opp: int, mirrored: bool) -> np.ndarray:
    """Assemble the layout from the hand values: ball, self, teammates by id, opponents."""
    m7 = MIRROR7 if mirrored else np.ones(7)
    mb = MIRROR_BALL if mirrored else np.ones(4)
    rows = []
    for k, mates in enumerate([[1, 2], [0, 2], [0, 1]]):
        row = list(np.array([BALL[0] / P, BALL[1] / P, BALL[2] / V, BALL[3] / V]) * mb)
        for r in [k, *mates]:
            row += list(np.array(WORLD7[own + r]) * m7)
        for j in range(3):
            row += list((np.array(WORLD7[opp + j]) * m7)[OPP5])
        rows.append(row)
    return np.array(rows)


def test_constants() -> None:
    assert (OBS_SIZE, POS_NORM_M, ANG_VEL_NORM_DEGPS, NORM_BOUND) == (40, 0.9, 1716.0, 1.2)


def test_shape_and_dtype() -> None:
    obs = observation(make_state(), "blue")
    assert obs.shape == (3, 40)
    assert obs.dtype == np.float32


def test_blue_layout_index_by_index() -> None:
    obs = observation(make_state(), "blue")
    r0 = obs[0]
    # ball: 0.3/0.9, -0.2/0.9, 0.5/1.198, -0.4/1.198
    np.testing.assert_allclose(r0[0:4], [0.3 / P, -0.2 / P, 0.5 / V, -0.4 / V], rtol=1e-6)
    # own robot 0: x, y, sin 0, cos 0, vx, vy, ω = 2 rad/s = 114.5916 deg/s / 1716 = 0.0667783
    np.testing.assert_allclose(r0[4], 0.10 / 0.9, rtol=1e-6)
    np.testing.assert_allclose(r0[5], 0.20 / 0.9, rtol=1e-6)
    assert r0[6] == 0.0 and r0[7] == 1.0
    np.testing.assert_allclose(r0[8:10], [0.30 / 1.198, -0.10 / 1.198], rtol=1e-6)
    np.testing.assert_allclose(r0[10], 0.0667783, rtol=1e-6)
    # teammate 1 (θ = π/2: sin 1, cos 0) at 11..17, teammate 2 (θ = π/6) at 18..24
    np.testing.assert_allclose(r0[11:18], WORLD7[1], rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(r0[20:22], [0.5, S3], rtol=1e-6)
    # opponents at 25 + 5j: x, y, vx, vy, ω of yellow_j
    np.testing.assert_allclose(r0[25:30], [-0.5, 0.30 / P, 0.90 / V, -0.30 / V, 3.0 * W], rtol=1e-6)
    np.testing.assert_allclose(r0[30], 0.60 / 0.9, rtol=1e-6)
    np.testing.assert_allclose(r0[39], 1.0 * W, rtol=1e-6)
    np.testing.assert_allclose(obs, expected_rows(0, 3, mirrored=False), rtol=1e-6, atol=1e-7)


def test_yellow_is_mirrored_and_listed_first() -> None:
    obs = observation(make_state(), "yellow")
    r0 = obs[0]
    # ball mirrored: (-0.3, -0.2, -0.5, -0.4)
    np.testing.assert_allclose(r0[0:4], [-0.3 / P, -0.2 / P, -0.5 / V, -0.4 / V], rtol=1e-6)
    # yellow_0 first: x 0.45, y 0.30, sin π = 0, cos -> +1, vx -0.9, vy -0.3, ω -3 rad/s
    np.testing.assert_allclose(
        r0[4:11], [0.5, 0.30 / P, 0.0, 1.0, -0.90 / V, -0.30 / V, -3.0 * W], rtol=1e-6, atol=1e-7
    )
    # opponents are blue, mirrored: blue_0 x -0.1, y 0.2, vx -0.3, vy -0.1, ω -2
    np.testing.assert_allclose(
        r0[25:30], [-0.10 / P, 0.20 / P, -0.30 / V, -0.10 / V, -2.0 * W], rtol=1e-6
    )
    np.testing.assert_allclose(obs, expected_rows(3, 0, mirrored=True), rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("team, own", [("blue", 0), ("yellow", 3)])
def test_teammate_order_for_each_robot(team: str, own: int) -> None:
    obs = observation(make_state(), team)
    m7 = MIRROR7 if team == "yellow" else np.ones(7)
    for k, order in enumerate([[0, 1, 2], [1, 0, 2], [2, 0, 1]]):
        for slot, r in enumerate(order):
            got = obs[k, 4 + 7 * slot : 11 + 7 * slot]
            np.testing.assert_allclose(got, np.array(WORLD7[own + r]) * m7, rtol=1e-6, atol=1e-7)


def test_swapped_makes_blue_the_mirrored_team() -> None:
    state = make_state(swapped=True)
    np.testing.assert_allclose(
        observation(state, "blue"), expected_rows(0, 3, mirrored=True), rtol=1e-6, atol=1e-7
    )
    np.testing.assert_allclose(
        observation(state, "yellow"), expected_rows(3, 0, mirrored=False), rtol=1e-6, atol=1e-7
    )


def test_clipping_at_norm_bound() -> None:
    robots = [row[:] for row in ROBOTS]
    # 1.5 m / 0.9 = 1.67, 3 m/s / 1.198 = 2.5, 50 rad/s = 2865 deg/s / 1716 = 1.67: all clip
    robots[0] = [1.5, -1.5, 0.0, 3.0, -3.0, 50.0]
    state = make_state(ball=[1.5, 0.2, -3.0, 0.1], robots=robots)
    blue = observation(state, "blue")
    np.testing.assert_allclose(blue[0, [0, 2]], [1.2, -1.2])
    np.testing.assert_allclose(blue[0, [4, 5, 8, 9, 10]], [1.2, -1.2, 1.2, -1.2, 1.2])
    yellow = observation(state, "yellow")  # mirrored: x, vx, ω change sign after clipping
    np.testing.assert_allclose(yellow[0, [0, 2]], [-1.2, 1.2])
    np.testing.assert_allclose(yellow[0, 25:30], [-1.2, -1.2, -1.2, -1.2, -1.2])
    for obs in (blue, yellow):
        assert np.abs(obs).max() <= np.float32(NORM_BOUND)


def test_max_speed_keyword() -> None:
    obs = observation(make_state(), "blue", max_speed_mps=2.0)
    np.testing.assert_allclose(obs[0, 2:4], [0.25, -0.2], rtol=1e-6)  # 0.5/2, -0.4/2


def test_observations_pair_matches_single_calls() -> None:
    for swapped in (False, True):
        state = make_state(swapped=swapped)
        blue, yellow = observations(state)
        np.testing.assert_array_equal(blue, observation(state, "blue"))
        np.testing.assert_array_equal(yellow, observation(state, "yellow"))
        assert blue.shape == yellow.shape == (3, 40) and blue.dtype == np.float32


def test_matches_in_frame_construction() -> None:
    """The fast gather equals the layout built from `WorldState.in_frame` in float64."""
    rng = np.random.default_rng(3)
    for i in range(50):
        state = make_state(rng.normal(0, 1, 4), rng.normal(0, 1, (6, 6)) * 3, swapped=i % 2 == 1)
        for team in ("blue", "yellow"):
            f = state.in_frame(team)
            b, r = f.ball, f.robots

            def seven(i: int, r: np.ndarray = r) -> list[float]:
                x = r[i]
                trig = [math.sin(x[2]), math.cos(x[2])]
                return [x[0] / P, x[1] / P, *trig, x[3] / V, x[4] / V, math.degrees(x[5]) / 1716]

            rows = []
            for k, mates in enumerate([[1, 2], [0, 2], [0, 1]]):
                row = [b[0] / P, b[1] / P, b[2] / V, b[3] / V, *seven(k)]
                for m in mates:
                    row += seven(m)
                for j in range(3, 6):
                    row += [seven(j)[c] for c in OPP5]
                rows.append(row)
            ref = np.clip(np.array(rows), -1.2, 1.2).astype(np.float32)
            np.testing.assert_allclose(observation(state, team), ref, rtol=1e-6, atol=1e-7)


# --- actions ---------------------------------------------------------------------------------

CFG = ArenaConfig()
VMAX = CFG.max_speed_mps  # 46.077 rad/s * 0.026 m = 1.198 m/s


def test_deadzone() -> None:
    # 0.04 m/s is under the 0.05 m/s deadzone; exactly 0.05 m/s is kept
    a = np.array([[0.04 / VMAX, -0.04 / VMAX], [0.05 / VMAX, -0.05 / VMAX], [0.5, 0.0]])
    v, invalid = action_to_wheels(a, mirrored=False, cfg=CFG)
    np.testing.assert_allclose(v, [[0.0, 0.0], [0.05, -0.05], [0.5 * VMAX, 0.0]])
    assert not invalid.any()


def test_clip_to_unit_range() -> None:
    a = np.array([[1.5, -3.0], [1.0, -1.0], [0.25, 7.0]])
    v, _ = action_to_wheels(a, mirrored=False, cfg=CFG)
    np.testing.assert_allclose(v, [[VMAX, -VMAX], [VMAX, -VMAX], [0.25 * VMAX, VMAX]])


def test_non_finite_become_zero_and_are_flagged() -> None:
    a = np.array([[np.nan, 0.5], [np.inf, -np.inf], [0.2, 0.3]])
    before = a.copy()
    v, invalid = action_to_wheels(a, mirrored=False, cfg=CFG)
    np.testing.assert_allclose(v, [[0.0, 0.5 * VMAX], [0.0, 0.0], [0.2 * VMAX, 0.3 * VMAX]])
    np.testing.assert_array_equal(invalid, [True, True, False])
    np.testing.assert_array_equal(a, before)  # input untouched
    assert invalid.dtype == bool and v.shape == (3, 2)


def test_mirrored_swaps_left_and_right() -> None:
    a = np.array([[0.5, -0.25], [np.nan, 1.0], [0.0, 0.75]])
    v, invalid = action_to_wheels(a, mirrored=True, cfg=CFG)
    # team-frame left becomes the world robot's right wheel
    np.testing.assert_allclose(v, [[-0.25 * VMAX, 0.5 * VMAX], [VMAX, 0.0], [0.75 * VMAX, 0.0]])
    np.testing.assert_array_equal(invalid, [False, True, False])


def test_validate_accepts_real_numeric() -> None:
    for good in ([[1, 0], [0, 1], [-1, 1]], np.ones((3, 2), bool), np.zeros((3, 2), np.float32)):
        out = validate_actions(good, "blue")
        assert out.dtype == np.float64 and out.shape == (3, 2)
    a = np.zeros((3, 2))
    assert validate_actions(a, "blue") is not a  # a copy


def test_validate_wrong_shape_names_team() -> None:
    with pytest.raises(ValueError) as err:
        validate_actions(np.zeros(2), "blue")
    assert str(err.value) == (
        "blue actions must have shape (3, 2) (left, right wheel per robot), got shape (2,)"
    )
    with pytest.raises(ValueError, match=r"yellow actions.*\(3, 2\).*got shape \(2, 3\)"):
        validate_actions(np.zeros((2, 3)), "yellow")


@pytest.mark.parametrize(
    "bad",
    [
        None,
        [["a", "b"], ["c", "d"], ["e", "f"]],
        np.zeros((3, 2), complex),
        np.zeros((3, 2), object),
        [[1, 2], [3], [4, 5]],  # ragged
    ],
)
def test_validate_bad_types_name_team(bad: object) -> None:
    with pytest.raises(ValueError, match=r"^yellow actions .*\(3, 2\)"):
        validate_actions(bad, "yellow")


def numpy_features(state: WorldState) -> np.ndarray:
    """The feature vector the compiled `_observe` replaced, in numpy: [ball, robots, sin
    theta, cos theta] / divisor as float32, clipped, then its negation."""
    theta = state.robots[:, 2]
    feat = np.concatenate((state.ball, state.robots.ravel(), np.sin(theta), np.cos(theta)))
    half = np.empty(len(feat), dtype=np.float32)
    np.divide(feat, _divisor(DEFAULT_MAX_SPEED_MPS), out=half, casting="same_kind")
    np.maximum(half, -NORM_BOUND, out=half)
    np.minimum(half, NORM_BOUND, out=half)
    return np.concatenate([half, -half])


def test_the_compiled_observations_are_the_numpy_gather_bit_for_bit() -> None:
    """States far out of range (clipped), NaN (kept), swapped or not: `observation`,
    `observations` and `batch_observations` give numpy's features gathered by the index
    tables, byte for byte (libm's sin and cos, which numpy uses without AVX-512)."""
    rng = np.random.default_rng(3)
    states = []
    for k in range(200):
        robots = rng.normal(0.0, 1.0, (6, 6)) * rng.choice([1.0, 3.0, 30.0], (6, 6))
        if k % 50 == 0:
            robots[1, 3] = np.nan
        ball = rng.normal(0.0, 1.0, 4)
        states.append(WorldState(1, 0.025, ball, robots, swapped=k % 2 == 1))
    for state in states:
        feat = numpy_features(state)
        swapped = bool(state.swapped)
        for team in ("blue", "yellow"):
            mirrored = state.attack_sign(team) < 0
            expected = feat.take(_INDEX[team][mirrored])
            assert observation(state, team).tobytes() == expected.tobytes()
        both = np.concatenate(observations(state))
        assert both.tobytes() == feat.take(_PAIR_INDEX[swapped]).tobytes()
    batch = batch_observations(
        np.stack([s.ball for s in states]),
        np.stack([s.robots for s in states]),
        np.array([s.swapped for s in states]),
    )
    for state, rows in zip(states, batch, strict=True):
        assert rows.tobytes() == np.concatenate(observations(state)).tobytes()


def test_the_compiled_action_decoding_is_numpys_bit_for_bit() -> None:
    """`action_to_wheels` against the numpy it replaced: clip, scale, deadzone (a zeroed value
    keeps its sign, as numpy's product by False does), non-finite values as 0 and flagged,
    for one team, both teams and a batch, mirrored or not."""
    cfg = ArenaConfig()
    rng = np.random.default_rng(0)

    def numpy_wheels(a: np.ndarray, mirrored: bool):
        a = np.asarray(a, dtype=np.float64)
        a = a[..., ::-1] if mirrored else a
        finite = np.isfinite(a)
        v = np.maximum(np.where(finite, a, 0.0), -1.0)
        np.minimum(v, 1.0, out=v)
        v *= cfg.max_speed_mps
        v *= np.abs(v) >= cfg.wheel_deadzone_mps
        return v, ~finite.all(axis=-1)

    for k in range(600):
        shape = [(3, 2), (6, 2), (4, 6, 2)][k % 3]
        a = rng.normal(0.0, 1.5, shape) * rng.choice([1.0, 0.01, 0.05], shape)
        if k % 4 == 0:
            a.flat[rng.integers(a.size)] = rng.choice([np.nan, np.inf, -np.inf, -0.0])
        a = a.astype(np.float32) if k % 2 else a
        for mirrored in (False, True):
            v, invalid = action_to_wheels(a, mirrored=mirrored, cfg=cfg)
            expected_v, expected_invalid = numpy_wheels(a, mirrored)
            assert v.tobytes() == expected_v.tobytes()
            assert np.array_equal(invalid, expected_invalid)
