"""Match rules: start and restart placements, fouls and goals, as pure functions of positions.

Nothing here touches physics or time beyond step counts handed in by the caller. Sources are
../shared/spec/vsss_rsoccer_reference.md §6 (rSoccer reset) and §8 (IEEE VSSS rules as the
VSSReferee implements them).

Conventions: world coordinates in metres; robot arrays have rows blue_0..2 then yellow_0..2 and
at least the columns [x, y] (placements add theta); robot 0 of each team is its goalkeeper.
`attack_sign` is +1 when blue attacks +x (the normal sides) and -1 after the official-mode side
swap, so blue defends the goal at x = -0.75 * attack_sign.

Formations are written in a team's own-side frame as (depth, y): depth is the distance from the
centre line towards the team's own goal (negative depth is in the opponent half), y is the world
y. `_pose` mirrors depth into world x by team and attack sign, so each formation is written once.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence

import numpy as np

from arena.config import ArenaConfig
from arena.state import ROBOTS_PER_TEAM, TEAMS, Side, other_team, team_offset

# rSoccer spawns every object at least this far from all earlier ones (§6)
SPAWN_MIN_DIST_M = 0.1
# rSoccer's spawn box stays this far inside the walls (x in ±0.65, y in ±0.55 on the 3v3 field)
SPAWN_MARGIN_M = 0.1
# VSSReferee replacements: goalkeeper at 0.675 from the centre line, robots 0.2 m from a free ball
GK_DEPTH_M = 0.675
FREE_BALL_ROBOT_DIST_M = 0.2
# a kicker (kickoff, penalty) or a goal-kicking keeper stands this far behind the ball
KICKER_DIST_M = 0.10

Spot = tuple[float, float]  # (depth, y) in a team's own-side frame


@dataclasses.dataclass(frozen=True, slots=True)
class Placement:
    """Poses for a (re)start: `ball_xy` (2,) and `robots` (6, 3) [x, y, theta_rad], read-only.

    Velocities are not part of a placement: the caller zeroes them.
    """

    ball_xy: np.ndarray
    robots: np.ndarray

    def __post_init__(self) -> None:
        ball = np.array(self.ball_xy, dtype=np.float64)
        robots = np.array(self.robots, dtype=np.float64)
        if ball.shape != (2,) or robots.shape != (2 * ROBOTS_PER_TEAM, 3):
            raise ValueError(
                f"expected ball (2,) and robots (6, 3), got {ball.shape} and {robots.shape}"
            )
        ball.setflags(write=False)
        robots.setflags(write=False)
        object.__setattr__(self, "ball_xy", ball)
        object.__setattr__(self, "robots", robots)


def _attack_dir(team: Side, attack_sign: float) -> float:
    """+1 if `team` attacks +x in world coordinates, else -1."""
    return float(attack_sign) if team == "blue" else -float(attack_sign)


def _pose(team: Side, depth: float, y: float, attack_sign: float) -> np.ndarray:
    """[x, y, theta] of a robot at `depth` on `team`'s side, facing the goal it attacks."""
    sign = _attack_dir(team, attack_sign)
    return np.array([-depth * sign, y, 0.0 if sign > 0 else math.pi])


def _placement(
    ball_xy: Sequence[float], spots: Mapping[Side, Sequence[Spot]], attack_sign: float
) -> Placement:
    """A placement from three (depth, y) spots per team, listed by robot id."""
    robots = [_pose(team, d, y, attack_sign) for team in TEAMS for d, y in spots[team]]
    return Placement(np.asarray(ball_xy, dtype=np.float64), np.stack(robots))


