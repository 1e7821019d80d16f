"""World state records.

The world state is held as two small numpy arrays, because observations, events and rewards are
computed from it every step and array arithmetic is far cheaper than per-object records. The
record classes (`RobotState`, `BallState`) are views made on demand for readable code.

Array layouts (world frame, SI units; velocities are finite differences over one env step):
- `ball`: shape (4,), [x, y, vx, vy]
- `robots`: shape (6, 6), rows blue_0, blue_1, blue_2, yellow_0, yellow_1, yellow_2,
  columns [x, y, theta_rad, vx, vy, omega_radps]; theta in (-pi, pi], 0 along +x.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

import numpy as np

Side = Literal["blue", "yellow"]
TEAMS: tuple[Side, Side] = ("blue", "yellow")
ROBOTS_PER_TEAM = 3

# the envs' agents, in world robot order: blue_0..blue_2, then yellow_0..yellow_2
AGENTS: tuple[str, ...] = tuple(f"{team}_{i}" for team in TEAMS for i in range(ROBOTS_PER_TEAM))
SEED_HIGH = 2**63 - 1  # the envs draw their match seeds from [0, SEED_HIGH)

BALL_X, BALL_Y, BALL_VX, BALL_VY = range(4)
R_X, R_Y, R_THETA, R_VX, R_VY, R_OMEGA = range(6)


def team_offset(team: Side) -> int:
    """Row of a team's robot 0 in `WorldState.robots`."""
    if team == "blue":
        return 0
    if team == "yellow":
        return ROBOTS_PER_TEAM
    raise ValueError(f"unknown team {team!r}: expected 'blue' or 'yellow'")


def other_team(team: Side) -> Side:
    """The opponent of `team`."""
    return "yellow" if team == "blue" else "blue"


@dataclasses.dataclass(frozen=True, slots=True)
class BallState:
    x: float
    y: float
    vx: float
    vy: float

    @property
    def speed_mps(self) -> float:
        return math.hypot(self.vx, self.vy)


@dataclasses.dataclass(frozen=True, slots=True)
class RobotState:
    team: Side
    robot_id: int
    x: float
    y: float
    theta_rad: float
    vx: float
    vy: float
    omega_radps: float


@dataclasses.dataclass(frozen=True, slots=True)
class WorldState:
    """A snapshot of the world after an env step. The arrays are read-only."""

    step: int
    sim_time_s: float
    ball: np.ndarray
    robots: np.ndarray
    score: tuple[int, int] = (0, 0)  # (blue, yellow)
    half: int = 1
    # official mode swaps sides at half time: when True blue attacks -x in world coordinates
    swapped: bool = False

    @property
    def ball_state(self) -> BallState:
        b = self.ball
        return BallState(float(b[0]), float(b[1]), float(b[2]), float(b[3]))

    def robot(self, team: Side, robot_id: int) -> RobotState:
        """One robot as a record."""
        if not 0 <= robot_id < ROBOTS_PER_TEAM:
            raise ValueError(f"robot_id must be 0..{ROBOTS_PER_TEAM - 1}, got {robot_id}")
        r = self.robots[team_offset(team) + robot_id]
        return RobotState(team, robot_id, *(float(v) for v in r))

    def team_robots(self, team: Side) -> np.ndarray:
        """The (3, 6) rows of one team."""
        i = team_offset(team)
        return self.robots[i : i + ROBOTS_PER_TEAM]

    def attack_sign(self, team: Side) -> float:
        """+1 if `team` attacks +x in world coordinates, else -1."""
        blue_sign = -1.0 if self.swapped else 1.0
        return blue_sign if team == "blue" else -blue_sign

    def in_frame(self, team: Side) -> WorldState:
        """The state seen from `team`'s frame, in which it attacks +x and is listed first.

        Mirroring reflects x (x, vx, omega negated; theta -> pi - theta). The team's own robots
        come first in the returned `robots` array, the opponents second, and `score` is
        (own, opponent).
        """
        own, opp = team_offset(team), team_offset(other_team(team))
        robots = np.concatenate([self.robots[own : own + 3], self.robots[opp : opp + 3]])
        ball = self.ball.copy()
        score = self.score if team == "blue" else (self.score[1], self.score[0])
        if self.attack_sign(team) < 0:
            ball[[BALL_X, BALL_VX]] *= -1.0
            robots[:, [R_X, R_VX, R_OMEGA]] *= -1.0
            robots[:, R_THETA] = wrap_angle(math.pi - robots[:, R_THETA])
        ball.setflags(write=False)
        robots.setflags(write=False)
        return dataclasses.replace(self, ball=ball, robots=robots, score=score, swapped=False)


def wrap_angle(angle_rad: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles into (-pi, pi]."""
    return math.pi - np.mod(math.pi - np.asarray(angle_rad), 2.0 * math.pi)
