"""`ScriptedTeam`: a rule-based team of goalkeeper (robot 0), defender and attacker.

Robots 1 and 2 share the defender and attacker roles: the one better placed to push the ball
toward the opponent goal attacks, with some hysteresis so the roles do not flicker. At the
other team's kickoff both of them first wall off the centre (`kickoff`). Every command goes
through a per-robot stuck guard (`control.guard_filter`), which backs a robot off a wall or
another robot when it has been pushing without moving.

The team's memory (roles, aim, the kickoff wall, the guards) lives in arrays, one row per
match (`Memory`), and one compiled call, `play`, plays a step of every row: `act` is a batch
of one, and lockstep matches (`reset_batch`, `act_batch`: how `agents.play.play_matches`, and
so the league, calls every team) are rows of one batch. tests/agents/test_scripted_batch.py
holds both to the decisions recorded from the plain-float implementation, bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from agents.base import BaseTeam, TeamObservation
from agents.scripted import control, kickoff, roles
from agents.scripted.control import (
    GUARD_ESCAPE_STEPS,
    GUARD_MIN_MOVE_M,
    GUARD_MIN_SHARE,
    GUARD_WINDOW,
    bounded,
    guard_filter,
)
from agents.scripted.geometry import HALF_LENGTH_M, hypot
from agents.scripted.roles import SWITCH_MARGIN_M
from arena.jit import jit
from arena.observe import ACTION_SHAPE

__all__ = ["SWITCH_MARGIN_M", "Memory", "ScriptedTeam"]

# a row of `Memory.counters`
ATTACKER, LAST_STEP, WALL_STEPS, WALL_WHISTLE, WALL_PLACED = range(5)
# `play`'s tuning: the role switch margin, how long the kickoff wall may stand, and where the
# push along a side wall stops
MARGIN, WALL_WINDOW, WALL_PUSH_X = range(3)


class Memory:
    """The memory of `n` scripted teams (row i plays match i), as arrays for `play`."""

    def __init__(self, n: int) -> None:
        if n < 0:
            raise ValueError(f"a batch cannot have {n} rows")
        self.counters = np.zeros((n, 5), dtype=np.int64)
        self.aim_y = np.zeros(n)
        self.guard_counts = np.zeros((n, 3, 3), dtype=np.int64)  # control's COUNT, HEAD, ...
        self.guard_poses = np.zeros((n, 3, GUARD_WINDOW, 3))
        self.guard_efforts = np.zeros((n, 3, GUARD_WINDOW))
        self.escape = np.zeros((n, 3, 2))
        self.reset()

    def __len__(self) -> int:
        return len(self.aim_y)

    def reset(self, rows: np.ndarray | slice | Sequence[int] | None = None) -> None:
        """Start new matches in `rows` (indices or a mask; all rows when None)."""
        rows = slice(None) if rows is None else rows
        self.counters[rows] = [2, -1, -1, 0, 0]  # robot 2 attacks; no step seen; no wall
        self.aim_y[rows] = 0.0
        self.guard_counts[rows] = 0

    @property
    def attacker(self) -> np.ndarray:
        """(n,) which of robots 1 and 2 attacks."""
        return self.counters[:, ATTACKER]

    @property
    def wall_active(self) -> np.ndarray:
        """(n,) whether the kickoff wall stands."""
        return self.counters[:, WALL_STEPS] >= 0

    @property
    def escaping(self) -> np.ndarray:
        """(n, 3) whether each robot's stuck guard is backing it off."""
        return self.guard_counts[:, :, control.ESCAPE_LEFT] > 0


