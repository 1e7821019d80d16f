"""The event stream: touches, possession, passes, interceptions, shots, goals (definitions in
arena/events.py), the possession clock, and the common fields every event carries."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from scenes import DT, PARKED, ZERO

from arena.config import ArenaConfig, Mode
from arena.events import (
    EVENT_TYPES,
    AgentError,
    Event,
    Goal,
    Interception,
    Pass,
    Possession,
    Shot,
    Touch,
)
from arena.match import Match


def new_match(robots: dict[int, tuple[float, float, float]], ball_xy, ball_v=None) -> Match:
    """A match-mode match with the bodies placed (and the detector restarted, as at a restart)."""
    match = Match(ArenaConfig(mode=Mode.MATCH, match_steps=10_000))
    match.reset(seed=0)
    poses = PARKED.copy()
    for row, pose in robots.items():
        poses[row] = pose
    match._physics.place(
        np.asarray(ball_xy, float), poses, None if ball_v is None else np.asarray(ball_v, float)
    )
    match.detector.restart()
    return match


def move_ball(match: Match, ball_xy, ball_v=None) -> None:
    """Move only the ball, mid-play (the detector keeps its memory)."""
    robots = match._physics.read()[1:, :3].copy()
    match._physics.place(
        np.asarray(ball_xy, float), robots, None if ball_v is None else np.asarray(ball_v, float)
    )


def play(match: Match, steps: int, blue=ZERO, yellow=ZERO) -> list[Event]:
    events: list[Event] = []
    for _ in range(steps):
        events += match.step(blue, yellow).events
    return events


def of_kind(events, cls) -> list:
    return [e for e in events if isinstance(e, cls)]


def drive(robot: int, speed: float = 1.0) -> np.ndarray:
    a = np.zeros((3, 2))
    a[robot] = (speed, speed)
    return a


# --- possession, pass, interception -------------------------------------------------------


def test_rolled_pass_to_a_teammate() -> None:
    # blue 1 has the ball 0.08 m ahead of it (within the 0.1 m radius) and it rolls at
    # 0.8 m/s to blue 2, 0.45 m further along the same line
    match = new_match({1: (-0.30, 0.0, 0.0), 2: (0.15, 0.0, math.pi)}, (-0.22, 0.0), (0.8, 0.0))
    events = play(match, 40)
    first, second = of_kind(events, Possession)  # exactly two changes of control
    assert (first.team, first.robot, first.from_team, first.from_robot) == ("blue", 1, None, None)
    assert first.step == 1
    assert (second.team, second.robot, second.from_team, second.from_robot) == (
        "blue",
        2,
        "blue",
        1,
    )
    (pass_,) = of_kind(events, Pass)
    assert (pass_.team, pass_.robot, pass_.to_robot) == ("blue", 1, 2)
    assert pass_.step == second.step
    # distance between the two robots' centres at the step of the pass (neither moved)
    assert pass_.distance_m == pytest.approx(0.45, abs=1e-6)
    # the ball is within 0.1 m of blue 2 when it changes hands, and not before
    assert math.hypot(pass_.x - 0.15, pass_.y) < 0.1
    assert not of_kind(events, Interception)
    # blue 2 stopped the ball: its body touched it
    assert [(t.team, t.robot) for t in of_kind(events, Touch)] == [("blue", 2)]


def test_rolled_interception_by_an_opponent() -> None:
    match = new_match({1: (-0.30, 0.0, 0.0), 4: (0.15, 0.0, math.pi)}, (-0.22, 0.0), (0.8, 0.0))
    events = play(match, 40)
    first, second = of_kind(events, Possession)
    assert (first.team, first.robot) == ("blue", 1)
    assert (second.team, second.robot, second.from_team, second.from_robot) == (
        "yellow",
        1,
        "blue",
        1,
    )
    (interception,) = of_kind(events, Interception)
    assert (interception.team, interception.robot, interception.from_robot) == ("yellow", 1, 1)
    assert interception.step == second.step
    assert not of_kind(events, Pass)


def test_moved_ball_pass_then_interception() -> None:
    match = new_match(
        {1: (-0.30, 0.0, 0.0), 2: (0.10, 0.0, math.pi), 4: (0.40, 0.2, 0.0)}, (-0.22, 0.0)
    )
    events = play(match, 3)
    assert [(e.team, e.robot) for e in of_kind(events, Possession)] == [("blue", 1)]
    move_ball(match, (0.02, 0.0))  # 0.08 from blue 2, 0.32 from blue 1
    events = play(match, 3)
    (pass_,) = of_kind(events, Pass)
    assert (pass_.robot, pass_.to_robot, pass_.step) == (1, 2, 4)
    move_ball(match, (0.40, 0.12))  # 0.08 from yellow 1
    events = play(match, 3)
    (interception,) = of_kind(events, Interception)
    assert (interception.team, interception.robot, interception.from_robot) == ("yellow", 1, 2)
    assert interception.step == 7 and not of_kind(events, Pass)


def test_control_is_kept_while_within_the_radius() -> None:
    # blue 1 has the ball; yellow 1 comes nearer but blue 1 stays within 0.1 m: no change
    match = new_match({1: (-0.30, 0.0, 0.0), 4: (-0.16, 0.0, math.pi)}, (-0.23, 0.0))
    events = play(match, 5)
    assert [(e.team, e.robot) for e in of_kind(events, Possession)] == [("blue", 1)]
    # and nobody within the radius: the last controller keeps it, no event
    move_ball(match, (0.3, 0.0))
    assert not of_kind(play(match, 5), Possession)
    assert match.detector.holder == 1


# --- touches ------------------------------------------------------------------------------


def test_touch_when_a_robot_starts_touching_the_ball() -> None:
    match = new_match({1: (-0.40, 0.0, 0.0)}, (-0.20, 0.0))
    blue = drive(1)
    touches_at, ball_x = [], []
    for _ in range(12):
        result = match.step(blue, ZERO)
        ball_x.append(float(result.state.ball[0]))
        touches_at += [(e.step, e.team, e.robot) for e in of_kind(result.events, Touch)]
    (touch,) = touches_at[:1]
    step = touch[0]
    assert touch[1:] == ("blue", 1)
    # the ball was at rest until the step of the touch and moves from then on (Chipmunk moves
    # bodies before it solves contacts, so a contact in a step's last substep shows up in the
    # ball's position one step later)
    assert all(x == -0.20 for x in ball_x[: step - 1])
    assert ball_x[step] > -0.20
    # reaching the ball takes 0.2 - 0.059 m of run-up: ~0.16 s at this acceleration
    assert 5 <= step <= 9


def test_one_touch_for_a_lasting_contact() -> None:
    # a robot slowly pins the ball against the bottom wall: one contact, one touch
    match = new_match({1: (0.0, -0.50, -math.pi / 2)}, (0.0, -0.65 + 0.022))
    events = play(match, 60, blue=drive(1, 0.3))
    touches = of_kind(events, Touch)
    assert [(t.team, t.robot) for t in touches] == [("blue", 1)]


# --- shots and goals ----------------------------------------------------------------------


def push_then_coast(match: Match, blue=ZERO, yellow=ZERO, steps: int = 60) -> list[Event]:
    """Drive until the first touch, then let the ball roll on its own."""
    events: list[Event] = []
    touched = False
    for _ in range(steps):
        result = match.step(ZERO if touched else blue, ZERO if touched else yellow)
        events += result.events
        touched = touched or bool(of_kind(result.events, Touch))
        if result.goal is not None:
            break
    return events


def test_shot_then_goal_carry_the_scorer() -> None:
    match = new_match({1: (0.15, 0.05, 0.0)}, (0.30, 0.05))
    events = push_then_coast(match, blue=drive(1))
    (touch,) = of_kind(events, Touch)
    (shot,) = of_kind(events, Shot)
    (goal,) = of_kind(events, Goal)
    assert (shot.team, shot.robot) == ("blue", 1)
    assert touch.step <= shot.step < goal.step
    assert shot.target_y == pytest.approx(0.05, abs=0.01)  # straight along y = 0.05
    # the first step the ball heads for the mouth fast enough to roll over the line
    assert 0.1 <= shot.speed_mps <= 1.25
    assert shot.speed_mps**2 / (2 * 0.14) >= 0.75 - shot.x
    assert (goal.team, goal.robot, goal.own_goal) == ("blue", 1, False)
    assert (goal.score_blue, goal.score_yellow) == (1, 0)
    assert goal.x > 0.75 and abs(goal.y) < 0.2


def test_own_goal_has_no_scorer_robot() -> None:
    # yellow defends +x; its robot 1 pushes the ball into its own goal
    match = new_match({4: (0.45, 0.0, 0.0)}, (0.60, 0.0))
    events = push_then_coast(match, yellow=drive(1))
    (goal,) = of_kind(events, Goal)
    assert (goal.team, goal.robot, goal.own_goal) == ("blue", None, True)
    assert not of_kind(events, Shot)  # a shot is at the opponent's goal


@pytest.mark.parametrize(
    ("pose", "ball", "speed"),
    [
        ((0.0, 0.0, math.pi / 2), (0.0, 0.12), 1.0),  # at the side wall
        ((0.0, 0.0, math.pi), (-0.12, 0.0), 1.0),  # at its own goal
        ((0.15, 0.0, 0.0), (0.30, 0.0), 0.15),  # too slow to reach the goal line
    ],
    ids=["side wall", "own goal", "too slow"],
)
def test_no_shot_unless_heading_into_the_goal_fast_enough(pose, ball, speed) -> None:
    match = new_match({1: pose}, ball)
    events = push_then_coast(match, blue=drive(1, speed), steps=80)
    assert of_kind(events, Touch)
    assert not of_kind(events, Shot)


# --- possession clock ---------------------------------------------------------------------


def test_possession_clock_counts_steps_per_team() -> None:
    match = new_match({1: (-0.30, 0.0, 0.0), 4: (0.30, 0.0, math.pi)}, (0.0, 0.0))
    play(match, 10)  # nobody within 0.1 m of the ball: nobody's clock runs
    assert match.possession_steps == (0, 0)
    move_ball(match, (-0.22, 0.0))
    play(match, 30)
    assert match.possession_steps == (30, 0)
    move_ball(match, (0.22, 0.0))
    play(match, 20)
    assert match.possession_steps == (30, 20)
    # the clock keeps running for the last controller while nobody is near
    move_ball(match, (0.0, 0.3))
    play(match, 5)
    assert match.possession_steps == (30, 25)


# --- common fields ------------------------------------------------------------------------


def test_every_event_has_step_time_and_a_dict_with_its_kind() -> None:
    match = Match(ArenaConfig(mode=Mode.OFFICIAL, match_steps=3000))
    result = match.reset(seed=21)
    events = list(result.events)
    rng = np.random.default_rng(21)
    a = np.zeros((6, 2))
    for k in range(3000):
        a += -0.1 * a + 0.3 * rng.standard_normal((6, 2))
        np.clip(a, -1, 1, out=a)
        blue, yellow = a[:3].copy(), a[3:].copy()
        if k == 100:
            blue[2, 0] = np.nan
        if k == 200:
            match.report_fault(AgentError, "blue", "boom")
        result = match.step(blue, yellow)
        for e in result.events:
            assert e.step == result.state.step
        events += result.events
    kinds = {e.kind for e in events}
    assert {"kickoff", "half_time", "touch", "possession", "invalid_action", "agent_error"} <= (
        kinds
    )
    assert set(EVENT_TYPES) >= kinds
    for e in events:
        assert e.sim_time_s == e.step * DT
        d = e.to_dict()
        assert d["kind"] == e.kind and EVENT_TYPES[d["kind"]] is type(e)
        assert d["step"] == e.step and d["sim_time_s"] == e.sim_time_s
        json.dumps(d)  # JSON-ready
        fields = {k: v for k, v in d.items() if k != "kind"}
        assert type(e)(**fields) == e  # the dict is the whole record
        assert e.team in (None, "blue", "yellow")
        assert e.robot is None or e.robot in (0, 1, 2)
        assert set(e.details) == {f.name for f in dataclasses.fields(e)} - {
            "step",
            "sim_time_s",
            "team",
            "robot",
            "x",
            "y",
        }
