"""rSoccer VSSMA reward terms (spec §5)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from arena.rewards import (
    DEFAULT_TERMS,
    GOAL_REWARD,
    BallGradient,
    Energy,
    Move,
    RewardFunction,
    RewardTerm,
    ball_potential,
    compute_rewards,
    team_ball_potential,
)
from arena.state import Side, WorldState


def make_state(
    ball: tuple[float, float] = (0.0, 0.0), robots=None, swapped: bool = False
) -> WorldState:
    r = np.zeros((6, 6)) if robots is None else np.array(robots, float)
    return WorldState(1, 0.025, np.array([*ball, 0.0, 0.0]), r, swapped=swapped)


NO_WHEELS = np.zeros((3, 2))


def test_potential_landmarks() -> None:
    # h = 0.85: at x = 0.75, dx_a = 10, dx_d = 160 -> ((-10 + 160)/150 - 1)/2 = 0
    assert ball_potential(0.75, 0.0) == pytest.approx(0.0, abs=1e-12)
    # centre: dx_a = dx_d = 85 -> (0 - 1)/2 = -0.5
    assert ball_potential(0.0, 0.0) == pytest.approx(-0.5, abs=1e-12)
    # own line: dx_a = 160, dx_d = 10 -> (-150/150 - 1)/2 = -1
    assert ball_potential(-0.75, 0.0) == pytest.approx(-1.0, abs=1e-12)


@pytest.mark.parametrize("swapped", [False, True])
def test_potential_in_each_team_frame(swapped: bool) -> None:
    # ball on the world +x goal line: the attacked line of whoever attacks +x
    state = make_state((0.75, 0.0), swapped=swapped)
    plus, minus = ("yellow", "blue") if swapped else ("blue", "yellow")
    assert team_ball_potential(state, plus) == pytest.approx(0.0, abs=1e-12)
    assert team_ball_potential(state, minus) == pytest.approx(-1.0, abs=1e-12)
    centre = make_state((0.0, 0.0), swapped=swapped)
    for team in ("blue", "yellow"):
        assert team_ball_potential(centre, team) == pytest.approx(-0.5, abs=1e-12)


def test_ball_grad_small_displacement() -> None:
    # ball (0, 0) -> (0.01, 0): φ from -0.5 to ((−84 + 86)/150 − 1)/2 = −0.5 + 1/150;
    # grad = (1/150)·3/0.025 = 0.8; weighted 0.8·0.8 = 0.64, for each blue robot
    prev, state = make_state((0.0, 0.0)), make_state((0.01, 0.0))
    np.testing.assert_allclose(BallGradient()(prev, state, "blue", NO_WHEELS), [0.64] * 3)
    # yellow attacks -x: the same motion is toward its own goal
    np.testing.assert_allclose(BallGradient()(prev, state, "yellow", NO_WHEELS), [-0.64] * 3)
    # after the side swap the roles flip
    prev_s, state_s = make_state((0.0, 0.0), swapped=True), make_state((0.01, 0.0), swapped=True)
    np.testing.assert_allclose(BallGradient()(prev_s, state_s, "blue", NO_WHEELS), [-0.64] * 3)


def test_ball_grad_off_axis() -> None:
    # ball (0.10, 0.05) -> (0.11, 0.05), in cm: dy = 5, so 2dy² = 50
    # φ0 = ((−sqrt(75² + 50) + sqrt(95² + 50))/150 − 1)/2, φ1 likewise with 74 and 96
    phi0 = ((-math.sqrt(75**2 + 50) + math.sqrt(95**2 + 50)) / 150 - 1) / 2
    phi1 = ((-math.sqrt(74**2 + 50) + math.sqrt(96**2 + 50)) / 150 - 1) / 2
    expected = 0.8 * (phi1 - phi0) * 3 / 0.025  # = 0.8 · 0.7971 ≈ 0.6377
    got = BallGradient()(make_state((0.10, 0.05)), make_state((0.11, 0.05)), "blue", NO_WHEELS)
    np.testing.assert_allclose(got, [expected] * 3, rtol=1e-9)


def test_ball_grad_clipped_and_zero_after_reset() -> None:
    # 0.3 m in one step: Δφ ≈ 0.2, ·120 = 24 -> clipped to 5, weighted 4
    prev, state = make_state((0.0, 0.0)), make_state((0.3, 0.0))
    np.testing.assert_allclose(BallGradient()(prev, state, "blue", NO_WHEELS), [4.0] * 3)
    np.testing.assert_allclose(BallGradient()(prev, state, "yellow", NO_WHEELS), [-4.0] * 3)
    np.testing.assert_array_equal(BallGradient()(None, state, "blue", NO_WHEELS), [0.0] * 3)


def test_move() -> None:
    robots = np.zeros((6, 6))
    # ball at (0.3, 0.4). blue_0 at origin moving (0.3, 0.4): unit (0.6, 0.8), dot 0.5,
    # /0.4 = 1.25, ·0.2 = 0.25. blue_1 sits on the ball: 0. blue_2 at (0.3, 0) moving
    # (0, -3) away from the ball (unit (0, 1)): -3/0.4 = -7.5 -> clip -5, ·0.2 = -1.
    robots[0, [0, 1, 3, 4]] = [0.0, 0.0, 0.3, 0.4]
    robots[1, [0, 1, 3, 4]] = [0.3, 0.4, 1.0, 1.0]
    robots[2, [0, 1, 3, 4]] = [0.3, 0.0, 0.0, -3.0]
    # yellow_0 at (0.3, 0.1) moving (0.5, 0.0) across the ball direction (unit (0, 1)): 0
    robots[3, [0, 1, 3, 4]] = [0.3, 0.1, 0.5, 0.0]
    # yellow_1 at (-0.1, 0.4) moving (0.2, 0): unit (1, 0), 0.2/0.4 = 0.5, ·0.2 = 0.1
    robots[4, [0, 1, 3, 4]] = [-0.1, 0.4, 0.2, 0.0]
    state = make_state((0.3, 0.4), robots)
    np.testing.assert_allclose(Move()(None, state, "blue", NO_WHEELS), [0.25, 0.0, -1.0])
    np.testing.assert_allclose(
        Move()(None, state, "yellow", NO_WHEELS), [0.0, 0.1, 0.0], atol=1e-12
    )


def test_move_is_frame_invariant() -> None:
    rng = np.random.default_rng(5)
    state = WorldState(3, 0.075, rng.normal(0, 0.3, 4), rng.normal(0, 0.3, (6, 6)))
    # in_frame("yellow") lists yellow first (as rows 0..2) and mirrors x
    mirrored = state.in_frame("yellow")
    np.testing.assert_allclose(
        Move()(None, mirrored, "blue", NO_WHEELS), Move()(None, state, "yellow", NO_WHEELS)
    )


def test_energy() -> None:
    # ω = v / 0.026: robot 0: 1 + 2 rad/s -> -3·2e-4; robot 2: 2·1.198/0.026 = 92.15 rad/s
    wheels = np.array([[0.026, -0.052], [0.0, 0.0], [1.198, -1.198]])
    got = Energy()(None, make_state(), "blue", wheels)
    np.testing.assert_allclose(got, [-6e-4, 0.0, -2e-4 * 2 * 1.198 / 0.026], rtol=1e-12)


@pytest.mark.parametrize("team", ["blue", "yellow"])
def test_goal_step_gives_only_the_goal_reward(team: Side) -> None:
    prev, state = make_state((0.0, 0.0)), make_state((0.3, 0.0))
    wheels = np.full((3, 2), 1.0)
    for scorer, value in ((team, GOAL_REWARD), ("yellow" if team == "blue" else "blue", -10.0)):
        reward, info = compute_rewards(prev, state, team, wheels, goal=scorer)
        np.testing.assert_array_equal(reward, [value] * 3)
        np.testing.assert_array_equal(info["reward_goal"], [value] * 3)
        for name in ("ball_grad", "move", "energy"):
            np.testing.assert_array_equal(info[f"reward_{name}"], [0.0] * 3)
    assert GOAL_REWARD == 10.0


def test_default_terms_and_info_keys() -> None:
    assert [t.name for t in DEFAULT_TERMS] == ["ball_grad", "move", "energy"]
    assert [t.weight for t in DEFAULT_TERMS] == [0.8, 0.2, 2e-4]
    robots = np.zeros((6, 6))
    robots[0, [0, 1, 3, 4]] = [0.0, 0.0, 0.3, 0.4]
    prev, state = make_state((0.0, 0.0), robots), make_state((0.01, 0.0), robots)
    wheels = np.array([[0.026, 0.026], [0.0, 0.0], [0.0, 0.0]])
    reward, info = compute_rewards(prev, state, "blue", wheels)
    assert set(info) == {"reward_goal", "reward_ball_grad", "reward_move", "reward_energy"}
    np.testing.assert_array_equal(info["reward_goal"], [0.0] * 3)
    # ball_grad 0.64 each (see above); move of blue_0 toward ball (0.01, 0): dot 0.3, /0.4,
    # ·0.2 = 0.15; energy of blue_0: (1 + 1) rad/s · -2e-4 = -4e-4
    np.testing.assert_allclose(reward, [0.64 + 0.15 - 4e-4, 0.64, 0.64])
    np.testing.assert_allclose(sum(info.values()), reward)
    for value in info.values():
        assert value.shape == (3,)


@dataclasses.dataclass(frozen=True)
class Subtask:
    """A trainer's own term: a fixed per-robot bonus."""

    name: str = "subtask"

    def __call__(
        self, prev: WorldState | None, state: WorldState, team: Side, wheel_mps: np.ndarray
    ) -> np.ndarray:
        return np.array([1.0, 2.0, 3.0])


