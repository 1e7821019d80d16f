"""Compiling the arena's kernels ahead of time (`arena.jit`): a module of its own, which nothing
in the arena imports, since it imports the modules whose kernels it compiles."""

from __future__ import annotations

import numpy as np

from arena.batch import MatchBatch
from arena.config import ArenaConfig, Mode
from arena.env import VsssParallelEnv


def warm() -> None:
    """Compile every arena kernel now (or load it from numba's cache): a few steps of a match,
    of the training env and of a lockstep batch. `make` runs this once after installing, and
    the Docker image when it is built, so that no first match waits for the compiler."""
    cfg = ArenaConfig(mode=Mode.MATCH, match_steps=5)
    still = np.zeros((3, 2), dtype=np.float32)
    env = VsssParallelEnv(cfg=cfg)
    env.reset(seed=0)
    for _ in range(3):
        env.step({agent: np.zeros(2, dtype=np.float32) for agent in env.agents})
    batch = MatchBatch(cfg, 4, per_match=False)
    batch.reset([0, 1, 2, 3], [0, 1, 2, 3])
    for _ in range(3):
        batch.step(np.stack([still] * 4), np.stack([still] * 4))
