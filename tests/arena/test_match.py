"""Match: reset/step contract, mode lengths, goals and restarts, halves, and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scenes import DT, PARKED, ZERO

from arena import rules
from arena.config import ArenaConfig, Mode
from arena.events import (
    AgentError,
    FreeBall,
    Goal,
    GoalKick,
    HalfTime,
    InvalidAction,
    Kickoff,
    Penalty,
)
from arena.match import Match, StepResult
from arena.state import other_team

TOP = ArenaConfig().max_speed_mps  # 46.077 rad/s x 0.026 m = 1.19799 m/s


def teleport(match: Match, ball_xy, robots=PARKED, ball_v=None) -> None:
    """Move the bodies of a running match (the state's finite-difference velocity of the next
    step spans the jump; tests below do not rely on it)."""
    match._physics.place(
        np.asarray(ball_xy, float),
        np.asarray(robots, float),
        ball_v=None if ball_v is None else np.asarray(ball_v, float),
    )
    match.detector.restart()


def step_until(match: Match, pred, blue=ZERO, yellow=ZERO, limit: int = 200) -> StepResult:
    for _ in range(limit):
        result = match.step(blue, yellow)
        if pred(result):
            return result
    raise AssertionError(f"condition not met within {limit} steps")


def of_kind(result: StepResult, cls) -> list:
    return [e for e in result.events if isinstance(e, cls)]


# --- lengths --------------------------------------------------------------------------------


def test_default_mode_lengths() -> None:
    assert ArenaConfig().mode is Mode.MATCH
    assert ArenaConfig().steps_per_match == 2000
    assert ArenaConfig(mode=Mode.RSOCCER).steps_per_match == 1200
    assert ArenaConfig(mode=Mode.MATCH).steps_per_match == 2000
    official = ArenaConfig(mode=Mode.OFFICIAL)
    assert official.steps_per_half == 12000  # 300 s / 0.025 s
    assert official.steps_per_match == 2 * 12000
    assert ArenaConfig(mode="official", match_steps=200).steps_per_half == 100


@pytest.mark.parametrize(("mode", "steps"), [(Mode.RSOCCER, 1200), (Mode.MATCH, 2000)])
def test_match_runs_exactly_its_length(mode: Mode, steps: int) -> None:
    match = Match(ArenaConfig(mode=mode))
    match.reset(seed=1)
    for k in range(1, steps + 1):
        result = match.step(ZERO, ZERO)  # nobody moves: no goal can end it early
        assert result.state.step == k
        assert result.truncated == (k == steps)
        assert not result.terminated
    assert result.done
    with pytest.raises(RuntimeError, match="over"):
        match.step(ZERO, ZERO)


@pytest.mark.slow
def test_official_full_length_has_one_half_time_at_300_s() -> None:
    match = Match(ArenaConfig(mode=Mode.OFFICIAL))
    match.reset(seed=2)
    half_times = []
    result = None
    while result is None or not result.done:
        result = match.step(ZERO, ZERO)
        half_times += [e.step for e in of_kind(result, HalfTime)]
    assert result.state.step == 24000 and result.truncated
    assert half_times == [12000]
    assert result.state.swapped and result.state.half == 2


# --- reset and step basics ------------------------------------------------------------------


def check_obs(result: StepResult) -> None:
    for obs in (result.obs_blue, result.obs_yellow, result.obs("blue"), result.obs("yellow")):
        assert obs.shape == (3, 40) and obs.dtype == np.float32
        assert np.all(np.abs(obs) <= 1.2)


def test_reset_result() -> None:
    match = Match(ArenaConfig(mode=Mode.MATCH))
    result = match.reset(seed=5)
    check_obs(result)
    state = result.state
    assert (state.step, state.sim_time_s, state.score, state.half, state.swapped) == (
        0,
        0.0,
        (0, 0),
        1,
        False,
    )
    assert state.ball.shape == (4,) and state.robots.shape == (6, 6)
    assert np.all(state.ball[2:] == 0) and np.all(state.robots[:, 3:] == 0)
    assert result.wheel_mps.shape == (6, 2) and not result.done and result.goal is None
    (kickoff,) = of_kind(result, Kickoff)
    assert kickoff.team in ("blue", "yellow") and kickoff.step == 0
    expected = rules.kickoff_placement(kickoff.team, match.cfg)
    np.testing.assert_allclose(state.robots[:, :3], expected.robots, atol=1e-12)
    np.testing.assert_allclose(state.ball[:2], (0.0, 0.0), atol=1e-12)
    assert match.state is state


def test_rsoccer_reset_is_random_placement() -> None:
    cfg = ArenaConfig(mode=Mode.RSOCCER)
    result = Match(cfg).reset(seed=9)
    expected = rules.random_placement(np.random.default_rng(9), cfg)
    np.testing.assert_allclose(result.state.ball[:2], expected.ball_xy, atol=1e-12)
    np.testing.assert_allclose(result.state.robots[:, :2], expected.robots[:, :2], atol=1e-12)
    assert not result.events  # no kickoff in rSoccer's episodes


def test_step_result_and_finite_difference_velocities() -> None:
    match = Match(ArenaConfig(mode=Mode.MATCH))
    prev = match.reset(seed=3).state
    rng = np.random.default_rng(0)
    for k in range(1, 31):
        result = match.step(rng.uniform(-1, 1, (3, 2)), rng.uniform(-1, 1, (3, 2)))
        state = result.state
        check_obs(result)
        assert state.step == k and state.sim_time_s == k * DT
        assert result.wheel_mps.shape == (6, 2)
        assert np.all(np.abs(result.wheel_mps) <= TOP + 1e-12)
        # velocities are finite differences of poses over 0.025 s, as rSoccer's
        np.testing.assert_allclose(
            state.robots[:, 3:5], (state.robots[:, :2] - prev.robots[:, :2]) / DT, atol=1e-9
        )
        dtheta = np.angle(np.exp(1j * (state.robots[:, 2] - prev.robots[:, 2])))
        np.testing.assert_allclose(state.robots[:, 5], dtheta / DT, atol=1e-9)
        np.testing.assert_allclose(state.ball[2:], (state.ball[:2] - prev.ball[:2]) / DT, atol=1e-9)
        assert not state.ball.flags.writeable and not state.robots.flags.writeable
        prev = state


def test_actions_are_in_each_team_frame() -> None:
    match = Match(ArenaConfig(mode=Mode.MATCH))
    match.reset(seed=0)
    blue = np.array([[1.0, 0.5], [0.0, 0.0], [0.0, 0.0]])
    yellow = np.array([[1.0, 0.5], [0.0, 0.0], [2.0, -3.0]])
    result = match.step(blue, yellow)
    np.testing.assert_allclose(result.wheel_mps[0], [TOP, 0.5 * TOP])
    # yellow's frame is mirrored: its left wheel is the world robot's right wheel
    np.testing.assert_allclose(result.wheel_mps[3], [0.5 * TOP, TOP])
    np.testing.assert_allclose(result.wheel_mps[5], [-TOP, TOP])  # clipped to [-1, 1]
    # deadzone: |v| < 0.05 m/s becomes 0
    result = match.step(np.full((3, 2), 0.04), np.full((3, 2), -0.041))
    assert np.all(result.wheel_mps == 0.0)


# --- rsoccer mode ---------------------------------------------------------------------------


@pytest.mark.parametrize(("x", "scorer"), [(0.70, "blue"), (-0.70, "yellow")])
def test_rsoccer_episode_terminates_on_goal(x: float, scorer: str) -> None:
    match = Match(ArenaConfig(mode=Mode.RSOCCER))
    match.reset(seed=4)
    teleport(match, (x, 0.05), ball_v=(math.copysign(0.8, x), 0.0))
    result = step_until(match, lambda r: r.done, limit=10)
    assert result.terminated and not result.truncated
    assert result.goal == scorer
    assert result.score == ((1, 0) if scorer == "blue" else (0, 1))
    (goal,) = of_kind(result, Goal)
    assert goal.team == scorer and goal.robot is None  # nobody touched it
    assert not of_kind(result, Kickoff)  # rSoccer ends the episode instead
    with pytest.raises(RuntimeError):
        match.step(ZERO, ZERO)


# --- match mode: goals and restarts ---------------------------------------------------------


def drive(team: str, robot: int) -> np.ndarray:
    a = np.zeros((3, 2))
    a[robot] = (1.0, 1.0)
    return a


@pytest.mark.parametrize("scorer", ["blue", "yellow"])
def test_goal_scores_once_then_conceding_team_kicks_off(scorer: str) -> None:
    match = Match(ArenaConfig(mode=Mode.MATCH))
    match.reset(seed=6)
    robots = PARKED.copy()
    sign = 1.0 if scorer == "blue" else -1.0
    row = 1 if scorer == "blue" else 4
    # the scorer's robot 1 faces the goal it attacks, 0.1 m behind the ball
    robots[row] = (0.50 * sign, 0.0, 0.0 if sign > 0 else math.pi)
    teleport(match, (0.60 * sign, 0.0), robots)
    push = drive(scorer, 1)
    blue, yellow = (push, ZERO) if scorer == "blue" else (ZERO, push)
    result = step_until(match, lambda r: r.goal is not None, blue, yellow, limit=40)
    conceding = other_team(scorer)
    assert result.goal == scorer and not result.done
    assert result.score == ((1, 0) if scorer == "blue" else (0, 1))
    (goal,) = of_kind(result, Goal)
    assert goal.team == scorer and goal.robot == 1 and not goal.own_goal
    assert (goal.score_blue, goal.score_yellow) == result.score
    (kickoff,) = of_kind(result, Kickoff)
    assert kickoff.team == conceding and kickoff.step == result.state.step
    kinds = [e.kind for e in result.events]
    assert kinds.index("goal") < kinds.index("kickoff")
    # the bodies are back in the kickoff formation, at rest
    state = result.state
    np.testing.assert_allclose(state.ball, (0.0, 0.0, 0.0, 0.0), atol=1e-12)
    expected = rules.kickoff_placement(conceding, match.cfg)
    np.testing.assert_allclose(state.robots[:, :3], expected.robots, atol=1e-12)
    assert np.all(state.robots[:, 3:] == 0.0)
    # it scores exactly once: nothing more happens while everybody stands still
    for _ in range(80):
        later = match.step(ZERO, ZERO)
        assert later.goal is None and not of_kind(later, Goal)
    assert later.score == result.score


def test_free_ball_after_5_s_of_a_stopped_ball() -> None:
    match = Match(ArenaConfig(mode=Mode.MATCH))
    match.reset(seed=8)
    teleport(match, (0.0, 0.0))  # the ball stays at the centre, the robots go away from it
    for k in range(1, 200):
        result = match.step(ZERO, ZERO)
        assert not of_kind(result, FreeBall), k
    result = match.step(ZERO, ZERO)  # 200 steps x 0.025 s = 5 s
    (free,) = of_kind(result, FreeBall)
    assert free.step == 200 and free.sim_time_s == 200 * DT
    assert free.quadrant == 1  # (0, 0) counts as +x, +y
    assert (free.x, free.y) == (0.0, 0.0)  # where the ball was
    state = result.state
    np.testing.assert_allclose(state.ball, (0.375, 0.40, 0.0, 0.0), atol=1e-12)
    expected = rules.free_ball_placement((0.0, 0.0), match.cfg)
    np.testing.assert_allclose(state.robots[:, :3], expected.robots, atol=1e-12)
    # the clock restarts: no second free ball until another 5 s have passed
    for _ in range(199):
        assert not of_kind(match.step(ZERO, ZERO), FreeBall)
    assert of_kind(match.step(ZERO, ZERO), FreeBall)


def test_moving_ball_is_no_free_ball() -> None:
    match = Match(ArenaConfig(mode=Mode.MATCH))
    match.reset(seed=8)
    # released at 0.7 m/s it rolls at 5/7 of that, 0.5 m/s, and stays above 0.1 m/s for
    # (0.5 - 0.1) / 0.14 = 2.9 s, then 5 s more before a free ball
    teleport(match, (-0.6, -0.2), ball_v=(0.7, 0.0))
    for _ in range(2 * 40 + 200):
        assert not of_kind(match.step(ZERO, ZERO), FreeBall)


# --- official mode --------------------------------------------------------------------------


def test_official_half_time_swaps_sides() -> None:
    cfg = ArenaConfig(mode=Mode.OFFICIAL, match_steps=200)
    match = Match(cfg)
    first = of_kind(match.reset(seed=10), Kickoff)[0].team
    for k in range(1, 100):
        result = match.step(ZERO, ZERO)
        assert not of_kind(result, HalfTime) and not result.state.swapped, k
    result = match.step(ZERO, ZERO)
    (half,) = of_kind(result, HalfTime)
    assert half.step == 100 and half.sim_time_s == 100 * DT
    state = result.state
    assert state.swapped and state.half == 2
    assert state.attack_sign("blue") == -1.0 and state.attack_sign("yellow") == 1.0
    (kickoff,) = of_kind(result, Kickoff)
    assert kickoff.team == other_team(first)  # the other team kicks off the second half
    expected = rules.kickoff_placement(kickoff.team, cfg, attack_sign=-1.0)
    np.testing.assert_allclose(state.robots[:, :3], expected.robots, atol=1e-12)
    # blue now sees itself mirrored: its keeper stands at world x > 0, at x < 0 in its frame
    assert state.robots[0, 0] > 0.6
    assert result.obs_blue[0, 4] == pytest.approx(-state.robots[0, 0] / 0.9)
    assert result.obs_yellow[0, 4] == pytest.approx(state.robots[3, 0] / 0.9)
    # after the swap blue's frame is mirrored (wheels swapped) and yellow's is not
    result = match.step(
        np.array([[1.0, 0.5], [0, 0], [0, 0]]), np.array([[1.0, 0.5]] + [[0, 0]] * 2)
    )
    np.testing.assert_allclose(result.wheel_mps[0], [0.5 * TOP, TOP])
    np.testing.assert_allclose(result.wheel_mps[3], [TOP, 0.5 * TOP])
    # a goal in the -x goal now counts for blue, and yellow kicks off
    teleport(match, (-0.70, 0.0), ball_v=(-0.8, 0.0))
    result = step_until(match, lambda r: r.goal is not None, limit=10)
    assert result.goal == "blue" and result.score == (1, 0)
    assert of_kind(result, Goal)[0].team == "blue"
    assert of_kind(result, Kickoff)[0].team == "yellow"
    # and the match ends at 200 steps with no second half time
    while not result.done:
        result = match.step(ZERO, ZERO)
        assert not of_kind(result, HalfTime)
    assert result.state.step == 200 and result.truncated


# --- bad input ------------------------------------------------------------------------------

BAD_ACTIONS = {
    "too few robots": np.zeros((2, 2)),
    "flat": np.zeros(6),
    "one wheel": np.zeros((3, 1)),
    "both teams": np.zeros((6, 2)),
    "extra axis": np.zeros((3, 2, 1)),
    "scalar": 0.5,
    "none": None,
    "ragged": [[0.0, 0.0], [0.0], [0.0, 0.0]],
    "strings": [["a", "b"]] * 3,
    "complex": np.zeros((3, 2), dtype=complex),
    "object": np.array([[object(), object()]] * 3),
}


@pytest.mark.parametrize("team", ["blue", "yellow"])
@pytest.mark.parametrize("bad", list(BAD_ACTIONS), ids=list(BAD_ACTIONS))
def test_bad_action_shapes_and_types_raise_value_error(team: str, bad: str) -> None:
    match = Match(ArenaConfig(mode=Mode.MATCH))
    match.reset(seed=0)
    actions = BAD_ACTIONS[bad]
    args = (actions, ZERO) if team == "blue" else (ZERO, actions)
    with pytest.raises(ValueError) as info:
        match.step(*args)
    message = str(info.value)
    assert team in message and "(3, 2)" in message, message
    assert match.state.step == 0  # nothing advanced
    assert match.step(ZERO, ZERO).state.step == 1  # and the match goes on


def test_array_likes_of_the_right_shape_are_accepted() -> None:
    match = Match(ArenaConfig(mode=Mode.MATCH))
    match.reset(seed=0)
    result = match.step([[1, 1], [0, 0], [-1, -1]], np.ones((3, 2), dtype=np.float32))
    np.testing.assert_allclose(result.wheel_mps[0], [TOP, TOP])
    np.testing.assert_allclose(result.wheel_mps[3:], TOP)


def test_nan_and_inf_actions_are_reported_and_never_reach_physics() -> None:
    match = Match(ArenaConfig(mode=Mode.MATCH))
    match.reset(seed=0)
    blue = np.array([[np.nan, 0.5], [0.0, 0.0], [0.0, 0.0]])
    yellow = np.array([[0.0, 0.0], [np.inf, -np.inf], [0.0, 0.0]])
    for k in range(1, 51):
        result = match.step(blue, yellow)
        invalid = of_kind(result, InvalidAction)
        assert [(e.team, e.robot) for e in invalid] == [("blue", 0), ("yellow", 1)]
        assert all(e.step == k and e.sim_time_s == k * DT for e in invalid)
        assert np.isfinite(result.wheel_mps).all()
        np.testing.assert_allclose(result.wheel_mps[0], [0.0, 0.5 * TOP])  # NaN -> 0
        np.testing.assert_array_equal(result.wheel_mps[4], [0.0, 0.0])
        assert np.isfinite(result.state.ball).all() and np.isfinite(result.state.robots).all()
        assert np.isfinite(result.obs_blue).all() and np.isfinite(result.obs_yellow).all()
    assert np.isfinite(match._physics.read()).all()
    clean = match.step(ZERO, ZERO)
    assert not of_kind(clean, InvalidAction)


def test_step_before_reset_raises() -> None:
    match = Match(ArenaConfig(mode=Mode.MATCH))
    with pytest.raises(RuntimeError, match="reset"):
        match.step(ZERO, ZERO)
    with pytest.raises(RuntimeError, match="reset"):
        _ = match.state


def test_step_after_the_match_is_over_raises_until_reset() -> None:
    match = Match(ArenaConfig(mode=Mode.MATCH, match_steps=3))
    match.reset(seed=0)
    results = [match.step(ZERO, ZERO) for _ in range(3)]
    assert [r.truncated for r in results] == [False, False, True]
    with pytest.raises(RuntimeError, match="over"):
        match.step(ZERO, ZERO)
    match.reset(seed=0)
    assert match.step(ZERO, ZERO).state.step == 1


def test_a_reported_agent_error_comes_with_the_next_step() -> None:
    match = Match(ArenaConfig(mode=Mode.MATCH))
    match.reset(seed=0)
    match.step(ZERO, ZERO)
    match.report_fault(AgentError, "yellow", "timeout after 20 ms", robot=2)
    result = match.step(ZERO, ZERO)
    (error,) = of_kind(result, AgentError)
    assert (error.team, error.robot, error.message) == ("yellow", 2, "timeout after 20 ms")
    assert error.step == result.state.step == 2 and error.sim_time_s == 2 * DT
    assert error.to_dict()["kind"] == "agent_error"
    assert not of_kind(match.step(ZERO, ZERO), AgentError)  # reported once


# --- official-mode fouls ----------------------------------------------------------------------


def official_match() -> Match:
    match = Match(ArenaConfig(mode=Mode.OFFICIAL, match_steps=2000))
    match.reset(seed=4)
    return match


def test_two_defenders_in_their_area_with_the_ball_give_a_penalty() -> None:
    match = official_match()
    robots = PARKED.copy()
    robots[0] = (-0.70, 0.15, 0.0)  # blue's keeper and blue_1 both in blue's goal area
    robots[1] = (-0.66, -0.15, 0.0)
    teleport(match, (-0.66, 0.0), robots)  # ... with the ball (the area is x < -0.60)
    result = match.step(ZERO, ZERO)
    (penalty,) = of_kind(result, Penalty)
    assert penalty.team == "yellow"  # awarded to the attackers
    assert penalty.reason == "two_defenders"
    expected = rules.penalty_placement("yellow", match.cfg)
    np.testing.assert_allclose(result.state.ball[:2], expected.ball_xy, atol=1e-12)
    assert result.state.ball[0] == pytest.approx(-0.375)  # blue's penalty mark
    np.testing.assert_allclose(result.state.robots[:, :3], expected.robots, atol=1e-12)


def test_ball_left_in_an_area_for_3_s_gives_a_penalty() -> None:
    match = official_match()
    teleport(match, (0.68, 0.25))  # in yellow's area, nobody near
    for k in range(1, 120):
        assert not of_kind(match.step(ZERO, ZERO), Penalty), k
    (penalty,) = of_kind(match.step(ZERO, ZERO), Penalty)  # 120 steps x 0.025 s = 3 s
    assert penalty.team == "blue"
    assert penalty.reason == "ball_in_area"


def test_two_attackers_in_the_area_with_the_ball_give_a_goal_kick() -> None:
    match = official_match()
    robots = PARKED.copy()
    robots[3] = (-0.68, 0.20, math.pi)  # yellow_0 and yellow_1 in blue's area
    robots[4] = (-0.68, -0.20, math.pi)
    teleport(match, (-0.65, 0.0), robots)
    result = match.step(ZERO, ZERO)
    assert not of_kind(result, Penalty)
    (kick,) = of_kind(result, GoalKick)
    assert kick.team == "blue"  # the defenders restart
    gk_y = float(PARKED[0, 1])  # blue's keeper picks the side of the ball
    expected = rules.goal_kick_placement("blue", gk_y, match.cfg)
    np.testing.assert_allclose(result.state.ball[:2], expected.ball_xy, atol=1e-12)
    assert result.state.ball[0] == pytest.approx(-0.60)


def test_match_mode_has_no_area_fouls() -> None:
    match = Match(ArenaConfig(mode=Mode.MATCH))
    match.reset(seed=4)
    robots = PARKED.copy()
    robots[0] = (-0.70, 0.15, 0.0)
    robots[1] = (-0.66, -0.15, 0.0)
    teleport(match, (-0.66, 0.0), robots)
    for _ in range(150):
        result = match.step(ZERO, ZERO)
        assert not of_kind(result, Penalty) and not of_kind(result, GoalKick)


@pytest.mark.parametrize("seed", [-1, 1.5, "7", True, [1, 2]])
def test_bad_seeds_are_clear_errors(seed: object) -> None:
    with pytest.raises(ValueError, match="seed must be None or a non-negative integer"):
        Match().reset(seed=seed)
