"""The Team protocol: what the league asks of anything that controls three robots.

A team sees a `TeamObservation` each step and answers with (3, 2) float32 wheel actions,
[left, right] per robot as fractions of top speed, in its own frame (it attacks +x). Only
built-in teams may be *privileged*: they also get the world state in their own frame; a
bundle never does, so that every submitted team plays on the observations rSoccer defines.

For matches played in lockstep, `reset_batch(seeds)` starts n matches and `act_batch` then
takes their n observations at once, so the league can run one forward pass for all of them.
`BaseTeam` implements both for any stateful Python team by keeping one copy of the team per
match; network teams, which are stateless, replace them with a single batched pass, and
`RandomTeam` steps all its matches' noise processes at once.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from arena.jit import jit
from arena.match import StepResult
from arena.observe import ACTION_SHAPE
from arena.opponent import OrnsteinUhlenbeck
from arena.state import R_THETA, ROBOTS_PER_TEAM, Side, WorldState

# WorldState.in_frame's work as two table look-ups: each team's rows own robots first, and the
# mirror's negations (x, vx and omega of the robots, x and vx of the ball) as factors of -1
_OWN_FIRST = {
    "blue": np.arange(2 * ROBOTS_PER_TEAM),
    "yellow": np.roll(np.arange(2 * ROBOTS_PER_TEAM), ROBOTS_PER_TEAM),
}
_ROBOT_MIRROR = np.array([-1.0, 1.0, 1.0, -1.0, 1.0, -1.0])
_BALL_MIRROR = np.array([-1.0, 1.0, -1.0, 1.0])
NOISE_BLOCK_STEPS = 128  # RandomTeam.act_batch draws each match's normals this many steps ahead


@dataclasses.dataclass(frozen=True, slots=True)
class TeamObservation:
    """What a team sees in one step.

    `obs` is the (3, 40) float32 rSoccer observation in the team's frame; `state` the world
    state in the team's frame (`WorldState.in_frame`: own robots first, attacking +x), given
    to privileged built-in teams only, else None.
    """

    side: Side
    step: int
    obs: np.ndarray
    state: WorldState | None = None


def observe_team(result: StepResult, side: Side, *, privileged: bool) -> TeamObservation:
    """The observation of `side` after a step (or a reset)."""
    state = state_in_frame(result.view(side), side) if privileged else None
    return TeamObservation(side=side, step=result.state.step, obs=result.obs(side), state=state)


def state_in_frame(state: WorldState, side: Side) -> WorldState:
    """`state.in_frame(side)`: the same record, its arrays fresh, read-only and equal bit for
    bit, at a third of the cost for a mirrored team (one row look-up, one product by the
    mirror's signs and one angle wrap, where `in_frame` negates columns one by one)."""
    robots, ball = np.empty((2 * ROBOTS_PER_TEAM, 6)), np.empty(4)
    _in_frame(state.robots, state.ball, _OWN_FIRST[side], state.attack_sign(side) < 0, robots, ball)
    ball.setflags(write=False)
    robots.setflags(write=False)
    # every field of WorldState (tests/agents/test_random_batch.py checks the list)
    return WorldState(
        step=state.step,
        sim_time_s=state.sim_time_s,
        ball=ball,
        robots=robots,
        score=state.score if side == "blue" else (state.score[1], state.score[0]),
        half=state.half,
        swapped=False,
    )


@jit
def _in_frame(robots, ball, order, mirrored, out_robots, out_ball) -> None:
    """The rows of `robots` in `order` and the ball, mirrored when `mirrored` (x, vx and
    omega negated, theta to wrap_angle(pi - theta): the floats of numpy's product by the
    mirror's signs and of `wrap_angle`, whose np.mod is Python's float %)."""
    for k in range(len(order)):
        row = robots[order[k]]
        for j in range(6):
            out_robots[k, j] = row[j] * _ROBOT_MIRROR[j] if mirrored else row[j]
        if mirrored:
            out_robots[k, R_THETA] = math.pi - (math.pi - (math.pi - row[R_THETA])) % (
                2.0 * math.pi
            )
    for j in range(4):
        out_ball[j] = ball[j] * _BALL_MIRROR[j] if mirrored else ball[j]


@runtime_checkable
class Team(Protocol):
    """Three robots' controller."""

    name: str
    privileged: bool  # wants TeamObservation.state; built-in teams only

    def reset(self, seed: int | None = None) -> None:
        """Start a match; `seed` fixes any randomness the team has."""
        ...

    def act(self, observation: TeamObservation) -> np.ndarray:
        """(3, 2) float32 wheel actions in [-1, 1], team frame."""
        ...

    def reset_batch(self, seeds: Sequence[int | None]) -> None:
        """Start len(seeds) matches to be played in lockstep."""
        ...

    def act_batch(self, observations: Sequence[TeamObservation]) -> np.ndarray:
        """(n, 3, 2) float32 actions; observations[i] is match i of the last reset_batch."""
        ...


class BaseTeam:
    """Defaults for the Team protocol: not privileged, nothing to reset, and lockstep play
    through one copy of the team per match (so per-match state never mixes)."""

    name = "team"
    privileged = False

    def reset(self, seed: int | None = None) -> None:
        """Nothing to reset by default."""

    def act(self, observation: TeamObservation) -> np.ndarray:
        raise NotImplementedError

    def reset_batch(self, seeds: Sequence[int | None]) -> None:
        self._copies: list[BaseTeam] = []  # not copied into the copies
        self._copies = [copy.deepcopy(self) for _ in seeds]
        for team, seed in zip(self._copies, seeds, strict=True):
            team.reset(seed)

    def act_batch(self, observations: Sequence[TeamObservation]) -> np.ndarray:
        copies = getattr(self, "_copies", None)
        if copies is None or len(copies) != len(observations):
            raise RuntimeError(
                f"act_batch got {len(observations)} observations: call reset_batch with one "
                "seed per match first"
            )
        if not observations:
            return np.zeros((0, *ACTION_SHAPE), dtype=np.float32)
        actions = [team.act(o) for team, o in zip(copies, observations, strict=True)]
        return np.stack(actions).astype(np.float32, copy=False)


class StillTeam(BaseTeam):
    """Never moves: a baseline and a safe stand-in."""

    name = "still"

    def act(self, observation: TeamObservation) -> np.ndarray:
        return np.zeros(ACTION_SHAPE, dtype=np.float32)


class RandomTeam(BaseTeam):
    """rSoccer's random opponent: independent Ornstein–Uhlenbeck wheel noise per robot.

    In lockstep (`reset_batch`, `act_batch`) match i has the generator of `reset(seeds[i])`,
    and so exactly the actions `act` would give it; the processes of all the matches are
    stepped at once (`OrnsteinUhlenbeckBatch`).
    """

    name = "random"

    def __init__(self) -> None:
        self._noise = OrnsteinUhlenbeck(np.random.default_rng())
        self._batch: OrnsteinUhlenbeckBatch | None = None

    def reset(self, seed: int | None = None) -> None:
        self._noise = OrnsteinUhlenbeck(np.random.default_rng(seed))

    def act(self, observation: TeamObservation) -> np.ndarray:
        return np.clip(self._noise.sample(), -1.0, 1.0).astype(np.float32)

    def reset_batch(self, seeds: Sequence[int | None]) -> None:
        noise = [OrnsteinUhlenbeck(np.random.default_rng(seed)) for seed in seeds]
        self._batch = OrnsteinUhlenbeckBatch(noise)

    def act_batch(self, observations: Sequence[TeamObservation]) -> np.ndarray:
        if self._batch is None or len(self._batch) != len(observations):
            raise RuntimeError(
                f"act_batch got {len(observations)} observations: call reset_batch with one "
                "seed per match first"
            )
        # np.clip's numbers (NaN stays NaN either way) at half the cost of its Python wrapper
        return np.minimum(np.maximum(self._batch.sample(), -1.0), 1.0).astype(np.float32)


class OrnsteinUhlenbeckBatch:
    """n `OrnsteinUhlenbeck` processes stepped at once, each sample bit for bit that of its own
    process: every row draws its normals from its own generator (`NOISE_BLOCK_STEPS` steps at
    a time, which a numpy Generator fills with the same numbers as one step at a time), and
    the update is `OrnsteinUhlenbeck.sample`'s floating-point operations in the same order,
    element by element, for all rows in one numpy call each."""

    def __init__(self, processes: Sequence[OrnsteinUhlenbeck], *, block: int = NOISE_BLOCK_STEPS):
        like = processes[0] if processes else OrnsteinUhlenbeck(np.random.default_rng(0))
        if any(_params(p) != _params(like) for p in processes):
            raise ValueError("the processes of a batch must share their parameters")
        self.theta, self.mu, self.dt_s = like.theta, like.mu, like.dt_s
        self._scale = like.sigma * np.sqrt(like.dt_s)  # sample's sigma sqrt(dt), as it rounds
        self._rngs = [p.rng for p in processes]
        self.x = np.array([p.x for p in processes]).reshape(len(processes), *like.shape)
        # the scaled normals of the next `block` steps, row by row; `_next` is the next step's
        self._noise = np.empty((len(processes), block, *like.shape))
        self._next = block

    def __len__(self) -> int:
        return len(self._rngs)

    def sample(self) -> np.ndarray:
        """The next (n, *shape) samples (a view of the state: copy it to keep it)."""
        if self._next == self._noise.shape[1]:
            for rng, out in zip(self._rngs, self._noise, strict=True):
                rng.standard_normal(out=out)
            self._noise *= self._scale
            self._next = 0
        # x + theta (mu - x) dt + sigma sqrt(dt) noise, evaluated left to right
        drift = self.mu - self.x
        drift *= self.theta
        drift *= self.dt_s
        self.x += drift
        self.x += self._noise[:, self._next]
        self._next += 1
        return self.x


def _params(noise: OrnsteinUhlenbeck) -> tuple:
    """What a process's update depends on besides its state and generator."""
    return noise.theta, noise.mu, noise.sigma, noise.dt_s, noise.shape


class TeamOpponent:
    """A Team as the arena env's `Opponent` (for the robots a trainer does not control)."""

    def __init__(self, team: Team) -> None:
        self.team = team

    def reset(self, seed: int | None = None) -> None:
        self.team.reset(seed)

    def __call__(self, side: Side, obs: np.ndarray, state: WorldState) -> np.ndarray:
        privileged = bool(getattr(self.team, "privileged", False))
        observation = TeamObservation(
            side=side, step=state.step, obs=obs, state=state.in_frame(side) if privileged else None
        )
        return self.team.act(observation)