def random_placement(rng: np.random.Generator, cfg: ArenaConfig) -> Placement:
    """rSoccer's reset (§6): uniform ball and robots, at least 0.1 m apart, random headings.

    The ball, then blue 0..2, then yellow 0..2 are drawn uniformly in the box |x| <= 0.65,
    |y| <= 0.55 (the field less 0.1 m); each robot is redrawn until it is >= 0.1 m from every
    object placed before it. The six headings are drawn last, uniform in [-pi, pi). The draw
    order is fixed, so a seed fixes the placement.
    """
    hi = np.array([cfg.half_length_m - SPAWN_MARGIN_M, cfg.half_width_m - SPAWN_MARGIN_M])
    placed = [rng.uniform(-hi, hi)]
    for _ in range(2 * ROBOTS_PER_TEAM):
        while True:
            xy = rng.uniform(-hi, hi)
            if min(math.dist(xy, p) for p in placed) >= SPAWN_MIN_DIST_M:
                break
        placed.append(xy)
    theta = rng.uniform(-math.pi, math.pi, size=2 * ROBOTS_PER_TEAM)
    return Placement(placed[0], np.column_stack([np.stack(placed[1:]), theta]))


def kickoff_placement(kicking: Side, cfg: ArenaConfig, *, attack_sign: float = 1.0) -> Placement:
    """Kickoff: the ball at the centre, every robot in its own half facing the opponent goal.

    IEEE rule (§8): all robots in their own half, the team not kicking off outside the centre
    circle. Formation, as (depth from the centre line towards the own goal, y):
    - both goalkeepers at (0.675, 0), VSSReferee's default;
    - kicking team: striker (robot 1) at (0.10, 0), just behind the ball; support (robot 2) at
      (0.35, 0.20);
    - other team: robots 1 and 2 at (0.30, +-0.15), 0.335 m from the centre, clear of the circle
      (0.20 m plus the robot's 0.053 m half-diagonal).
    """
    gk = (GK_DEPTH_M, 0.0)
    spots = {
        kicking: [gk, (KICKER_DIST_M, 0.0), (0.35, 0.20)],
        other_team(kicking): [gk, (0.30, 0.15), (0.30, -0.15)],
    }
    return _placement((0.0, 0.0), spots, attack_sign)


def free_ball_quadrant(ball_xy: Sequence[float]) -> int:
    """VSSReferee's quadrant of a point: 1 = (+x, +y), 2 = (-x, +y), 3 = (-x, -y), 4 = (+x, -y).

    A coordinate of exactly 0 counts as positive.
    """
    right, top = ball_xy[0] >= 0.0, ball_xy[1] >= 0.0
    if top:
        return 1 if right else 2
    return 4 if right else 3


def free_ball_placement(
    ball_xy: Sequence[float], cfg: ArenaConfig, *, attack_sign: float = 1.0
) -> Placement:
    """Free ball: the ball on the mark of its quadrant, two robots facing it from 0.2 m.

    The ball goes to (+-0.375, +-0.40), keeping the signs of its quadrant. For each team:
    goalkeeper at (0.675, 0); robot 1 at 0.2 m from the ball along x on the team's own side (so
    it faces the ball and the opponent goal); robot 2 at (0.45, -0.5 * mark y), on the far side
    of the field from the ball. The spacing was checked for all quadrants and both attack signs
    (robots >= 0.11 m apart, >= 0.08 m from the ball).
    """
    q = free_ball_quadrant(ball_xy)
    sx, sy = (1.0 if q in (1, 4) else -1.0), (1.0 if q in (1, 2) else -1.0)
    mark = np.array([sx * cfg.free_ball_mark_x_m, sy * cfg.free_ball_mark_y_m])
    spots: dict[Side, list[Spot]] = {}
    for team in TEAMS:
        # depth of the ball in this team's frame; the robot stands 0.2 m nearer its own goal
        ball_depth = -float(mark[0]) * _attack_dir(team, attack_sign)
        spots[team] = [
            (GK_DEPTH_M, 0.0),
            (ball_depth + FREE_BALL_ROBOT_DIST_M, float(mark[1])),
            (0.45, -0.5 * float(mark[1])),
        ]
    return _placement(mark, spots, attack_sign)


