"""rSoccer's VSSMA shaping reward, per robot, with its terms (reference spec §5).

For training only. A goal step gives ±10 to every robot of the team and nothing else; other
steps give the sum of the reward terms: 0.8·ball_grad (shared by the team) + 0.2·move (per
robot) + 2e-4·energy (per robot). Each term is a small object satisfying `RewardTerm`, so a
trainer can add its own (e.g. a subtask reward) through `compute_rewards(terms=...)` without
editing the arena.

The envs evaluate the terms through `RewardFunction`, in plain Python floats and for both
teams in one pass: for a handful of robots numpy's per-call overhead is most of the cost of an
array operation, so the built-in terms also offer `floats` (one team) and `floats_all` (all six
robots), the same values as lists. `compute_rewards` is `RewardFunction` with the results as
arrays, so the two give the same numbers bit for bit.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from arena.jit import jit
from arena.state import ROBOTS_PER_TEAM, TEAMS, Side, WorldState

GOAL_REWARD = 10.0

# rSoccer's ball potential: distances in cm to points 0.10 m behind each goal line
POTENTIAL_X_M = 0.75 + 0.10


@runtime_checkable
class RewardTerm(Protocol):
    """One weighted reward term, evaluated for the three robots of a team.

    A term may also define `floats(prev, state, team, wheel_mps) -> list[float]`, the same
    three values as Python floats, and `floats_all(prev, state, wheel_mps) -> list[float]`,
    the six robots' values (blue's, then yellow's; `wheel_mps` (6, 2) in world robot order);
    `RewardFunction` then calls those instead (the built-in terms do: for a handful of robots
    Python floats are several times cheaper than numpy arrays, and one pass over both teams
    reads the state once).
    """

    @property
    def name(self) -> str:
        """Short name; the info key is "reward_<name>"."""
        ...

    def __call__(
        self, prev: WorldState | None, state: WorldState, team: Side, wheel_mps: np.ndarray
    ) -> np.ndarray:
        """The already-weighted (3,) contribution per robot of `team`.

        Args:
            prev: State before the step, or None on the first step after a reset.
            state: State after the step.
            team: Whose reward.
            wheel_mps: (3, 2) world-order wheel rim speeds commanded to the team's robots,
                after the deadzone.
        """
        ...


@jit
def ball_potential(ball_x_m: float, ball_y_m: float) -> float:
    """rSoccer's ball potential φ in a frame where the team attacks +x.

    φ is 0 at the attacked goal line centre, -0.5 at the field centre and -1 at the own goal
    line centre.

    Args:
        ball_x_m: Ball x in the team's frame (m).
        ball_y_m: Ball y (m).

    Returns:
        The potential, a float.
    """
    dx_a = (POTENTIAL_X_M - ball_x_m) * 100.0
    dx_d = (POTENTIAL_X_M + ball_x_m) * 100.0
    dy = ball_y_m * 100.0
    dy2 = 2.0 * (dy * dy)  # a product, not `**`: numpy computes the very same floats
    return ((-math.sqrt(dx_a * dx_a + dy2) + math.sqrt(dx_d * dx_d + dy2)) / 150.0 - 1.0) / 2.0


def team_ball_potential(state: WorldState, team: Side) -> float:
    """The ball potential φ of `state` seen from `team`'s frame (see `ball_potential`)."""
    bx, by = state.ball[:2].tolist()
    return ball_potential(state.attack_sign(team) * bx, by)


@dataclasses.dataclass(frozen=True, slots=True)
class BallGradient:
    """Change of the ball potential toward the attacked goal, shared by the team."""

    weight: float = 0.8
    dt_s: float = 0.025
    name: str = "ball_grad"

    def __call__(
        self, prev: WorldState | None, state: WorldState, team: Side, wheel_mps: np.ndarray
    ) -> np.ndarray:
        return np.array(self.floats(prev, state, team, wheel_mps))

    def floats(
        self, prev: WorldState | None, state: WorldState, team: Side, wheel_mps: np.ndarray
    ) -> list[float]:
        """The three robots' values as Python floats (see `RewardTerm`)."""
        if prev is None:  # no previous potential right after a reset
            return [0.0] * ROBOTS_PER_TEAM
        value = self._value(state.attack_sign(team), state.ball.tolist(), prev.ball.tolist())
        return [value] * ROBOTS_PER_TEAM

    def floats_all(
        self, prev: WorldState | None, state: WorldState, wheel_mps: np.ndarray
    ) -> list[float]:
        """All six robots' values, blue's then yellow's (see `RewardTerm`)."""
        if prev is None:
            return [0.0] * (2 * ROBOTS_PER_TEAM)
        ball, prev_ball = state.ball.tolist(), prev.ball.tolist()
        blue, yellow = (self._value(state.attack_sign(t), ball, prev_ball) for t in TEAMS)
        return [blue] * ROBOTS_PER_TEAM + [yellow] * ROBOTS_PER_TEAM

    def _value(self, sign: float, ball: list[float], prev_ball: list[float]) -> float:
        """The weighted gradient of the team whose attack sign is `sign`."""
        # Both potentials use the current state's attack direction, so that a side swap
        # between prev and state cannot show up as a jump in the potential (phi is
        # `team_ball_potential(state, team)`)
        bx, by, px, py = ball[0], ball[1], prev_ball[0], prev_ball[1]
        phi = ball_potential(sign * bx, by)
        phi_prev = ball_potential(sign * px, py)
        grad = min(max((phi - phi_prev) * 3.0 / self.dt_s, -5.0), 5.0)
        return self.weight * grad


