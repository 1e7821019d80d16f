"""Two simple built-in controllers, for demos and smoke tests (not league entrants yet)."""

from __future__ import annotations

import math

import numpy as np

from arena.opponent import OrnsteinUhlenbeck
from arena.state import Team, WorldState

GOAL_X_M = 0.75
KEEPER_X_M = -0.68


class RandomTeam:
    """rSoccer's random opponent: Ornstein–Uhlenbeck wheel noise."""

    def __init__(self, seed: int | None = None) -> None:
        self.noise = OrnsteinUhlenbeck(np.random.default_rng(seed))

    def reset(self) -> None:
        self.noise.reset()

    def act(self, state: WorldState, team: Team) -> np.ndarray:
        return self.noise.sample()


class ChaserTeam:
    """A keeper that tracks the ball's y on its goal line and two robots that push the ball
    toward the opponent's goal from behind. Reads the world state in its own frame."""

    def reset(self) -> None:
        pass

    def act(self, state: WorldState, team: Team) -> np.ndarray:
        own = state.in_frame(team)
        bx, by = float(own.ball[0]), float(own.ball[1])
        actions = np.zeros((3, 2))
        keeper_y = max(-0.2, min(0.2, by))
        actions[0] = _go_to(own.robots[0], KEEPER_X_M, keeper_y)
        # aim 8 cm behind the ball on the line from the opponent's goal through the ball
        dx, dy = GOAL_X_M - bx, -by
        norm = math.hypot(dx, dy) or 1.0
        tx, ty = bx - 0.08 * dx / norm, by - 0.08 * dy / norm
        for i in (1, 2):
            robot = own.robots[i]
            behind = math.hypot(robot[0] - tx, robot[1] - ty) < 0.04
            actions[i] = _go_to(robot, bx + 0.1 * dx / norm if behind else tx, by if behind else ty)
        # the second attacker hangs back while the first is nearer the ball
        d1 = math.hypot(own.robots[1][0] - bx, own.robots[1][1] - by)
        d2 = math.hypot(own.robots[2][0] - bx, own.robots[2][1] - by)
        support = 2 if d1 < d2 else 1
        actions[support] = _go_to(own.robots[support], min(bx - 0.3, 0.2), by * 0.5)
        return actions


def _go_to(robot: np.ndarray, x: float, y: float) -> np.ndarray:
    """Wheel actions driving a robot (x, y, theta, ...) toward a point, forwards or backwards."""
    dx, dy = x - float(robot[0]), y - float(robot[1])
    dist = math.hypot(dx, dy)
    if dist < 0.01:
        return np.zeros(2)
    err = math.atan2(dy, dx) - float(robot[2])
    err = (err + math.pi) % (2 * math.pi) - math.pi
    direction = 1.0
    if abs(err) > math.pi / 2:  # a differential drive is symmetric: back up instead of turning
        direction = -1.0
        err = (err + 2 * math.pi) % (2 * math.pi) - math.pi
    forward = direction * min(1.0, 4.0 * dist) * math.cos(err)
    turn = max(-1.0, min(1.0, 2.0 * err))
    return np.clip([forward - turn, forward + turn], -1.0, 1.0)
