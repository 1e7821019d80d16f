"""Ornstein–Uhlenbeck action noise: rSoccer's default for robots nobody controls."""

from __future__ import annotations

import dataclasses

import numpy as np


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
