"""Policies for the robots nobody controls: the `Opponent` protocol and rSoccer's default,
Ornstein–Uhlenbeck action noise."""

from __future__ import annotations

import dataclasses
from typing import Protocol, runtime_checkable

import numpy as np

from arena.state import TEAMS, Side, WorldState


@dataclasses.dataclass(slots=True)
class OrnsteinUhlenbeck:
    """Wheel actions for three robots from independent OU processes.

    rSoccer's parameters (Utils.OrnsteinUhlenbeckAction): theta 0.17, mu 0, sigma 0.5, dt 0.025,
    x0 0, reset every episode: x <- x + theta (mu - x) dt + sigma sqrt(dt) N(0, 1).
    """

    rng: np.random.Generator
    theta: float = 0.17
    mu: float = 0.0
    sigma: float = 0.5
    dt_s: float = 0.025
    shape: tuple[int, ...] = (3, 2)
    x: np.ndarray = dataclasses.field(init=False)

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Back to x0 = 0."""
        self.x = np.zeros(self.shape)

    def sample(self) -> np.ndarray:
        """The next (3, 2) actions (not clipped: the arena clips to [-1, 1])."""
        noise = self.rng.standard_normal(self.shape)
        self.x = (
            self.x
            + self.theta * (self.mu - self.x) * self.dt_s
            + self.sigma * np.sqrt(self.dt_s) * noise
        )
        return self.x.copy()


@runtime_checkable
class Opponent(Protocol):
    """A policy for the robots nobody controls; may also define `reset(seed: int) -> None`."""

    def __call__(self, team: Side, obs: np.ndarray, state: WorldState) -> np.ndarray:
        """The (3, 2) [left, right] wheel actions of `team`'s robots, in the team's frame.

        Args:
            team: The team to act for.
            obs: The team's (3, 40) float32 observation (row k is robot k's).
            state: The world state (privileged; world frame).
        """
        ...


class OUOpponent:
    """rSoccer's default opponent: independent Ornstein–Uhlenbeck noise per team.

    Each team has its own OU process (theta 0.17, sigma 0.5, dt 0.025 s), restarted from 0 at
    every `reset`; the two teams' generators are spawned from the seed, so whether one team is
    asked for actions does not change the other team's stream.
    """

    def __init__(self, seed: int | None = None) -> None:
        self.reset(seed)

    def reset(self, seed: int | None = None) -> None:
        """Restart both processes from 0 with generators spawned from `seed`."""
        children = np.random.SeedSequence(seed).spawn(len(TEAMS))
        self._noise = {
            team: OrnsteinUhlenbeck(np.random.default_rng(child))
            for team, child in zip(TEAMS, children, strict=True)
        }

    def __call__(self, team: Side, obs: np.ndarray, state: WorldState) -> np.ndarray:
        return self._noise[team].sample()