class ScriptedTeam(BaseTeam):
    """Competent rule-based play from the privileged world state (deterministic).

    `wall_window_steps` (how long the kickoff wall may stand, 0 for the whistle only) and
    `wall_push_max_x_m` (up to where a ball on a side wall is pushed along it) are there to
    measure what the kickoff wall and the wall push are worth.
    """

    name = "scripted"
    privileged = True

    def __init__(
        self,
        switch_margin_m: float = SWITCH_MARGIN_M,
        *,
        wall_window_steps: int = kickoff.WINDOW_STEPS,
        wall_push_max_x_m: float = roles.WALL_PUSH_MAX_X_M,
    ) -> None:
        self.tuning = _tuning(switch_margin_m, wall_window_steps, wall_push_max_x_m)
        self.switch_margin_m = float(self.tuning[MARGIN])
        self.memory = Memory(1)  # act's
        self.batch: Memory | None = None  # the lockstep matches of the last reset_batch
        # act's inputs and output, always these arrays: `play` is compiled for one set of
        # argument types (a read-only or strided array would be another, compiled on first use)
        self._robots = np.zeros((1, 6, 6))
        self._ball = np.zeros((1, 4))
        self._step = np.zeros(1, dtype=np.int64)
        self._out = np.zeros((1, *ACTION_SHAPE), dtype=np.float32)
        _compile_once()

    def reset(self, seed: int | None = None) -> None:
        """Start a match (no randomness: `seed` is unused)."""
        self.memory.reset()

    def act(self, observation: TeamObservation) -> np.ndarray:
        state = observation.state
        if state is None:
            raise ValueError("ScriptedTeam is privileged: it needs TeamObservation.state")
        self._robots[0] = state.robots
        self._ball[0] = state.ball
        self._step[0] = observation.step
        play(self._robots, self._ball, self._step, self.tuning, *_arrays(self.memory), self._out)
        return self._out[0].copy()

    def reset_batch(self, seeds: Sequence[int | None]) -> None:
        """Start len(seeds) lockstep matches (no randomness: the seeds are unused)."""
        self.batch = Memory(len(seeds))

    def reset_rows(self, rows: Sequence[int]) -> None:
        """Start new matches in these rows of the last `reset_batch` (a row also starts afresh
        by itself when its step is not after its last one)."""
        if self.batch is None:
            raise RuntimeError("reset_rows before reset_batch")
        self.batch.reset(np.asarray(rows, dtype=np.int64))

    def act_batch(self, observations: Sequence[TeamObservation]) -> np.ndarray:
        """(n, 3, 2) float32 actions, `act`'s for each match of the last `reset_batch`. A row
        whose step is not after its last one starts a new match, as in `act`."""
        n = len(observations)
        if self.batch is None or len(self.batch) != n:
            raise RuntimeError(
                f"act_batch got {n} observations: call reset_batch with one seed per match first"
            )
        out = np.empty((n, *ACTION_SHAPE), dtype=np.float32)
        if n == 0:
            return out
        states = [o.state for o in observations]
        if any(state is None for state in states):
            raise ValueError("ScriptedTeam is privileged: it needs TeamObservation.state")
        robots = np.empty((n, 6, 6))  # fresh writable arrays: `play`'s one set of types
        ball = np.empty((n, 4))
        for i, state in enumerate(states):
            robots[i], ball[i] = state.robots, state.ball
        steps = np.fromiter((o.step for o in observations), np.int64, n)
        play(robots, ball, steps, self.tuning, *_arrays(self.batch), out)
        return out


MAX_WALL_WINDOW_STEPS = 100_000  # far past a match's 2000 steps


def _tuning(switch_margin_m: object, wall_window_steps: object, wall_push_max_x_m: object):
    """`play`'s tuning array from the team's parameters (a scripted bundle's `params`: anything
    TOML holds), or a ValueError naming the one at fault."""
    margin, push = float(switch_margin_m), float(wall_push_max_x_m)  # type: ignore[arg-type]
    if not (math.isfinite(margin) and math.isfinite(push)):
        raise ValueError("switch_margin_m and wall_push_max_x_m must be finite numbers")
    window = wall_window_steps
    if isinstance(window, bool) or not isinstance(window, int):
        raise ValueError(f"wall_window_steps must be a whole number of steps, got {window!r}")
    if not 0 <= window <= MAX_WALL_WINDOW_STEPS:
        raise ValueError(
            f"wall_window_steps must be from 0 to {MAX_WALL_WINDOW_STEPS}, got {window}"
        )
    return np.array([margin, window, push])


def _compile_once() -> None:
    """Compile `play` (or load it from numba's cache) on a batch of no rows, once per process:
    when a team is built, not in its first timed `act`, which the compiler would make miss
    the league's step budget (a cache load takes a few tenths of a second, a compile
    seconds)."""
    global _COMPILED
    if not _COMPILED:
        memory = Memory(0)
        robots, ball = np.zeros((0, 6, 6)), np.zeros((0, 4))
        out = np.zeros((0, *ACTION_SHAPE), dtype=np.float32)
        play(robots, ball, np.zeros(0, dtype=np.int64), np.zeros(3), *_arrays(memory), out)
        _COMPILED = True