def test_custom_term_plugs_in() -> None:
    assert isinstance(Subtask(), RewardTerm)
    wheels = np.array([[0.026, 0.0], [0.0, 0.0], [0.0, 0.0]])
    reward, info = compute_rewards(None, make_state(), "blue", wheels, terms=(Energy(), Subtask()))
    assert set(info) == {"reward_goal", "reward_energy", "reward_subtask"}
    np.testing.assert_allclose(reward, [1.0 - 2e-4, 2.0, 3.0])
    _, info = compute_rewards(None, make_state(), "blue", wheels, terms=(Subtask(),), goal="blue")
    np.testing.assert_array_equal(info["reward_subtask"], [0.0] * 3)


def test_term_with_wrong_shape_is_an_error() -> None:
    @dataclasses.dataclass(frozen=True)
    class Bad:
        name: str = "bad"

        def __call__(self, prev, state, team, wheel_mps) -> np.ndarray:
            return np.zeros(2)

    with pytest.raises(ValueError, match="bad"):
        compute_rewards(None, make_state(), "blue", NO_WHEELS, terms=(Bad(),))


@pytest.mark.parametrize("swapped", [False, True])
def test_reward_function_all_robots_is_compute_rewards_per_team(swapped: bool) -> None:
    """Both teams in one pass give each team's `compute_rewards` bit for bit: no previous
    state, a goal for either team, and a term without `floats` (called team by team)."""
    rng = np.random.default_rng(5)
    terms = (BallGradient(weight=0.7), Move(), Energy(weight=3e-4), Subtask())
    function = RewardFunction(terms)
    assert function.keys == (
        "reward_goal", "reward_ball_grad", "reward_move", "reward_energy", "reward_subtask"
    )  # fmt: skip
    for case in range(40):
        robots = rng.uniform(-0.7, 0.7, (6, 6))
        prev = None if case % 5 == 0 else make_state(rng.uniform(-0.8, 0.8, 2), robots, swapped)
        state = make_state(rng.uniform(-0.8, 0.8, 2), robots, swapped)
        wheels = rng.uniform(-1.2, 1.2, (6, 2))
        goal = {3: "blue", 4: "yellow"}.get(case % 5)
        reward, columns = function.all_robots(prev, state, wheels, goal=goal)
        for t, team in enumerate(("blue", "yellow")):
            rows = slice(3 * t, 3 * t + 3)
            want, info = compute_rewards(prev, state, team, wheels[rows], terms=terms, goal=goal)
            assert reward[rows] == want.tolist()
            for key, column in zip(function.keys, columns, strict=True):
                assert column[rows] == info[key].tolist(), key


