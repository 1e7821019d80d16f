from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from arena import rules
from arena.config import ArenaConfig, Mode
from arena.state import Side

CFG = ArenaConfig(mode=Mode.OFFICIAL)
HALF_DIAG = CFG.robot_size_m / math.sqrt(2.0)
SIGNS = (1.0, -1.0)
TEAMS_: tuple[Side, Side] = ("blue", "yellow")


def team_rows(p: rules.Placement, team: Side) -> np.ndarray:
    return p.robots[:3] if team == "blue" else p.robots[3:]


def attack_dir(team: Side, sign: float) -> float:
    return sign if team == "blue" else -sign


def assert_legal(p: rules.Placement, robot_gap: float = 0.11, ball_gap: float = 0.08) -> None:
    """No overlaps, and every robot fully inside the field rectangle."""
    xy = p.robots[:, :2]
    for i, j in itertools.combinations(range(6), 2):
        assert np.linalg.norm(xy[i] - xy[j]) >= robot_gap, (i, j, xy)
    assert np.all(np.linalg.norm(xy - p.ball_xy, axis=1) >= ball_gap)
    assert np.all(np.abs(xy[:, 0]) <= CFG.half_length_m - CFG.robot_size_m / 2)
    assert np.all(np.abs(xy[:, 1]) <= CFG.half_width_m - CFG.robot_size_m / 2)
    # clear of the corner triangles, whatever the heading
    assert np.all(np.abs(xy).sum(axis=1) + 2 * HALF_DIAG <= CFG.corner_sum_m)


def assert_facing_attack(p: rules.Placement, sign: float) -> None:
    for team in TEAMS_:
        expected = 0.0 if attack_dir(team, sign) > 0 else math.pi
        np.testing.assert_allclose(team_rows(p, team)[:, 2], expected)


def in_own_half(p: rules.Placement, team: Side, sign: float) -> np.ndarray:
    """Per robot: entirely in `team`'s own half."""
    return -team_rows(p, team)[:, 0] * attack_dir(team, sign) >= HALF_DIAG


# random placement


def test_random_placement_is_deterministic_per_seed() -> None:
    a = rules.random_placement(np.random.default_rng(7), CFG)
    b = rules.random_placement(np.random.default_rng(7), CFG)
    c = rules.random_placement(np.random.default_rng(8), CFG)
    np.testing.assert_array_equal(a.ball_xy, b.ball_xy)
    np.testing.assert_array_equal(a.robots, b.robots)
    assert not np.array_equal(a.robots, c.robots)


@pytest.mark.parametrize("seed", range(50))
def test_random_placement_spacing_and_box(seed: int) -> None:
    p = rules.random_placement(np.random.default_rng(seed), CFG)
    pts = np.vstack([p.ball_xy, p.robots[:, :2]])
    for i, j in itertools.combinations(range(7), 2):
        assert np.linalg.norm(pts[i] - pts[j]) >= 0.1
    assert np.all(np.abs(pts[:, 0]) <= 0.65) and np.all(np.abs(pts[:, 1]) <= 0.55)
    assert np.all((p.robots[:, 2] >= -math.pi) & (p.robots[:, 2] < math.pi))


def test_placement_is_read_only_and_checks_shapes() -> None:
    p = rules.kickoff_placement("blue", CFG)
    with pytest.raises(ValueError):
        p.robots[0, 0] = 1.0
    with pytest.raises(ValueError):
        rules.Placement(np.zeros(2), np.zeros((5, 3)))


# kickoff


@pytest.mark.parametrize("kicking,sign", list(itertools.product(TEAMS_, SIGNS)))
def test_kickoff_is_legal(kicking: Side, sign: float) -> None:
    p = rules.kickoff_placement(kicking, CFG, attack_sign=sign)
    np.testing.assert_array_equal(p.ball_xy, [0.0, 0.0])
    assert_legal(p)
    assert_facing_attack(p, sign)
    for team in TEAMS_:
        assert in_own_half(p, team, sign).all()
        gk = team_rows(p, team)[0]
        np.testing.assert_allclose(gk[:2], [-0.675 * attack_dir(team, sign), 0.0])
    other = "yellow" if kicking == "blue" else "blue"
    dist = np.linalg.norm(team_rows(p, other)[:, :2], axis=1)
    assert np.all(dist >= CFG.centre_radius_m + HALF_DIAG)
    striker = team_rows(p, kicking)[1]
    np.testing.assert_allclose(striker[:2], [-0.10 * attack_dir(kicking, sign), 0.0])


def test_kickoff_exact_positions() -> None:
    p = rules.kickoff_placement("yellow", CFG)
    expected = [
        [-0.675, 0.0, 0.0],
        [-0.30, 0.15, 0.0],
        [-0.30, -0.15, 0.0],
        [0.675, 0.0, math.pi],
        [0.10, 0.0, math.pi],
        [0.35, 0.20, math.pi],
    ]
    np.testing.assert_allclose(p.robots, expected)


