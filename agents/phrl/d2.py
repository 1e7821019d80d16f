"""D2, the coach's data: (observation, zone T_p steps later) pairs and where they come from.

`PredictionBuffer` stores the pairs with a hold-out by whole episodes; `WindowPairs` makes
them from one match's observations, cutting every window a restart interrupts. Training
(`agents.phrl.train`), coach adaptation (`agents.phrl.adapt`) and RQ3 fill them alike.
"""

from __future__ import annotations

import collections

import numpy as np
import torch

from agents.phrl.predict import zone_label
from arena.config import ArenaConfig
from arena.observe import OBS_SIZE
from arena.zones import N_ZONES


class PredictionBuffer:
    """Replay buffer D2 of (observation, zone label) pairs, with a held-out split by episode.

    Pairs from one episode are correlated (each one's label is the next one's ball), so the
    split is by whole episodes: episode e is held out when (e + 1) % `holdout_every` == 0
    (the 10th, 20th, ... episode by default) and the rest train. A caller names a pair's
    episode with `add(..., episode=e)` (when episodes interleave, as matches played in
    lockstep do) or starts one with `new_episode()`, which the pairs added after it without
    `episode=` belong to. A pair added before the first `new_episode()` and without
    `episode=` counts as an episode of its own, numbered by its order of addition: a caller
    that never marks episodes gets a split by pairs, which is optimistic (see above).

    The training part holds `capacity` pairs and the held-out part `held_capacity` (default
    `max(1, capacity // holdout_every)`); each overwrites its oldest pair when full.
    """

    def __init__(
        self, capacity: int, *, holdout_every: int = 10, held_capacity: int | None = None
    ) -> None:
        if capacity < 1 or holdout_every < 2 or (held_capacity is not None and held_capacity < 1):
            raise ValueError("capacity and held_capacity must be >= 1 and holdout_every >= 2")
        self.holdout_every = holdout_every
        self.n_added = 0
        self.current_episode: int | None = None  # the one `new_episode` started last
        self._train = _Ring(capacity)
        self._held = _Ring(held_capacity or max(1, capacity // holdout_every))

    def __len__(self) -> int:
        """Training pairs stored."""
        return self._train.size

    @property
    def n_held_out(self) -> int:
        return self._held.size

    def new_episode(self) -> int:
        """Start the next episode (0, 1, ...): the pairs added from now on without `episode=`
        belong to it. Returns its id."""
        last = self.current_episode
        self.current_episode = 0 if last is None else last + 1
        return self.current_episode

    def holds_out(self, episode: int) -> bool:
        """Whether the pairs of `episode` go to the held-out part."""
        return (episode + 1) % self.holdout_every == 0

    def add(self, obs: np.ndarray, label: int | np.ndarray, *, episode: int | None = None) -> None:
        """Store one pair (obs (40,), label) or a batch (obs (B, 40), labels (B,)), all of
        episode `episode` (default: the current one, see the class docstring)."""
        obs = np.asarray(obs, dtype=np.float32)
        labels = np.asarray(label)
        if obs.ndim == 1:
            obs, labels = obs[None], labels.reshape(1)
        if obs.ndim != 2 or obs.shape[1] != OBS_SIZE or labels.shape != (len(obs),):
            raise ValueError(
                f"expected obs (B, {OBS_SIZE}) and labels (B,), got {obs.shape} and {labels.shape}"
            )
        if labels.dtype.kind not in "iu" or np.any((labels < 0) | (labels >= N_ZONES)):
            raise ValueError(f"labels must be integer zone indices 0..{N_ZONES - 1}")
        if episode is not None and (not isinstance(episode, int | np.integer) or episode < 0):
            raise ValueError(f"episode must be an integer >= 0, got {episode!r}")
        episode = self.current_episode if episode is None else int(episode)
        if episode is None:  # unmarked pairs: each its own episode, by order of addition
            split_ids = self.n_added + np.arange(len(obs))
            ids = np.full(len(obs), -1)
        else:
            split_ids = ids = np.full(len(obs), episode)
        held = (split_ids + 1) % self.holdout_every == 0  # `holds_out`, for each pair
        self._train.extend(obs[~held], labels[~held], ids[~held])
        self._held.extend(obs[held], labels[held], ids[held])
        self.n_added += len(obs)

    def sample(self, batch: int, rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        """`batch` training pairs drawn uniformly with replacement: (obs float32, labels
        int64) tensors."""
        if self._train.size == 0:
            raise ValueError("the buffer holds no training pairs yet")
        idx = rng.integers(0, self._train.size, size=batch)
        return torch.from_numpy(self._train.obs[idx]), torch.from_numpy(self._train.labels[idx])

    def held_out(self) -> tuple[torch.Tensor, torch.Tensor]:
        """All held-out pairs (copies, in slot order)."""
        n = self._held.size
        return torch.tensor(self._held.obs[:n]), torch.tensor(self._held.labels[:n])

    def training(self) -> tuple[torch.Tensor, torch.Tensor]:
        """All training pairs (copies, in slot order)."""
        n = self._train.size
        return torch.tensor(self._train.obs[:n]), torch.tensor(self._train.labels[:n])

    def episodes(self, *, held_out: bool = False) -> np.ndarray:
        """The episode id of each training (or held-out) pair, in the slot order of
        `training()` (or `held_out()`); -1 for a pair added outside any episode."""
        part = self._held if held_out else self._train
        return part.episodes[: part.size].copy()

    def all_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """Every pair stored, training and held-out together, as numpy arrays."""
        obs, labels = zip(self.training(), self.held_out(), strict=True)
        return torch.cat(obs).numpy(), torch.cat(labels).numpy()

    def all_episodes(self) -> np.ndarray:
        """The episode id of each pair of `all_pairs()`, in its order."""
        return np.concatenate([self.episodes(), self.episodes(held_out=True)])


class _Ring:
    """Preallocated (obs, label, episode id) arrays written round-robin."""

    def __init__(self, capacity: int) -> None:
        self.obs = np.zeros((capacity, OBS_SIZE), dtype=np.float32)
        self.labels = np.zeros(capacity, dtype=np.int64)
        self.episodes = np.zeros(capacity, dtype=np.int64)
        self.next = 0
        self.size = 0

    def extend(self, obs: np.ndarray, labels: np.ndarray, episodes: np.ndarray) -> None:
        cap = len(self.labels)
        n = len(obs)
        # only the last `cap` of a long batch survive; drop the rest so no slot is written twice
        skip = max(n - cap, 0)
        idx = (self.next + skip + np.arange(n - skip)) % cap
        self.obs[idx] = obs[skip:]
        self.labels[idx] = labels[skip:]
        self.episodes[idx] = episodes[skip:]
        self.next = (self.next + n) % cap
        self.size = min(self.size + n, cap)


class WindowPairs:
    """One match's D2 pairs: the observation (robot 0's row) at a step is paired with the zone
    the ball is in T_p steps later, unless a restart came between them: a kickoff after a
    goal, or a free ball's re-placement, moves the ball, so the zone after it says nothing
    about the play before it. A window starts every `stride` steps: every T_p steps (the
    default, one pair per window and no two sharing a step), or down to every step (stride
    1), which gives T_p times the pairs, each overlapping its neighbours. The pairs go to
    `buffer` as episode `episode` (by default the buffer's current one)."""

    def __init__(
        self,
        t_p: int,
        cfg: ArenaConfig,
        buffer: PredictionBuffer,
        *,
        episode: int | None = None,
        stride: int | None = None,
    ) -> None:
        stride = t_p if stride is None else stride
        if not 1 <= stride <= t_p:
            raise ValueError(f"stride must be between 1 and T_p = {t_p}, got {stride}")
        self.t_p, self.cfg, self.buffer, self.episode = t_p, cfg, buffer, episode
        self.stride = stride
        self.pending: collections.deque[tuple[int, np.ndarray]] = collections.deque()

    def see(self, step: int, row: np.ndarray, *, restart: bool) -> None:
        """The observation after `step`; `restart` when that step re-placed the bodies (the
        row is then the new placement's, and may start the next window)."""
        if restart:
            self.pending.clear()
        row = np.asarray(row, dtype=np.float32)
        # windows whose T_p steps are up end here (any older were cut by a gap in the steps)
        while self.pending and self.pending[0][0] <= step - self.t_p:
            start, first = self.pending.popleft()
            if start == step - self.t_p:
                self.buffer.add(first, int(zone_label(row, self.cfg)), episode=self.episode)
        if step % self.stride == 0:
            self.pending.append((step, row))