@pytest.mark.parametrize(
    "terms",
    [DEFAULT_TERMS, (Energy(0.3), BallGradient(1.1, 0.02)), (Move(0.5), Move(0.1))],
    ids=["default", "two-reweighted", "move-twice"],
)
def test_the_compiled_pass_gives_the_terms_own_floats(terms) -> None:
    """Built-in terms only: `RewardFunction` runs one compiled pass (`fused_terms`); its
    rewards and columns must be the floats of the terms' own `floats`, bit for bit, for one
    team and for all six robots, swapped or not, with and without a previous state."""
    rng = np.random.default_rng(5)
    fused, plain = RewardFunction(terms), RewardFunction(terms)
    assert fused._fused is not None
    plain._fused = None  # the terms' own floats, term by term
    for k in range(400):
        robots, ball = rng.normal(0.0, 0.5, (6, 6)), rng.normal(0.0, 0.5, 4)
        if k % 7 == 0:
            robots[2, :2] = ball[:2]  # a robot on the ball: no direction to it
        state = WorldState(step=1, sim_time_s=0.0, ball=ball, robots=robots, swapped=k % 2 == 1)
        prev = None if k % 5 == 0 else dataclasses.replace(state, ball=rng.normal(0, 0.5, 4))
        wheels = rng.normal(0.0, 1.0, (6, 2))
        assert fused.all_robots(prev, state, wheels) == plain.all_robots(prev, state, wheels)
        for team, rows in (("blue", wheels[:3]), ("yellow", wheels[3:])):
            assert fused(prev, state, team, rows) == plain(prev, state, team, rows)


def test_a_term_of_its_own_takes_the_plain_path() -> None:
    class Twice(Move):
        pass

    assert RewardFunction((Twice(),))._fused is None
    assert RewardFunction((*DEFAULT_TERMS, Twice()))._fused is None
