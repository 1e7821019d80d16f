"""P-HRL's coach: ball possession, the offensive and defensive subtasks, and their targets.

Paper section II.B (../shared/reference/phrl-paper.md), all in the team's own frame (it
attacks +x), from the team's (3, 40) observation alone, so the same coach runs in training
and at play time:

- Possession recognizer f_bp(o_i) = 1[||pos_i - pos_b|| < epsilon], epsilon = 0.1 m (the
  arena's `possession_radius_m`).
- Table I: the offensive subtask g^A starts when some robot has the ball and ends when none
  has it or after T_p = 30 steps (then, with the ball still ours, a new g^A starts with a new
  prediction); the defensive subtask g^D starts when no robot has the ball and ends when one
  has it.
- Eq. 1's targets: the ball for a robot with the ball in g^A and for every robot in g^D; the
  centroid pos_z of the zone the predictor expects the ball in T_p steps later for the other
  robots in g^A. The prediction is made when an offensive subtask starts and held for it.
- Eq. 1's reward as intended: the robot's velocity along the unit vector from the robot to
  its target (as printed the vector points from the target to the robot, which would pay
  for running away from it).

Choices the paper leaves open, and ours:
- The subtask g_i the controllers see is (g^A, g^D, f_bp(o_i), target - pos_i): the one-hot
  subtask, whether robot i has the ball, and the offset to its target divided by 0.9 m (the
  observation's position scale). Without the target the controllers could not follow the
  coach's prediction at play time, and coach-only adaptation (RQ2) would change nothing.
- The predictor reads robot 0's observation row: every row holds the ball and all six
  robots, only their order differs.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from arena.config import ArenaConfig
from arena.observe import POS_NORM_M
from arena.state import ROBOTS_PER_TEAM, Side, WorldState
from arena.zones import N_ZONES, zone_centroid

OFFENSE, DEFENSE = 0, 1
SUBTASKS = ("offense", "defense")
EPSILON_M = 0.1  # the paper's f_bp threshold (the spec's possession radius)
T_P = 30  # steps between predictions (and the ball position predicted T_p steps ahead)
COND_DIM = 5  # (is g^A, is g^D, f_bp, target dx, target dy)

# a zone predictor: a team's (40,) observation row -> (36,) probabilities over the zones
Predictor = Callable[[np.ndarray], np.ndarray]


def possession(obs: np.ndarray, epsilon_m: float = EPSILON_M) -> np.ndarray:
    """f_bp for each robot: (..., 3) bool, its distance to the ball below `epsilon_m`.

    Args:
        obs: (..., 3, 40) team observation(s) (row k: ball at [0:2], robot k at [4:6], over
            0.9 m).
        epsilon_m: Threshold (m).
    """
    obs = np.asarray(obs, dtype=np.float64)
    d = (obs[..., 4:6] - obs[..., 0:2]) * POS_NORM_M
    return np.hypot(d[..., 0], d[..., 1]) < epsilon_m


@dataclasses.dataclass(slots=True)
class SubtaskMachine:
    """Table I's initiation and termination conditions for the team's current subtask."""

    t_p: int = T_P
    subtask: int | None = None  # None before the first step
    age: int = 0  # steps the current subtask has run

    def reset(self) -> None:
        self.subtask, self.age = None, 0

    def step(self, possessed: np.ndarray) -> tuple[int, bool]:
        """Advance one step given f_bp of the three robots.

        Returns:
            (subtask, started): the subtask for this step, and whether it started at this
            step (a new offensive subtask needs a new prediction).
        """
        ours = bool(np.any(possessed))
        if self.subtask is None:
            ended = True
        elif self.subtask == OFFENSE:
            ended = not ours or self.age >= self.t_p  # beta(g^A): (1) or (2)
        else:
            ended = ours  # beta(g^D)
        if ended:  # I(g^A) holds iff some robot has the ball, else I(g^D)
            self.subtask, self.age = (OFFENSE if ours else DEFENSE), 0
        self.age += 1
        return self.subtask, ended


@dataclasses.dataclass(frozen=True, slots=True)
class CoachState:
    """What the coach decided at one step (team frame), for the controllers and for replays."""

    subtask: int  # OFFENSE or DEFENSE, the team's subtask (every robot's g_i type)
    started: bool  # a new subtask began at this step
    possessed: np.ndarray  # (3,) bool f_bp per robot
    zone_probs: np.ndarray | None  # (36,) the last prediction, None before the first
    zone: int | None  # argmax of zone_probs: pos_z's zone
    targets: np.ndarray  # (3, 2) metres: each robot's target position pos_g
    cond: np.ndarray  # (3, COND_DIM) float32: the g_i input of each robot's controller

    @property
    def subtasks(self) -> list[str]:
        """The subtask name of each robot."""
        return [SUBTASKS[self.subtask]] * ROBOTS_PER_TEAM


def targets(
    subtask: int, possessed: np.ndarray, ball_m: np.ndarray, zone_xy_m: np.ndarray | None
) -> np.ndarray:
    """Eq. 1's pos_g of each robot: (3, 2) metres (team frame).

    Args:
        subtask: OFFENSE or DEFENSE.
        possessed: (3,) f_bp per robot.
        ball_m: (2,) the ball position.
        zone_xy_m: (2,) pos_z, the predicted zone's centroid (needed in offense).
    """
    out = np.tile(np.asarray(ball_m, dtype=np.float64), (ROBOTS_PER_TEAM, 1))
    if subtask == OFFENSE:
        if zone_xy_m is None:
            raise ValueError("an offensive subtask needs the predicted zone's centroid")
        out[~np.asarray(possessed, dtype=bool)] = zone_xy_m
    return out


def subtask_reward(pos_m: np.ndarray, vel_mps: np.ndarray, target_m: np.ndarray) -> np.ndarray:
    """Eq. 1 as intended: each robot's velocity along the unit vector toward its target.

    r_i^g = (pos_g - pos_i) / ||pos_g - pos_i|| . v_i in m/s; 0 for a robot on its target.

    Args:
        pos_m, vel_mps, target_m: (..., 3, 2) positions, velocities and targets in one frame.
    """
    d = np.asarray(target_m, dtype=np.float64) - pos_m
    dist = np.hypot(d[..., 0], d[..., 1])
    along = d[..., 0] * vel_mps[..., 0] + d[..., 1] * vel_mps[..., 1]
    return np.divide(along, dist, out=np.zeros(dist.shape), where=dist > 0.0)


def condition(
    subtask: int | np.ndarray, possessed: np.ndarray, pos_m: np.ndarray, target_m: np.ndarray
) -> np.ndarray:
    """The controllers' g_i input: (..., 3, COND_DIM) float32 (see the module docstring), for
    one team's subtask, (3,) f_bp and (3, 2) positions and targets, or for B of them:
    subtasks (B,), the rest (B, 3) and (B, 3, 2)."""
    possessed = np.asarray(possessed)
    offense = (np.asarray(subtask) == OFFENSE)[..., None]  # broadcast over the robots
    out = np.zeros((*possessed.shape, COND_DIM), dtype=np.float32)
    out[..., OFFENSE] = offense
    out[..., DEFENSE] = ~offense
    out[..., 2] = possessed
    out[..., 3:5] = np.clip((target_m - pos_m) / POS_NORM_M, -2.4, 2.4)
    return out


class Coach:
    """The team policy pi^T: subtasks from possession, targets from a zone predictor."""

    def __init__(
        self,
        predictor: Predictor,
        *,
        epsilon_m: float = EPSILON_M,
        t_p: int = T_P,
        cfg: ArenaConfig | None = None,
    ) -> None:
        if not epsilon_m > 0 or t_p < 1:
            raise ValueError("the coach needs epsilon_m > 0 and t_p >= 1")
        self.predictor = predictor
        self.epsilon_m = epsilon_m
        self.cfg = cfg or ArenaConfig()
        self.machine = SubtaskMachine(t_p=t_p)
        self.state: CoachState | None = None
        self._probs: np.ndarray | None = None

    def reset(self) -> None:
        self.machine.reset()
        self.state, self._probs = None, None

    def step(self, obs: np.ndarray) -> CoachState:
        """The coach's decision for the team observation `obs` (3, 40) of this step."""
        obs = np.asarray(obs)
        possessed = possession(obs, self.epsilon_m)
        subtask, started = self.machine.step(possessed)
        if subtask == OFFENSE and (started or self._probs is None):
            probs = np.asarray(self.predictor(obs[0]), dtype=np.float64)
            if probs.shape != (N_ZONES,) or not np.all(np.isfinite(probs)):
                raise ValueError(f"the zone predictor must return {N_ZONES} finite probabilities")
            self._probs = probs
        zone = None if self._probs is None else int(np.argmax(self._probs))
        zone_xy = None if zone is None else zone_centroid(zone, self.cfg)
        pos = obs[:, 4:6].astype(np.float64) * POS_NORM_M
        ball = obs[0, 0:2].astype(np.float64) * POS_NORM_M
        goal = targets(subtask, possessed, ball, zone_xy)
        self.state = CoachState(
            subtask=subtask,
            started=started,
            possessed=possessed,
            zone_probs=self._probs,
            zone=zone,
            targets=goal,
            cond=condition(subtask, possessed, pos, goal),
        )
        return self.state