# free ball


@pytest.mark.parametrize(
    "xy,q", [((0.3, 0.2), 1), ((-0.3, 0.2), 2), ((-0.3, -0.2), 3), ((0.3, -0.2), 4), ((0, 0), 1)]
)
def test_free_ball_quadrant(xy: tuple[float, float], q: int) -> None:
    assert rules.free_ball_quadrant(np.array(xy)) == q


MARKS = {1: (0.375, 0.40), 2: (-0.375, 0.40), 3: (-0.375, -0.40), 4: (0.375, -0.40)}


@pytest.mark.parametrize("q,sign", list(itertools.product(MARKS, SIGNS)))
def test_free_ball_placement(q: int, sign: float) -> None:
    mark = np.array(MARKS[q])
    ball = mark * 0.5  # anywhere in the quadrant
    p = rules.free_ball_placement(ball, CFG, attack_sign=sign)
    np.testing.assert_allclose(p.ball_xy, mark)
    assert_legal(p)
    assert_facing_attack(p, sign)
    for team in TEAMS_:
        rows, d = team_rows(p, team), attack_dir(team, sign)
        np.testing.assert_allclose(rows[0, :2], [-0.675 * d, 0.0])
        # robot 1: 0.2 m from the ball, between it and its own goal
        np.testing.assert_allclose(rows[1, :2], [mark[0] - 0.2 * d, mark[1]])
        np.testing.assert_allclose(rows[2, :2], [-0.45 * d, -0.5 * mark[1]])


# goal area and fouls


@pytest.mark.parametrize(
    "xy,inside",
    [
        ((0.60, 0.0), True),  # front edge
        ((0.5999, 0.0), False),
        ((0.70, 0.35), True),  # side edge
        ((0.70, 0.3501), False),
        ((0.75, 0.35), True),  # corner on the goal line
        ((0.80, 0.0), True),  # inside the goal
        ((0.80, 0.20), True),
        ((0.80, 0.25), False),  # behind the goal line, outside the goal
        ((0.85, 0.0), True),
        ((0.86, 0.0), False),
        ((-0.70, 0.0), False),  # the other goal area
    ],
)
def test_in_goal_area_boundaries(xy: tuple[float, float], inside: bool) -> None:
    assert bool(rules.in_goal_area(np.array(xy), 1.0, CFG)) is inside
    mirrored = np.array([-xy[0], xy[1]])
    assert bool(rules.in_goal_area(mirrored, -1.0, CFG)) is inside


def test_in_goal_area_vectorised() -> None:
    pts = np.array([[[0.7, 0.0], [0.0, 0.0]], [[0.6, -0.35], [0.9, 0.0]]])
    np.testing.assert_array_equal(rules.in_goal_area(pts, 1.0, CFG), [[True, False], [True, False]])


def robots_at(blue: list[tuple[float, float]], yellow: list[tuple[float, float]]) -> np.ndarray:
    out = np.zeros((6, 6))
    out[:, :2] = blue + yellow
    return out


FAR = [(-0.675, 0.0), (-0.3, 0.3), (-0.3, -0.3)]  # blue in its own half (attack_sign +1)
YELLOW_FAR = [(0.675, 0.0), (0.3, 0.3), (0.3, -0.3)]


def test_area_time_limit_is_120_steps() -> None:
    assert rules.area_time_limit_steps(CFG) == 120


def test_penalty_two_defenders_in_area() -> None:
    ball = np.array([0.65, 0.1])  # in yellow's area (yellow defends +x)
    yellow = [(0.70, 0.0), (0.65, 0.25), (0.3, -0.3)]
    robots = robots_at(FAR, yellow)
    assert rules.penalty_due(ball, robots, {}, CFG).awarded == "blue"
    # one defender in the area is allowed
    yellow_ok = [(0.70, 0.0), (0.55, 0.25), (0.3, -0.3)]
    assert rules.penalty_due(ball, robots_at(FAR, yellow_ok), {}, CFG) is None
    # two defenders in the area without the ball there is no foul
    assert rules.penalty_due(np.array([0.5, 0.1]), robots, {}, CFG) is None
    # swapped sides: yellow defends -x, blue is awarded there
    mirrored = robots.copy()
    mirrored[:, 0] *= -1
    assert rules.penalty_due(ball * [-1, 1], mirrored, {}, CFG, attack_sign=-1.0).awarded == "blue"
    assert rules.penalty_due(ball, mirrored, {}, CFG, attack_sign=-1.0) is None


def test_penalty_ball_in_area_too_long() -> None:
    ball = np.array([-0.70, 0.0])  # in blue's area
    robots = robots_at(FAR, YELLOW_FAR)
    assert rules.penalty_due(ball, robots, {"blue": 119, "yellow": 0}, CFG) is None
    assert rules.penalty_due(ball, robots, {"blue": 120, "yellow": 0}, CFG).awarded == "yellow"
    assert rules.penalty_due(ball, robots, {"yellow": 120}, CFG).awarded == "blue"
    assert rules.penalty_due(ball, robots, {"yellow": 120}, CFG).reason == "ball_in_area"