def in_goal_area(xy: np.ndarray, defended_sign: float, cfg: ArenaConfig) -> np.ndarray:
    """Whether points lie in the goal area of the goal at x = defended_sign * 0.75.

    The area is the 0.15 m x 0.70 m rectangle in front of the goal line; the goal itself
    (0.10 m deep, 0.40 m wide) counts too. Boundary lines belong to the area.

    Args:
        xy: points, shape (..., 2).
        defended_sign: +1 for the goal at +x, -1 for the goal at -x.
        cfg: field geometry.

    Returns:
        Bool array of shape xy.shape[:-1].
    """
    xy = np.asarray(xy, dtype=np.float64)
    depth = xy[..., 0] * np.sign(defended_sign)  # distance from the centre line towards the goal
    ay = np.abs(xy[..., 1])
    line = cfg.half_length_m
    area = (
        (depth >= line - cfg.goal_area_depth_m)
        & (depth <= line)
        & (ay <= cfg.goal_area_width_m / 2)
    )
    goal = (depth > line) & (depth <= line + cfg.goal_depth_m) & (ay <= cfg.goal_width_m / 2)
    return area | goal


def _defended_sign(team: Side, attack_sign: float) -> float:
    return -_attack_dir(team, attack_sign)


def _robots_in_area(
    robots: np.ndarray, team: Side, area_team: Side, cfg: ArenaConfig, attack_sign: float
) -> int:
    """How many of `team`'s robot centres are in the goal area that `area_team` defends."""
    i = team_offset(team)
    rows = np.asarray(robots)[i : i + ROBOTS_PER_TEAM, :2]
    return int(np.count_nonzero(in_goal_area(rows, _defended_sign(area_team, attack_sign), cfg)))


def ball_area_team(
    ball_xy: Sequence[float], cfg: ArenaConfig, *, attack_sign: float = 1.0
) -> Side | None:
    """The team whose goal area holds the ball, or None; for the caller's area-time counters."""
    for team in TEAMS:
        if in_goal_area(np.asarray(ball_xy), _defended_sign(team, attack_sign), cfg):
            return team
    return None


def area_time_limit_steps(cfg: ArenaConfig) -> int:
    """cfg.ball_in_area_max_time_s in env steps (3 s -> 120 steps at 0.025 s)."""
    return round(cfg.ball_in_area_max_time_s / cfg.dt_s)


@dataclasses.dataclass(frozen=True, slots=True)
class PenaltyCall:
    """A penalty kick for `awarded`; `reason` is "two_defenders" or "ball_in_area"."""

    awarded: Side
    reason: str


def penalty_due(
    ball_xy: Sequence[float],
    robots: np.ndarray,
    area_steps: Mapping[Side, int],
    cfg: ArenaConfig,
    *,
    attack_sign: float = 1.0,
) -> PenaltyCall | None:
    """The penalty kick due now, or None.

    Rule (VSSReferee README and checker_twodefenders, §8), for a defending team D:
    (a) the ball is in D's goal area and two or more of D's robots have their centres in it
        (VSSReferee asks for >= 50 % of the robot inside, which the centre stands for); or
    (b) the ball has stayed in D's goal area for ballInAreaMaxTime (3 s) without D's keeper
        clearing it: area_steps[D] >= area_time_limit_steps(cfg).
    Either awards the penalty to D's opponent.

    Args:
        ball_xy: ball centre (2,).
        robots: (6, >=2) robot rows, [x, y, ...].
        area_steps: per team, the consecutive steps up to now the ball has been in the goal area
            that team defends (see `ball_area_team`); missing teams count as 0.
        cfg: geometry and the time limit.
        attack_sign: +1 if blue attacks +x.
    """
    limit = area_time_limit_steps(cfg)
    ball_team = ball_area_team(ball_xy, cfg, attack_sign=attack_sign)
    for team in TEAMS:
        if ball_team == team and _robots_in_area(robots, team, team, cfg, attack_sign) >= 2:
            return PenaltyCall(other_team(team), "two_defenders")
        if area_steps.get(team, 0) >= limit:
            return PenaltyCall(other_team(team), "ball_in_area")
    return None