@dataclasses.dataclass(slots=True)
class SubtaskReward:
    """Eq. 1's r^g as an arena reward term (`arena.rewards.RewardTerm`), for the learning
    team: the trainer sets `targets` (team frame, metres) from the coach before each step,
    and the term rewards the velocity after the step along the direction to them."""

    team: Side = "blue"
    weight: float = 1.0
    targets: np.ndarray | None = None
    name: str = "subtask"

    def __call__(
        self, prev: WorldState | None, state: WorldState, team: Side, wheel_mps: np.ndarray
    ) -> np.ndarray:
        if team != self.team or self.targets is None:
            return np.zeros(ROBOTS_PER_TEAM)
        return self.value(state, self.targets)

    def value(self, state: WorldState, targets: np.ndarray) -> np.ndarray:
        """The weighted (3,) r^g of `self.team` in `state` for these targets (team frame): the
        term's value, for a caller that keeps the targets of several matches itself."""
        robots = state.team_robots(self.team)
        sign = state.attack_sign(self.team)  # team frame -> world: x negated if mirrored
        goal = targets * np.array([sign, 1.0])
        return self.weight * subtask_reward(robots[:, 0:2], robots[:, 3:5], goal)


def fresh_decisions(
    obs: np.ndarray, probs: np.ndarray, *, epsilon_m: float = EPSILON_M, cfg: ArenaConfig
) -> tuple[np.ndarray, np.ndarray]:
    """What the coach decides at each of B team observations `obs` (B, 3, 40) if a subtask
    starts there, with zone probabilities `probs` (B, 36) from its predictor: the controllers'
    inputs (B, 3, COND_DIM) float32 and the targets (B, 3, 2) metres, team frame. A coach
    that is running holds an offensive subtask's prediction for up to T_p steps; this is the
    decision it would make afresh, which is what a stored transition can be relabelled with
    (`relabel_demonstrations`)."""
    obs = np.asarray(obs, dtype=np.float64)
    possessed = possession(obs, epsilon_m)  # (B, 3)
    offense = possessed.any(axis=1)  # Table I: offence iff some robot has the ball
    pos = obs[:, :, 4:6] * POS_NORM_M
    # Eq. 1's targets (`targets`, for B teams): the ball, or in offence the predicted zone's
    # centroid for the robots without it
    goal = np.repeat(obs[:, :1, 0:2] * POS_NORM_M, ROBOTS_PER_TEAM, axis=1)
    zone_xy = zone_centroid(np.argmax(probs, axis=1), cfg)  # (B, 2)
    to_zone = offense[:, None] & ~possessed
    goal[to_zone] = np.repeat(zone_xy[:, None, :], ROBOTS_PER_TEAM, axis=1)[to_zone]
    subtask = np.where(offense, OFFENSE, DEFENSE)
    return condition(subtask, possessed, pos, goal), goal


