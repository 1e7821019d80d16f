"""rSoccer's VSSMA shaping reward, per robot, with its terms (reference spec §5).

For training only. A goal step gives ±10 to every robot of the team and nothing else; other
steps give the sum of the reward terms: 0.8·ball_grad (shared by the team) + 0.2·move (per
robot) + 2e-4·energy (per robot). Each term is a small object satisfying `RewardTerm`, so a
trainer can add its own (e.g. a subtask reward) through `compute_rewards(terms=...)` without
editing the arena.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Protocol, runtime_checkable

import numpy as np

from arena.state import ROBOTS_PER_TEAM, Side, WorldState

GOAL_REWARD = 10.0

# rSoccer's ball potential: distances in cm to points 0.10 m behind each goal line
_POTENTIAL_X_M = 0.75 + 0.10


@runtime_checkable
class RewardTerm(Protocol):
    """One weighted reward term, evaluated for the three robots of a team."""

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
    dx_a = (_POTENTIAL_X_M - ball_x_m) * 100.0
    dx_d = (_POTENTIAL_X_M + ball_x_m) * 100.0
    dy2 = 2.0 * (ball_y_m * 100.0) ** 2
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
        if prev is None:  # no previous potential right after a reset
            return np.zeros(ROBOTS_PER_TEAM)
        # Both potentials use the current state's attack direction, so that a side swap
        # between prev and state cannot show up as a jump in the potential.
        px, py = prev.ball[:2].tolist()
        phi = team_ball_potential(state, team)
        phi_prev = ball_potential(state.attack_sign(team) * px, py)
        grad = min(max((phi - phi_prev) * 3.0 / self.dt_s, -5.0), 5.0)
        return np.full(ROBOTS_PER_TEAM, self.weight * grad)


@dataclasses.dataclass(frozen=True, slots=True)
class Move:
    """Each robot's velocity toward the ball (frame-invariant: a dot product)."""

    weight: float = 0.2
    name: str = "move"

    def __call__(
        self, prev: WorldState | None, state: WorldState, team: Side, wheel_mps: np.ndarray
    ) -> np.ndarray:
        # Plain float arithmetic over the three rows: about 2 µs, where the same in numpy
        # ufuncs on (3,) arrays costs about 6 µs in call overhead.
        bx, by = state.ball[:2].tolist()
        out = []
        for x, y, _, vx, vy, _ in state.team_robots(team).tolist():
            dx, dy = bx - x, by - y
            dist = math.hypot(dx, dy)
            # a robot exactly on the ball centre has no direction to it: count 0, not NaN
            move = (dx * vx + dy * vy) / dist / 0.4 if dist > 0.0 else 0.0
            out.append(self.weight * min(max(move, -5.0), 5.0))
        return np.array(out)


@dataclasses.dataclass(frozen=True, slots=True)
class Energy:
    """Penalty on the commanded wheel speeds, -(|ω_left| + |ω_right|) in rad/s."""

    weight: float = 2e-4
    wheel_radius_m: float = 0.026
    name: str = "energy"

    def __call__(
        self, prev: WorldState | None, state: WorldState, team: Side, wheel_mps: np.ndarray
    ) -> np.ndarray:
        w = np.asarray(wheel_mps, dtype=np.float64)
        return (np.abs(w[:, 0]) + np.abs(w[:, 1])) * (-self.weight / self.wheel_radius_m)


DEFAULT_TERMS: tuple[RewardTerm, ...] = (BallGradient(), Move(), Energy())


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
    if goal is not None:
        reward = np.full(ROBOTS_PER_TEAM, GOAL_REWARD if goal == team else -GOAL_REWARD)
        info = {"reward_goal": reward.copy()}
        for term in terms:
            info[f"reward_{term.name}"] = np.zeros(ROBOTS_PER_TEAM)
        return reward, info
    info = {"reward_goal": np.zeros(ROBOTS_PER_TEAM)}
    reward = np.zeros(ROBOTS_PER_TEAM)
    for term in terms:
        value = np.asarray(term(prev, state, team, wheel_mps), dtype=np.float64)
        if value.shape != (ROBOTS_PER_TEAM,):
            raise ValueError(
                f"reward term {term.name!r} returned shape {value.shape}, "
                f"expected ({ROBOTS_PER_TEAM},)"
            )
        info[f"reward_{term.name}"] = value
        reward += value
    return reward, info
