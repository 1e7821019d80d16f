"""Same seed, same config, same actions: bit-identical states and events (spec: Determinism)."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from arena.config import ArenaConfig, Mode
from arena.match import Match

STEPS = 2000


def trajectory_hash(seed: int, steps: int = STEPS) -> str:
    """sha256 over every state's arrays, observations and events of a seeded match-mode run.

    The actions are smooth random wheel commands (Ornstein-Uhlenbeck) from a Generator seeded
    with `seed`, the same seed the match is reset with.
    """
    match = Match(ArenaConfig(mode=Mode.MATCH, match_steps=steps))
    result = match.reset(seed=seed)
    rng = np.random.default_rng(seed)
    digest = hashlib.sha256()
    a = np.zeros((6, 2))

    def absorb(r) -> None:
        s = r.state
        digest.update(np.asarray([s.step, *s.score, s.half, s.swapped], dtype=np.int64).tobytes())
        digest.update(s.ball.tobytes())
        digest.update(s.robots.tobytes())
        digest.update(r.obs_blue.tobytes())
        digest.update(r.obs_yellow.tobytes())
        digest.update(repr([e.to_dict() for e in r.events]).encode())

    absorb(result)
    for _ in range(steps):
        a += -0.1 * a + 0.3 * rng.standard_normal((6, 2))
        np.clip(a, -1.0, 1.0, out=a)
        result = match.step(a[:3], a[3:])
        absorb(result)
    assert result.truncated
    digest.update(repr(match.possession_steps).encode())
    return digest.hexdigest()


def test_same_seed_same_hash_in_process() -> None:
    assert trajectory_hash(7) == trajectory_hash(7)


def test_same_seed_same_hash_in_a_fresh_process() -> None:
    here = Path(__file__).resolve()
    code = (
        "import sys; sys.path.insert(0, sys.argv[1]); "
        "from test_determinism import trajectory_hash; print(trajectory_hash(7))"
    )
    # a different hash seed too: nothing may depend on str/dict hashing order
    env = {**os.environ, "PYTHONHASHSEED": "12345"}
    out = subprocess.run(
        [sys.executable, "-c", code, str(here.parent)],
        capture_output=True,
        text=True,
        check=True,
        env=env,
        cwd=here.parents[2],
        timeout=120,
    )
    assert out.stdout.strip() == trajectory_hash(7)


def test_different_seeds_differ() -> None:
    hashes = {trajectory_hash(seed, steps=200) for seed in (1, 2, 3)}
    assert len(hashes) == 3


def test_trajectory_has_events_worth_hashing() -> None:
    # the hash covers a run in which things happen, not a still field
    match = Match(ArenaConfig(mode=Mode.MATCH, match_steps=STEPS))
    match.reset(seed=7)
    rng = np.random.default_rng(7)
    a = np.zeros((6, 2))
    kinds = set()
    for _ in range(STEPS):
        a += -0.1 * a + 0.3 * rng.standard_normal((6, 2))
        np.clip(a, -1.0, 1.0, out=a)
        kinds |= {e.kind for e in match.step(a[:3], a[3:]).events}
    assert {"touch", "possession"} <= kinds