@dataclasses.dataclass(frozen=True, slots=True)
class Move:
    """Each robot's velocity toward the ball (frame-invariant: a dot product)."""

    weight: float = 0.2
    name: str = "move"

    def __call__(
        self, prev: WorldState | None, state: WorldState, team: Side, wheel_mps: np.ndarray
    ) -> np.ndarray:
        return np.array(self.floats(prev, state, team, wheel_mps))

    def floats(
        self, prev: WorldState | None, state: WorldState, team: Side, wheel_mps: np.ndarray
    ) -> list[float]:
        """The three robots' values as Python floats (see `RewardTerm`)."""
        return self._values(state.ball.tolist(), state.team_robots(team).tolist())

    def floats_all(
        self, prev: WorldState | None, state: WorldState, wheel_mps: np.ndarray
    ) -> list[float]:
        """All six robots' values, blue's then yellow's (see `RewardTerm`)."""
        return self._values(state.ball.tolist(), state.robots.tolist())

    def _values(self, ball: list[float], robots: list[list[float]]) -> list[float]:
        # Plain float arithmetic over the rows: about 2 µs for three, where the same in numpy
        # ufuncs on (3,) arrays costs about 6 µs in call overhead.
        bx, by = ball[0], ball[1]
        out = []
        for x, y, _, vx, vy, _ in robots:
            dx, dy = bx - x, by - y
            dist = math.sqrt(dx * dx + dy * dy)  # not hypot: the same floats as numpy's
            # a robot exactly on the ball centre has no direction to it: count 0, not NaN
            move = (dx * vx + dy * vy) / dist / 0.4 if dist > 0.0 else 0.0
            out.append(self.weight * min(max(move, -5.0), 5.0))
        return out


@dataclasses.dataclass(frozen=True, slots=True)
class Energy:
    """Penalty on the commanded wheel speeds, -(|ω_left| + |ω_right|) in rad/s."""

    weight: float = 2e-4
    wheel_radius_m: float = 0.026
    name: str = "energy"

    def __call__(
        self, prev: WorldState | None, state: WorldState, team: Side, wheel_mps: np.ndarray
    ) -> np.ndarray:
        return np.array(self.floats(prev, state, team, wheel_mps))

    def floats(
        self, prev: WorldState | None, state: WorldState, team: Side, wheel_mps: np.ndarray
    ) -> list[float]:
        """The three robots' values as Python floats (see `RewardTerm`)."""
        return self._values(wheel_mps)

    def floats_all(
        self, prev: WorldState | None, state: WorldState, wheel_mps: np.ndarray
    ) -> list[float]:
        """All six robots' values, blue's then yellow's (see `RewardTerm`)."""
        return self._values(wheel_mps)

    def _values(self, wheel_mps: np.ndarray) -> list[float]:
        scale = -self.weight / self.wheel_radius_m
        wheels = np.asarray(wheel_mps, dtype=np.float64).tolist()
        return [(abs(left) + abs(right)) * scale for left, right in wheels]


DEFAULT_TERMS: tuple[RewardTerm, ...] = (BallGradient(), Move(), Energy())


TermFloats = Callable[[WorldState | None, WorldState, Side, np.ndarray], list[float]]
AllFloats = Callable[[WorldState | None, WorldState, np.ndarray], list[float]]