def test_ball_area_team() -> None:
    assert rules.ball_area_team(np.array([0.7, 0.0]), CFG) == "yellow"
    assert rules.ball_area_team(np.array([-0.7, 0.0]), CFG) == "blue"
    assert rules.ball_area_team(np.array([-0.7, 0.0]), CFG, attack_sign=-1.0) == "yellow"
    assert rules.ball_area_team(np.array([0.0, 0.0]), CFG) is None


def test_goal_kick_due() -> None:
    ball = np.array([-0.65, 0.1])  # blue's area
    blue = [(-0.70, 0.0), (-0.3, 0.3), (-0.3, -0.3)]
    yellow = [(0.675, 0.0), (-0.65, 0.25), (-0.68, -0.1)]
    assert rules.goal_kick_due(ball, robots_at(blue, yellow), CFG) == "blue"
    yellow_one = [(0.675, 0.0), (-0.55, 0.25), (-0.68, -0.1)]
    assert rules.goal_kick_due(ball, robots_at(blue, yellow_one), CFG) is None
    assert rules.goal_kick_due(np.array([-0.5, 0.1]), robots_at(blue, yellow), CFG) is None
    assert rules.goal_kick_due(ball, robots_at(blue, yellow), CFG, attack_sign=-1.0) is None


# restart placements


@pytest.mark.parametrize("awarded,sign", list(itertools.product(TEAMS_, SIGNS)))
def test_penalty_placement(awarded: Side, sign: float) -> None:
    p = rules.penalty_placement(awarded, CFG, attack_sign=sign)
    defending: Side = "yellow" if awarded == "blue" else "blue"
    d = attack_dir(awarded, sign)  # the penalty goal is at x = 0.75 * d
    np.testing.assert_allclose(p.ball_xy, [0.375 * d, 0.0])
    assert_legal(p)
    assert_facing_attack(p, sign)
    np.testing.assert_allclose(team_rows(p, defending)[0, :2], [0.7125 * d, 0.0])
    np.testing.assert_allclose(team_rows(p, awarded)[1, :2], [0.275 * d, 0.0])
    # everyone else entirely in the half away from the penalty goal
    others = np.vstack([team_rows(p, awarded)[[0, 2]], team_rows(p, defending)[1:]])
    assert np.all(others[:, 0] * d <= -HALF_DIAG)


@pytest.mark.parametrize(
    "defending,gk_y,sign", list(itertools.product(TEAMS_, (0.1, 0.0, -0.1), SIGNS))
)
def test_goal_kick_placement(defending: Side, gk_y: float, sign: float) -> None:
    p = rules.goal_kick_placement(defending, gk_y, CFG, attack_sign=sign)
    own = -attack_dir(defending, sign)  # the defended goal is at x = 0.75 * own
    side = 1.0 if gk_y >= 0 else -1.0
    np.testing.assert_allclose(p.ball_xy, [0.60 * own, side * 0.3535])
    assert_legal(p)
    assert_facing_attack(p, sign)
    np.testing.assert_allclose(team_rows(p, defending)[0, :2], [0.70 * own, side * 0.3535])
    attacking: Side = "yellow" if defending == "blue" else "blue"
    assert in_own_half(p, attacking, sign).all()
    # VSSReferee's y = 0.3535 puts the ball just outside the area's corner, so no foul is due
    assert rules.ball_area_team(p.ball_xy, CFG, attack_sign=sign) is None
    assert rules.goal_kick_due(p.ball_xy, p.robots, CFG, attack_sign=sign) is None
    assert rules.penalty_due(p.ball_xy, p.robots, {}, CFG, attack_sign=sign) is None


def test_goal_kick_keeper_moves_beside_ball_when_no_room_behind() -> None:
    cfg = dataclasses.replace(CFG, goal_area_depth_m=0.05)  # ball at 0.70: no room behind
    p = rules.goal_kick_placement("yellow", 0.2, cfg)
    np.testing.assert_allclose(p.ball_xy, [0.70, 0.3535])
    np.testing.assert_allclose(p.robots[3, :2], [0.70, 0.2535])


# goals


@pytest.mark.parametrize(
    "xy,sign,scorer",
    [
        ((0.76, 0.19), 1.0, "blue"),
        ((0.76, 0.21), 1.0, None),  # outside the posts
        ((-0.76, -0.19), 1.0, "yellow"),
        ((-0.76, 0.21), 1.0, None),
        ((0.75, 0.0), 1.0, None),  # on the line is not in
        ((0.76, 0.0), -1.0, "yellow"),
        ((-0.76, 0.0), -1.0, "blue"),
        ((0.0, 0.0), 1.0, None),
    ],
)
def test_goal_scored(xy: tuple[float, float], sign: float, scorer: Side | None) -> None:
    assert rules.goal_scored(np.array(xy), CFG, attack_sign=sign) == scorer