def goal_kick_due(
    ball_xy: Sequence[float], robots: np.ndarray, cfg: ArenaConfig, *, attack_sign: float = 1.0
) -> Side | None:
    """The team awarded a goal kick, or None: two attacking robot centres in the defending
    team's goal area while the ball is in it (VSSReferee README, §8). The defender kicks."""
    defending = ball_area_team(ball_xy, cfg, attack_sign=attack_sign)
    if defending is None:
        return None
    if _robots_in_area(robots, other_team(defending), defending, cfg, attack_sign) >= 2:
        return defending
    return None


def penalty_placement(awarded: Side, cfg: ArenaConfig, *, attack_sign: float = 1.0) -> Placement:
    """Penalty kick for `awarded` at the goal of the other team (the defender).

    In the defender's frame: ball on the penalty mark (0.375, 0); defending keeper on its goal
    line (0.7125, 0: the robot's back face on the line). The kicker, `awarded`'s robot 1, stands
    0.10 m behind the ball towards the centre. Everyone else waits in the kicker's own half, in
    the kicker's frame: its keeper at (0.675, 0), its robot 2 at (0.25, 0.30), the defender's
    robots 1 and 2 at (0.25, -0.30) and (0.45, -0.30). Every robot faces the goal it attacks.
    """
    mark = cfg.penalty_mark_x_m
    defending = other_team(awarded)
    spots = {
        # depth -x in one team's frame is depth +x in the other's
        awarded: [(GK_DEPTH_M, 0.0), (-(mark - KICKER_DIST_M), 0.0), (0.25, 0.30)],
        defending: [
            (cfg.half_length_m - cfg.robot_size_m / 2, 0.0),
            (-0.25, -0.30),
            (-0.45, -0.30),
        ],
    }
    ball_x = mark * _defended_sign(defending, attack_sign)
    return _placement((ball_x, 0.0), spots, attack_sign)


def goal_kick_placement(
    defending: Side, gk_y: float, cfg: ArenaConfig, *, attack_sign: float = 1.0
) -> Placement:
    """Goal kick for `defending`, on the side of its keeper (`gk_y` >= 0: +y).

    In the defender's frame: the ball at (0.60, +-0.3535), VSSReferee's spot (x on the front line
    of the goal area, y = 0.375 - ball radius, so the centre is just outside the area's corner and
    no area foul is due at the restart); the keeper 0.10 m behind it towards its goal line, or
    beside it (0.10 m nearer y = 0) if that would put it through the goal-line wall; the other
    defenders at (0.45, +-0.30). Attackers in their own half: keeper at (0.675, 0), robots 1 and 2
    at (0.20, +-0.30). Every robot faces the goal it attacks.
    """
    side = 1.0 if gk_y >= 0 else -1.0
    ball_depth = cfg.half_length_m - cfg.goal_area_depth_m
    ball_y = side * (0.375 - cfg.ball_radius_m)  # VSSReferee replacer.cpp's constant
    gk: Spot = (ball_depth + KICKER_DIST_M, ball_y)
    if gk[0] > cfg.half_length_m - cfg.robot_size_m / 2:
        gk = (ball_depth, ball_y - side * KICKER_DIST_M)
    spots = {
        defending: [gk, (0.45, 0.30), (0.45, -0.30)],
        other_team(defending): [(GK_DEPTH_M, 0.0), (0.20, 0.30), (0.20, -0.30)],
    }
    ball_x = ball_depth * _defended_sign(defending, attack_sign)
    return _placement((ball_x, ball_y), spots, attack_sign)


def goal_scored(
    ball_xy: Sequence[float], cfg: ArenaConfig, *, attack_sign: float = 1.0
) -> Side | None:
    """The team that scored, or None: the ball centre is past a goal line (|x| > 0.75) and
    between the posts (|y| < 0.20). With attack_sign +1, blue scores at x > +0.75."""
    x, y = float(ball_xy[0]), float(ball_xy[1])
    if abs(x) <= cfg.half_length_m or abs(y) >= cfg.goal_width_m / 2:
        return None
    blue_scores = (x > 0) == (attack_sign > 0)
    return "blue" if blue_scores else "yellow"