class RewardFunction:
    """The per-robot rewards of one step and their terms, in Python floats: of one team
    (`__call__`) or of all six robots (`all_robots`).

    Built once per env from its terms. `keys` are the info keys, "reward_goal" then
    "reward_<term.name>" per term, built once here rather than every step.
    """

    def __init__(self, terms: Sequence[RewardTerm] = DEFAULT_TERMS) -> None:
        self.terms = tuple(terms)
        self.keys = ("reward_goal", *(f"reward_{term.name}" for term in self.terms))
        self._floats = [_floats_of(term) for term in self.terms]
        self._floats_all = [
            _floats_all_of(term, floats)
            for term, floats in zip(self.terms, self._floats, strict=True)
        ]
        # built-in terms only (any weights, any order): one compiled pass for all of them
        self._fused = _fused_spec(self.terms)

    def __call__(
        self,
        prev: WorldState | None,
        state: WorldState,
        team: Side,
        wheel_mps: np.ndarray,
        *,
        goal: Side | None = None,
    ) -> tuple[list[float], list[list[float]]]:
        """(reward, columns): the three robots' rewards, and per key of `keys` the three
        robots' values, whose sum is the reward (arguments as `compute_rewards`)."""
        if goal is not None:  # the ±10 and nothing else
            reward = [GOAL_REWARD if goal == team else -GOAL_REWARD] * ROBOTS_PER_TEAM
            return reward, [reward, *([0.0] * ROBOTS_PER_TEAM for _ in self.terms)]
        if self._fused is not None:
            signs = _SIGN_ROWS[state.attack_sign(team) < 0]
            return self._run_fused(prev, state, state.team_robots(team), wheel_mps, signs)
        columns = [[0.0] * ROBOTS_PER_TEAM]
        # summed robot by robot in term order, as numpy's `reward += value` does: same floats
        r0 = r1 = r2 = 0.0
        for floats in self._floats:
            column = floats(prev, state, team, wheel_mps)
            v0, v1, v2 = column
            r0, r1, r2 = r0 + v0, r1 + v1, r2 + v2
            columns.append(column)
        return [r0, r1, r2], columns

    def all_robots(
        self,
        prev: WorldState | None,
        state: WorldState,
        wheel_mps: np.ndarray,
        *,
        goal: Side | None = None,
    ) -> tuple[list[float], list[list[float]]]:
        """`__call__` for both teams at once: six rewards and six values per key, blue's then
        yellow's, from the (6, 2) wheel speeds of all robots (world order). The same floats
        as two `__call__`s."""
        if goal is not None:
            blue = GOAL_REWARD if goal == "blue" else -GOAL_REWARD
            reward = [blue] * ROBOTS_PER_TEAM + [-blue] * ROBOTS_PER_TEAM
            return reward, [reward, *([0.0] * len(reward) for _ in self.terms)]
        if self._fused is not None:
            signs = _SIGN_ROWS[2 + bool(state.swapped)]
            return self._run_fused(prev, state, state.robots, wheel_mps, signs)
        reward = [0.0] * (2 * ROBOTS_PER_TEAM)
        columns = [[0.0] * (2 * ROBOTS_PER_TEAM)]
        for floats_all in self._floats_all:
            column = floats_all(prev, state, wheel_mps)
            # term by term, robot by robot: the additions of `__call__`, in its order
            reward = [r + v for r, v in zip(reward, column, strict=True)]
            columns.append(column)
        return reward, columns

    def _run_fused(
        self,
        prev: WorldState | None,
        state: WorldState,
        robots: np.ndarray,
        wheel_mps: np.ndarray,
        signs: np.ndarray,
    ) -> tuple[list[float], list[list[float]]]:
        kinds, weights, params = self._fused
        out = np.empty((len(kinds) + 2, len(robots)))  # the reward, the goal column, the terms
        has_prev = prev is not None
        fused_terms(
            kinds, weights, params, state.ball, prev.ball if has_prev else state.ball,
            has_prev, robots, np.asarray(wheel_mps, dtype=np.float64), signs, out,
        )  # fmt: skip
        rows = out.tolist()
        return rows[0], rows[1:]


# each robot row's attack sign (`WorldState.attack_sign`): [0] and [1] a team attacking +x or
# -x, [2] and [3] all six robots, blue attacking +x (unswapped) or -x (swapped)
_SIGN_ROWS = [
    np.full(ROBOTS_PER_TEAM, 1.0),
    np.full(ROBOTS_PER_TEAM, -1.0),
    np.repeat([1.0, -1.0], ROBOTS_PER_TEAM),
    np.repeat([-1.0, 1.0], ROBOTS_PER_TEAM),
]
BALL_GRADIENT, MOVE, ENERGY = 0, 1, 2


