"""The replay buffer: preallocated arrays, a ring, uniform sampling from an explicit Generator."""

from __future__ import annotations

import numpy as np
import torch

N_ROBOTS, OBS_SIZE, N_ACTIONS = 3, 40, 2


class ReplayBuffer:
    """Transitions of the three learning robots: obs (3, 40), actions (3, 2), rewards (3,),
    next obs, and `done` (a terminal state: no bootstrapping; a time limit is not terminal)."""

    def __init__(self, capacity: int, *, extra: dict[str, tuple[int, ...]] | None = None) -> None:
        if capacity < 1:
            raise ValueError("replay capacity must be at least 1")
        self.capacity = capacity
        self.obs = np.zeros((capacity, N_ROBOTS, OBS_SIZE), dtype=np.float32)
        self.actions = np.zeros((capacity, N_ROBOTS, N_ACTIONS), dtype=np.float32)
        self.rewards = np.zeros((capacity, N_ROBOTS), dtype=np.float32)
        self.next_obs = np.zeros((capacity, N_ROBOTS, OBS_SIZE), dtype=np.float32)
        self.done = np.zeros(capacity, dtype=np.float32)
        # per-transition extras (P-HRL stores the subtask and its reward here)
        self.extra = {
            k: np.zeros((capacity, *s), dtype=np.float32) for k, s in (extra or {}).items()
        }
        self.size = 0
        self._next = 0

    def __len__(self) -> int:
        return self.size

    def add(
        self,
        obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_obs: np.ndarray,
        done: bool,
        **extra: np.ndarray,
    ) -> None:
        i = self._next
        self.obs[i] = obs
        self.actions[i] = actions
        self.rewards[i] = rewards
        self.next_obs[i] = next_obs
        self.done[i] = float(done)
        for k, v in extra.items():
            self.extra[k][i] = v
        self._next = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def extend(
        self,
        obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_obs: np.ndarray,
        done: np.ndarray,
        **extra: np.ndarray,
    ) -> None:
        """`add` for a block of transitions at once (arrays with a leading transition axis)."""
        n = len(obs)
        if n > self.capacity:
            raise ValueError(f"{n} transitions do not fit a buffer of {self.capacity}")
        idx = (self._next + np.arange(n)) % self.capacity
        self.obs[idx], self.actions[idx], self.rewards[idx] = obs, actions, rewards
        self.next_obs[idx], self.done[idx] = next_obs, np.asarray(done, dtype=np.float32)
        for k, v in extra.items():
            self.extra[k][idx] = v
        self._next = int((self._next + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        """A uniform minibatch (with replacement), as torch tensors sharing no memory."""
        if self.size == 0:
            raise ValueError("cannot sample an empty replay buffer")
        idx = rng.integers(0, self.size, size=batch)
        out = {
            "obs": self.obs[idx],
            "actions": self.actions[idx],
            "rewards": self.rewards[idx],
            "next_obs": self.next_obs[idx],
            "done": self.done[idx],
        }
        out |= {k: v[idx] for k, v in self.extra.items()}
        return {k: torch.from_numpy(v) for k, v in out.items()}
