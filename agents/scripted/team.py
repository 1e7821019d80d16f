"""`ScriptedTeam`: a rule-based team of goalkeeper (robot 0), defender and attacker.

Robots 1 and 2 share the defender and attacker roles: the one better placed to push the ball
toward the opponent goal attacks, with some hysteresis so the roles do not flicker. At the
other team's kickoff both of them first wall off the centre (`kickoff.KickoffWall`). Every
command goes through a per-robot `StuckGuard`, which backs a robot off a wall or another robot
when it has been pushing without moving.

For lockstep matches (`reset_batch`, `act_batch`: how `agents.play.play_matches`, and so the
league, calls every team) a batch of at least `BATCH_MIN_ROWS` matches is played at once in
numpy by `batch.ScriptedBatch`, which keeps each match's memory as arrays; a smaller batch is
played by one plain-float copy per match, which numpy's cost per call makes faster there (a
numpy batch of one costs 15 times `act`; bench/scripted_batch.py). `act` stays the plain-float
code. tests/agents/test_scripted_batch.py checks that every path gives the same actions, bit
for bit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from agents.base import BaseTeam, TeamObservation
from agents.scripted import roles
from agents.scripted.batch import ScriptedBatch
from agents.scripted.control import StuckGuard
from agents.scripted.geometry import HALF_LENGTH_M
from agents.scripted.kickoff import KickoffWall
from agents.scripted.roles import SWITCH_MARGIN_M
from arena.observe import ACTION_SHAPE

__all__ = ["BATCH_MIN_ROWS", "SWITCH_MARGIN_M", "ScriptedTeam"]

BATCH_MIN_ROWS = 26  # where numpy overtakes the plain-float rows (bench/scripted_batch.py)


class ScriptedTeam(BaseTeam):
    """Competent rule-based play from the privileged world state (deterministic)."""

    name = "scripted"
    privileged = True
    batch_min_rows = BATCH_MIN_ROWS  # per team, so that tests and benches can pick a path

    def __init__(self, switch_margin_m: float = SWITCH_MARGIN_M) -> None:
        self.switch_margin_m = float(switch_margin_m)
        self._guards = [StuckGuard() for _ in range(3)]
        self.kickoff_wall = KickoffWall()
        # the lockstep matches of the last reset_batch: arrays, or a few plain-float copies
        self.batch: ScriptedBatch | None = None
        self._rows: list[ScriptedTeam] | None = None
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
        return np.array(self.wheels(observation), dtype=np.float32)

    def wheels(self, observation: TeamObservation) -> list[tuple[float, float]]:
        """The three robots' [left, right] wheels, in [-1, 1] (NaN as 0), as floats."""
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
        out = []
        for i, (guard, robot, cmd) in enumerate(rows):
            left, right = guard.filter(robot, cmd, enabled=self._may_back_off(i, robot, ball))
            out.append((_bounded(left), _bounded(right)))
        return out

    def reset_batch(self, seeds: Sequence[int | None]) -> None:
        """Start len(seeds) lockstep matches (no randomness: the seeds are unused)."""
        n = len(seeds)
        if n >= self.batch_min_rows:
            self.batch, self._rows = ScriptedBatch(n, switch_margin_m=self.switch_margin_m), None
        else:
            self.batch, self._rows = None, [ScriptedTeam(self.switch_margin_m) for _ in range(n)]

    def reset_rows(self, rows: Sequence[int]) -> None:
        """Start new matches in these rows of the last `reset_batch` (a row also starts afresh
        by itself when its step is not after its last one)."""
        if self.batch is not None:
            self.batch.reset(np.asarray(rows, dtype=np.int64))
        elif self._rows is not None:
            for i in rows:
                self._rows[i].reset()
        else:
            raise RuntimeError("reset_rows before reset_batch")

    def act_batch(self, observations: Sequence[TeamObservation]) -> np.ndarray:
        """(n, 3, 2) float32 actions, `act`'s for each match of the last `reset_batch`. A row
        whose step is not after its last one starts a new match, as in `act`."""
        n, rows = len(observations), self._rows
        held = len(self.batch) if self.batch is not None else len(rows) if rows is not None else -1
        if held != n:
            raise RuntimeError(
                f"act_batch got {n} observations: call reset_batch with one seed per match first"
            )
        if n == 0:
            return np.zeros((0, *ACTION_SHAPE), dtype=np.float32)
        if rows is not None:  # a few rows: the plain-float code, one match after another
            wheels = [row.wheels(o) for row, o in zip(rows, observations, strict=True)]
            return np.array(wheels, dtype=np.float32)
        states = [o.state for o in observations]
        if any(state is None for state in states):
            raise ValueError("ScriptedTeam is privileged: it needs TeamObservation.state")
        robots = np.stack([state.robots for state in states])
        ball = np.stack([state.ball for state in states])
        step = np.array([o.step for o in observations], dtype=np.int64)
        return self.batch.act(robots, ball, step)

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


def _bounded(value: float) -> float:
    """`value` in [-1, 1], NaN as 0: np.clip(np.nan_to_num(float32)), as the team's actions
    always were, without numpy's cost per call (clamping before the float32 rounding gives
    the same floats, since that rounding is monotonic and keeps 1.0)."""
    if value != value:
        return 0.0
    return -1.0 if value < -1.0 else 1.0 if value > 1.0 else value