def _fused_spec(terms: tuple[RewardTerm, ...]) -> tuple[np.ndarray, ...] | None:
    """(kinds, weights, params) for `fused_terms` when every term is a built-in one (their
    exact types: a subclass may compute something else), else None."""
    kinds, weights, params = [], [], []
    for term in terms:
        if type(term) is BallGradient:
            kinds.append(BALL_GRADIENT)
            params.append(term.dt_s)
        elif type(term) is Move:
            kinds.append(MOVE)
            params.append(0.0)
        elif type(term) is Energy:
            kinds.append(ENERGY)
            params.append(term.wheel_radius_m)
        else:
            return None
        weights.append(term.weight)
    return (
        np.array(kinds, dtype=np.int64),
        np.array(weights, dtype=np.float64),
        np.array(params, dtype=np.float64),
    )


@jit
def fused_terms(kinds, weights, params, ball, prev_ball, has_prev, robots, wheels, signs, out):
    """The built-in terms for each robot row: out[0] the reward, out[1] the goal column (0),
    out[2 + t] term t's values; the floats of the terms' `floats`, added up robot by robot in
    term order as `RewardFunction` does (Python's min and max written out)."""
    n = len(robots)
    for r in range(n):
        out[0, r] = 0.0
        out[1, r] = 0.0
    bx, by = ball[0], ball[1]
    for t in range(len(kinds)):
        kind, weight, param = kinds[t], weights[t], params[t]
        for r in range(n):
            if kind == BALL_GRADIENT:
                value = 0.0
                if has_prev:
                    sign = signs[r]
                    phi = ball_potential(sign * bx, by)
                    phi_prev = ball_potential(sign * prev_ball[0], prev_ball[1])
                    grad = (phi - phi_prev) * 3.0 / param
                    grad = -5.0 if grad < -5.0 else grad  # max(grad, -5.0)
                    grad = 5.0 if grad > 5.0 else grad  # min(..., 5.0)
                    value = weight * grad
            elif kind == MOVE:
                dx, dy = bx - robots[r, 0], by - robots[r, 1]
                dist = math.sqrt(dx * dx + dy * dy)
                move = (dx * robots[r, 3] + dy * robots[r, 4]) / dist / 0.4 if dist > 0.0 else 0.0
                move = -5.0 if move < -5.0 else move
                value = weight * (5.0 if move > 5.0 else move)
            else:  # ENERGY
                value = (abs(wheels[r, 0]) + abs(wheels[r, 1])) * (-weight / param)
            out[2 + t, r] = value
            out[0, r] += value


def _floats_of(term: RewardTerm) -> TermFloats:
    """The term's `floats` where it has one, else its array result checked and converted."""
    floats = getattr(term, "floats", None)
    if callable(floats):
        return floats

    def call(
        prev: WorldState | None, state: WorldState, team: Side, wheel_mps: np.ndarray
    ) -> list[float]:
        value = np.asarray(term(prev, state, team, wheel_mps), dtype=np.float64)
        if value.shape != (ROBOTS_PER_TEAM,):
            raise ValueError(
                f"reward term {term.name!r} returned shape {value.shape}, "
                f"expected ({ROBOTS_PER_TEAM},)"
            )
        return value.tolist()

    return call


def _floats_all_of(term: RewardTerm, floats: TermFloats) -> AllFloats:
    """The term's `floats_all` where it has one, else its `floats` (or call) team by team."""
    floats_all = getattr(term, "floats_all", None)
    if callable(floats_all):
        return floats_all

    def call(prev: WorldState | None, state: WorldState, wheel_mps: np.ndarray) -> list[float]:
        n = ROBOTS_PER_TEAM
        blue = floats(prev, state, "blue", wheel_mps[:n])
        return [*blue, *floats(prev, state, "yellow", wheel_mps[n:])]

    return call


def compute_rewards(
    prev: WorldState | None,
    state: WorldState,
    team: Side,
    wheel_mps: np.ndarray,
    *,
    terms: tuple[RewardTerm, ...] | list[RewardTerm] = DEFAULT_TERMS,
    goal: Side | None = None,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Per-robot reward of one team for one step, and its breakdown by term.

    Args:
        prev: State before the step, or None on the first step after a reset.
        state: State after the step.
        team: Whose reward.
        wheel_mps: (3, 2) world-order wheel rim speeds commanded to the team's robots, after
            the deadzone.
        terms: The shaping terms to sum.
        goal: The team that scored on this step, if any.

    Returns:
        (reward, info): reward is (3,) float64; info maps "reward_goal" and
        "reward_<term.name>" to (3,) arrays whose sum is the reward. On a goal step only the
        ±10 is given and the term entries are zeros.
    """
    function = RewardFunction(terms)
    reward, columns = function(prev, state, team, wheel_mps, goal=goal)
    info = {key: np.array(column) for key, column in zip(function.keys, columns, strict=True)}
    return np.array(reward), info