_COMPILED = False


def _arrays(memory: Memory) -> tuple[np.ndarray, ...]:
    return (
        memory.counters,
        memory.aim_y,
        memory.guard_counts,
        memory.guard_poses,
        memory.guard_efforts,
        memory.escape,
    )


@jit
def play(robots, ball, steps, tuning, counters, aim_y, guard_counts, poses, efforts, escape, out):
    """One step of every row: (n, 3, 2) float32 wheels into `out` from the (n, 6, 6) robots
    and (n, 4) balls in each team's frame (own robots first) and the (n,) steps, updating
    the memory. A row whose step is not after its last one starts a new match."""
    for i in range(len(steps)):
        row = counters[i]
        if steps[i] <= row[LAST_STEP]:  # a new match without a reset
            row[ATTACKER], row[WALL_STEPS], row[WALL_WHISTLE], row[WALL_PLACED] = 2, -1, 0, 0
            aim_y[i] = 0.0
            guard_counts[i] = 0
        row[LAST_STEP] = steps[i]
        own, b = robots[i], ball[i]
        commands = _plan(own, b, row, aim_y, i, tuning)
        for r in range(3):
            robot = own[r]
            if r == 0:  # the keeper backs off only while the ball is in the other half
                enabled = b[0] > 0.0
            else:  # field players unless at the ball near their own goal (it could go in)
                near = hypot(b[0] - robot[0], b[1] - robot[1]) < 0.15
                enabled = not (near and b[0] < -0.45)
            left, right = guard_filter(
                robot,
                commands[2 * r],
                commands[2 * r + 1],
                enabled,
                poses[i, r],
                efforts[i, r],
                guard_counts[i, r],
                escape[i, r],
                GUARD_ESCAPE_STEPS,
                GUARD_MIN_MOVE_M,
                GUARD_MIN_SHARE,
            )
            out[i, r, 0] = bounded(left)
            out[i, r, 1] = bounded(right)


@jit
def _plan(robots, ball, row, aim_y, i, tuning):
    """The three robots' wheel commands before the stuck guards, flat (l0, r0, l1, ...)."""
    aim = roles.choose_aim(ball, robots, aim_y[i])
    aim_y[i] = aim
    # the roles: the defender takes over the attack when better placed by the margin
    att = row[ATTACKER]
    dfd = 3 - att
    cost_att = roles.line_up_cost(robots[att], ball, HALF_LENGTH_M, aim)
    cost_dfd = roles.line_up_cost(robots[dfd], ball, HALF_LENGTH_M, aim)
    if cost_dfd + tuning[MARGIN] < cost_att:
        att, dfd = dfd, att
        row[ATTACKER] = att
    push_x = tuning[WALL_PUSH_X]
    keeper = roles.goalkeeper(robots[0], ball, push_x)
    steps, whistle, placed = kickoff.wall_update(
        robots,
        ball,
        row[WALL_STEPS],
        row[WALL_WHISTLE],
        row[WALL_PLACED] != 0,
        int(tuning[WALL_WINDOW]),
    )
    row[WALL_STEPS], row[WALL_WHISTLE], row[WALL_PLACED] = steps, whistle, placed
    if steps >= 0:  # the other team's kickoff: both field players wall it off
        one = kickoff.wall_plan(1, robots[1], steps)
        two = kickoff.wall_plan(2, robots[2], steps)
        return keeper[0], keeper[1], one[0], one[1], two[0], two[1]
    attack = roles.attacker(robots[att], ball, aim, push_x)
    defend = roles.defender(robots[dfd], ball, _defender_intercepts(robots[dfd], ball), push_x)
    if att == 1:
        return keeper[0], keeper[1], attack[0], attack[1], defend[0], defend[1]
    return keeper[0], keeper[1], defend[0], defend[1], attack[0], attack[1]


@jit
def _defender_intercepts(robot, ball) -> bool:
    """The defender goes for the ball in its own half when it is behind the ball and the
    keeper is not already clearing it."""
    if ball[0] > 0.0 or roles.in_goal_area(ball[0], ball[1], 0.0):
        return False
    behind = robot[0] < ball[0] - 0.03
    near = hypot(robot[0] - ball[0], robot[1] - ball[1]) < 0.4
    return behind and near
