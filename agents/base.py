"""The Team protocol: what the league asks of anything that controls three robots.

A team sees a `TeamObservation` each step and answers with (3, 2) float32 wheel actions,
[left, right] per robot as fractions of top speed, in its own frame (it attacks +x). Only
built-in teams may be *privileged*: they also get the world state in their own frame; a
bundle never does, so that every submitted team plays on the observations rSoccer defines.

For matches played in lockstep, `reset_batch(seeds)` starts n matches and `act_batch` then
takes their n observations at once, so the league can run one forward pass for all of them.
`BaseTeam` implements both for any stateful Python team by keeping one copy of the team per
match; network teams, which are stateless, replace them with a single batched pass.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from arena.match import StepResult
from arena.observe import ACTION_SHAPE
from arena.opponent import OrnsteinUhlenbeck
from arena.state import Side, WorldState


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
    state = result.view(side).in_frame(side) if privileged else None
    return TeamObservation(side=side, step=result.state.step, obs=result.obs(side), state=state)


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
    """rSoccer's random opponent: independent Ornstein–Uhlenbeck wheel noise per robot."""

    name = "random"

    def __init__(self) -> None:
        self._noise = OrnsteinUhlenbeck(np.random.default_rng())

    def reset(self, seed: int | None = None) -> None:
        self._noise = OrnsteinUhlenbeck(np.random.default_rng(seed))

    def act(self, observation: TeamObservation) -> np.ndarray:
        return np.clip(self._noise.sample(), -1.0, 1.0).astype(np.float32)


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
