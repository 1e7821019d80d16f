"""`ScriptedTeam`: a rule-based team of goalkeeper (robot 0), defender and attacker.

Robots 1 and 2 share the defender and attacker roles: the one better placed to push the ball
toward the opponent goal attacks, with some hysteresis so the roles do not flicker. At the
other team's kickoff both of them first wall off the centre (`kickoff.KickoffWall`). Every
command goes through a per-robot `StuckGuard`, which backs a robot off a wall or another robot
when it has been pushing without moving.
"""

from __future__ import annotations

import math

import numpy as np

from agents.base import BaseTeam, TeamObservation
from agents.scripted import roles
from agents.scripted.control import StuckGuard
from agents.scripted.geometry import HALF_LENGTH_M
from agents.scripted.kickoff import KickoffWall

SWITCH_MARGIN_M = 0.12  # how much better placed the defender must be to take over the attack


class ScriptedTeam(BaseTeam):
    """Competent rule-based play from the privileged world state (deterministic)."""

    name = "scripted"
    privileged = True

    def __init__(self, switch_margin_m: float = SWITCH_MARGIN_M) -> None:
        self.switch_margin_m = float(switch_margin_m)
        self._guards = [StuckGuard() for _ in range(3)]
        self.kickoff_wall = KickoffWall()
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """Start a match (no randomness: `seed` is unused)."""
        self.attacker = 2
        self.aim_y = 0.0
        self._last_step = -1
        self.kickoff_wall.reset()
        for guard in self._guards:
            guard.reset()

    def act(self, observation: TeamObservation) -> np.ndarray:
        state = observation.state
        if state is None:
            raise ValueError("ScriptedTeam is privileged: it needs TeamObservation.state")
        if observation.step <= self._last_step:  # a new match without a reset
            self.reset()
        self._last_step = observation.step
        robots = state.robots.tolist()
        ball = state.ball.tolist()
        commands = self.plan(robots, ball)
        rows = zip(self._guards, robots[:3], commands, strict=True)
        out = np.array(
            [
                guard.filter(robot, cmd, enabled=self._may_back_off(i, robot, ball))
                for i, (guard, robot, cmd) in enumerate(rows)
            ],
            dtype=np.float32,
        )
        return np.clip(np.nan_to_num(out), -1.0, 1.0)

    def plan(self, robots: list[list[float]], ball: list[float]):
        """The three robots' wheel commands, before the stuck guards."""
        own, opponents = robots[:3], robots[3:]
        self.aim_y = roles.choose_aim(ball, opponents, self.aim_y)
        self._assign_roles(own, ball)
        att, dfd = self.attacker, 3 - self.attacker
        commands = [(0.0, 0.0)] * 3
        commands[0] = roles.goalkeeper(own[0], ball)
        self.kickoff_wall.update(robots, ball)
        if self.kickoff_wall.active:  # the other team's kickoff: both field players wall it off
            commands[1] = self.kickoff_wall.plan(1, own[1])
            commands[2] = self.kickoff_wall.plan(2, own[2])
            return commands
        commands[att] = roles.attacker(own[att], ball, self.aim_y)
        commands[dfd] = roles.defender(own[dfd], ball, self._defender_intercepts(own, ball))
        return commands

    @staticmethod
    def _may_back_off(index: int, robot: list[float], ball: list[float]) -> bool:
        """Whether a stuck robot may back off: the keeper only while the ball is in the other
        half, field players unless they are at the ball near their own goal (backing off there
        could knock the ball in)."""
        if index == 0:
            return ball[0] > 0.0
        near = math.hypot(ball[0] - robot[0], ball[1] - robot[1]) < 0.15
        return not (near and ball[0] < -0.45)

    def _assign_roles(self, own: list[list[float]], ball: list[float]) -> None:
        tx, ty = HALF_LENGTH_M, self.aim_y
        att, dfd = self.attacker, 3 - self.attacker
        cost_att = roles.line_up_cost(own[att], ball, tx, ty)
        cost_dfd = roles.line_up_cost(own[dfd], ball, tx, ty)
        if cost_dfd + self.switch_margin_m < cost_att:
            self.attacker = dfd

    def _defender_intercepts(self, own: list[list[float]], ball: list[float]) -> bool:
        """The defender goes for the ball in its own half when it is behind the ball and the
        keeper is not already clearing it."""
        dfd = own[3 - self.attacker]
        if ball[0] > 0.0 or roles.in_goal_area(ball, margin=0.0):
            return False
        behind = dfd[0] < ball[0] - 0.03
        near = math.hypot(dfd[0] - ball[0], dfd[1] - ball[1]) < 0.4
        return behind and near