def relabel_demonstrations(
    demo: dict[str, np.ndarray],
    probs: np.ndarray,
    next_probs: np.ndarray,
    *,
    weight: float,
    epsilon_m: float = EPSILON_M,
    cfg: ArenaConfig,
) -> dict[str, np.ndarray]:
    """Demonstrations as if the current coach had guided them: each transition's g and g'
    from `fresh_decisions` at its observation and the next (with the predictor's `probs` and
    `next_probs` there), and its reward's Eq. 1 term, `weight` r^g, recomputed for the new
    targets from the robots' positions and velocities after the step (`next_obs`). The old
    term is read back the same way from the old g (whose last two entries are the offset to
    the old target). Terminal transitions keep their reward: a goal's reward replaces the
    terms. The scripted team drove the demonstrations without a coach; labelled once, with
    the coach of the moment, behaviour cloning would teach its moves under conditions the
    trained coach no longer sets.

    `demo` holds numpy arrays: obs, next_obs (B, 3, 40), rewards (B, 3), done (B,) or (B, 1),
    cond (B, 3, COND_DIM); the result has new cond, next_cond and rewards."""
    obs, nxt = np.asarray(demo["obs"]), np.asarray(demo["next_obs"])
    cond, targets = fresh_decisions(obs, probs, epsilon_m=epsilon_m, cfg=cfg)
    next_cond, _ = fresh_decisions(nxt, next_probs, epsilon_m=epsilon_m, cfg=cfg)
    pos = obs[:, :, 4:6].astype(np.float64) * POS_NORM_M
    old_targets = pos + np.asarray(demo["cond"], dtype=np.float64)[:, :, 3:5] * POS_NORM_M
    after = nxt[:, :, 4:6].astype(np.float64) * POS_NORM_M
    vel = nxt[:, :, 8:10].astype(np.float64) * cfg.max_speed_mps

    live = 1.0 - np.asarray(demo["done"], dtype=np.float64).reshape(len(obs), 1)
    rewards = np.asarray(demo["rewards"], dtype=np.float64)
    rewards = rewards + weight * live * (
        subtask_reward(after, vel, targets) - subtask_reward(after, vel, old_targets)
    )
    return {**demo, "cond": cond, "next_cond": next_cond,
            "rewards": rewards.astype(np.asarray(demo["rewards"]).dtype)}  # fmt: skip
