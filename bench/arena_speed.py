"""Arena speed on one core: env steps per second for the full match step, the PettingZoo env,
the vector env at several N, and two physics floors.

    .venv/bin/python bench/arena_speed.py [--steps 20000] [--repeats 3] [--envs 1 8 32 128]
    .venv/bin/python bench/arena_speed.py --profiles   # Match.step under each variation profile
    .venv/bin/python bench/arena_speed.py --vs-rsoccer [--rounds 3]   # against rSoccer's env

- match:      `Match.step` with both teams' observations, events and rules (match mode).
- pettingzoo: `VsssParallelEnv.step`, all six robots controlled, rewards included.
- vector N=k: `VsssVectorEnv.step` on k matches at once (arena.batch.MatchBatch), six agents,
              rewards included; its figure is per match-step (one match advanced 0.025 s), so
              it compares with the single env's.
- physics:    the arena's physics layer alone: `Physics.step` (drive commands in, five
              substeps) and `Physics.read` (state out) - no observations, events or rules.
- raw floor:  the same pymunk space, bodies and constraints, five `Space.step` calls per env
              step and nothing else: the time spent inside pymunk's `Space.step` during the
              match run, so the contacts and restarts are the match's own.

Actions are Ornstein-Uhlenbeck noise (rSoccer's default opponent), generated before timing.
Each figure is the best of `--repeats` runs, on CPU 0 where the OS allows pinning.

--vs-rsoccer times our training env against rSoccer's VSSMA-v0 as its anchor script runs it
(`../shared/tools/rsoccer_speed.py`, with the python that `../shared/tools/rsoccer-anchor.sh`
builds): uniform random actions, a reset at each episode end, rsoccer mode. Ours is timed in
two set-ups: `VsssParallelEnv` with all six robots as agents (default infos), and with the
three blue robots as agents and yellow driven by the OU opponent (what VSSMA-v0 does, and what
our trainers run); `VsssVectorEnv` at N = 32 (match-steps per second, six agents each, the
same actions); and `Match.step` alone under the same actions, the single env's ceiling. The two
sides take turns, ours then theirs, for `--rounds` rounds, on one core (CPU 0 where the OS
allows pinning; rSoccer's process under `taskset -c`): on a shared machine the ratio within a
round is the figure that counts, and the median of the rounds' ratios is the summary.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from arena.config import ArenaConfig, Mode
from arena.match import Match
from arena.opponent import OrnsteinUhlenbeck
from arena.physics import Physics


def ou_actions(steps: int, seed: int) -> np.ndarray:
    """(steps, 2, 3, 2) actions for both teams."""
    rng = np.random.default_rng(seed)
    blue, yellow = OrnsteinUhlenbeck(rng), OrnsteinUhlenbeck(rng)
    return np.stack([np.stack([blue.sample(), yellow.sample()]) for _ in range(steps)])


def best_rate(fn, steps: int, repeats: int) -> float:
    """Best steps per second of `fn(steps)` over `repeats` runs."""
    best = float("inf")
    for _ in range(repeats):
        started = time.perf_counter()
        fn(steps)
        best = min(best, time.perf_counter() - started)
    return steps / best


def run_match(actions: np.ndarray, cfg: ArenaConfig):
    def run(steps: int) -> None:
        match = Match(cfg)
        match.reset(seed=1)
        for k in range(steps):
            result = match.step(actions[k, 0], actions[k, 1])
            if result.done:
                match.reset(seed=k)

    return run


def run_vector(actions: np.ndarray, cfg: ArenaConfig, n: int):
    """`VsssVectorEnv` on n matches: `run(steps)` plays steps // n vector steps, each taking the
    next n steps' actions (one a match), so every figure is the same number of match-steps."""
    from arena.vector import VsssVectorEnv

    env = VsssVectorEnv(num_envs=n, cfg=cfg)
    batches = actions[: len(actions) // n * n].reshape(-1, n, 6, 2).astype(np.float32)

    def run(steps: int) -> None:
        env.reset(seed=1)
        for k in range(steps // n):
            env.step(batches[k])

    return run


def run_pettingzoo(actions: np.ndarray, cfg: ArenaConfig):
    try:
        from arena.env import VsssParallelEnv
    except ImportError:  # the env module not built yet
        return None

    names = [f"{team}_{i}" for team in ("blue", "yellow") for i in range(3)]
    dicts = [
        {name: actions[k, j // 3, j % 3].astype(np.float32) for j, name in enumerate(names)}
        for k in range(len(actions))
    ]

    def run(steps: int) -> None:
        env = VsssParallelEnv(cfg=cfg)
        env.reset(seed=1)
        for k in range(steps):
            _, _, terms, truncs, _ = env.step(dicts[k])
            if not env.agents:
                env.reset(seed=k)

    return run


def wheels_of(actions: np.ndarray, cfg: ArenaConfig) -> np.ndarray:
    """World-order wheel speeds (yellow mirrored) for the physics-only runs."""
    world = np.concatenate([actions[:, 0], actions[:, 1, :, ::-1]], axis=1)
    return np.clip(world, -1.0, 1.0) * cfg.max_speed_mps


def kickoff_physics(cfg: ArenaConfig) -> Physics:
    from arena.rules import kickoff_placement

    physics = Physics(cfg)
    placement = kickoff_placement("blue", cfg)
    physics.place(placement.ball_xy, placement.robots)
    return physics


def run_physics(wheels: np.ndarray, cfg: ArenaConfig):
    def run(steps: int) -> None:
        physics = kickoff_physics(cfg)
        for k in range(steps):
            physics.step(wheels[k])
            physics.read()

    return run


class _TimedSubsteps:
    """Stands in for the substeps of `Physics.step`: its drive as ever, then pymunk's public
    `Space.step` instead of the C step, timed call by call."""

    def __init__(self) -> None:
        self.spent_s = 0.0

    def attach(self, physics: Physics) -> None:
        link, space = physics.link, physics.space
        assert link is not None, "this pymunk hides its C library"
        dt, substeps = physics.substep_s, physics.cfg.substeps

        def advance() -> None:
            link.push()
            link.set_joints()
            for _ in range(substeps):
                started = time.perf_counter()
                space.step(dt)
                self.spent_s += time.perf_counter() - started

        link.advance = advance  # this link's own: the match plays on as before


def raw_floor_rate(actions: np.ndarray, cfg: ArenaConfig, repeats: int) -> float:
    """Steps per second of the substeps alone: pymunk's `Space.step`, in the very situations
    (contacts, restarts) of the match run, timed call by call and summed."""
    best = float("inf")
    for _ in range(repeats):
        timer = _TimedSubsteps()
        match = Match(cfg)
        match.reset(seed=1)
        timer.attach(match._physics)
        for k in range(len(actions)):
            if match.step(actions[k, 0], actions[k, 1]).done:
                match.reset(seed=k)
                timer.attach(match._physics)
        best = min(best, timer.spent_s)
    return len(actions) / best


def compare_profiles(steps: int, repeats: int) -> None:
    """Match.step under each variation profile; the profiles take turns in every round, so
    a change in the machine's load falls on all of them alike."""
    from arena.variation import PROFILES

    actions = ou_actions(steps, seed=0)
    runs = {
        n: run_match(actions, ArenaConfig(mode=Mode.MATCH, variation=v))
        for n, v in PROFILES.items()
    }
    best = dict.fromkeys(runs, float("inf"))
    for _ in range(repeats):
        for name, fn in runs.items():
            started = time.perf_counter()
            fn(steps)
            best[name] = min(best[name], time.perf_counter() - started)
    print(f"Match.step, {steps} steps, best of {repeats} alternating rounds, one core")
    base = steps / best["deterministic"]
    for name, spent in best.items():
        rate = steps / spent
        print(f"{name:16s} {rate:10,.0f} steps/s  {1e6 / rate:6.1f} us/step  {rate / base:5.2f}x")


RSOCCER_PYTHON = Path.home() / ".cache/rsoccer-anchor/venv/bin/python"
RSOCCER_SCRIPT = Path(__file__).resolve().parents[2] / "shared/tools/rsoccer_speed.py"


def env_rate(steps: int, *, controlled: tuple[str, ...] | None) -> float:
    """Steps per second of `VsssParallelEnv` in rsoccer mode, as rSoccer's anchor is run:
    uniform random actions (1,000 drawn before timing, reused in turn), reset at episode end."""
    from arena.env import VsssParallelEnv

    env = VsssParallelEnv(cfg=ArenaConfig(mode=Mode.RSOCCER), controlled=controlled)
    agents = env.controlled
    draws = np.random.default_rng(0).uniform(-1, 1, (1000, len(agents), 2)).astype(np.float32)
    actions = [dict(zip(agents, row, strict=True)) for row in draws]
    env.reset(seed=0)
    started = time.perf_counter()
    for k in range(steps):
        env.step(actions[k % len(actions)])
        if not env.agents:
            env.reset()
    return steps / (time.perf_counter() - started)


def vector_rate(steps: int, *, n: int = 32) -> float:
    """Match-steps per second of `VsssVectorEnv(n)` in rsoccer mode under `env_rate`'s actions
    (the same draws, n at a time), next-step autoreset at episode ends."""
    from arena.vector import VsssVectorEnv

    env = VsssVectorEnv(num_envs=n, cfg=ArenaConfig(mode=Mode.RSOCCER))
    draws = np.random.default_rng(0).uniform(-1, 1, (1000 // n * n, 6, 2)).astype(np.float32)
    batches = draws.reshape(-1, n, 6, 2)
    env.reset(seed=0)
    vector_steps = steps // n
    started = time.perf_counter()
    for k in range(vector_steps):
        env.step(batches[k % len(batches)])
    return vector_steps * n / (time.perf_counter() - started)


def bare_match_rate(steps: int) -> float:
    """Steps per second of `Match.step` alone under `env_rate`'s actions and resets: the
    ceiling of the env in rsoccer mode (no env, no rewards)."""
    match = Match(ArenaConfig(mode=Mode.RSOCCER))
    draws = np.random.default_rng(0).uniform(-1, 1, (1000, 2, 3, 2))
    match.reset(seed=0)
    started = time.perf_counter()
    for k in range(steps):
        blue, yellow = draws[k % len(draws)]
        if match.step(blue, yellow).done:
            match.reset(seed=k)
    return steps / (time.perf_counter() - started)


def rsoccer_rate(python: Path, script: Path, steps: int, cpu: int | None) -> float:
    """rSoccer VSSMA-v0's steps per second from its anchor script, on core `cpu`."""
    pin = ["taskset", "-c", str(cpu)] if cpu is not None and shutil.which("taskset") else []
    out = subprocess.run(
        [*pin, str(python), str(script), str(steps)],
        check=True, capture_output=True, text=True,
    ).stdout  # fmt: skip
    return float(json.loads(out.strip().splitlines()[-1])["steps_per_s"])


def compare_rsoccer(args: argparse.Namespace, cpu: int | None) -> None:
    """Ours and rSoccer's, alternating round by round, both on core `cpu`; the ratio (ours /
    theirs) per round."""
    python, script = Path(args.rsoccer_python), Path(args.rsoccer_script)
    if not python.exists() or not script.exists():
        sys.exit(
            f"rSoccer anchor not found ({python}, {script}): build it with "
            "../shared/tools/rsoccer-anchor.sh, or pass --rsoccer-python / --rsoccer-script"
        )
    blue = ("blue_0", "blue_1", "blue_2")
    setups = {
        "six agents": functools.partial(env_rate, controlled=None),
        "blue + OU": functools.partial(env_rate, controlled=blue),
        "vector N=32": vector_rate,
        "Match.step": bare_match_rate,
    }
    env_rate(1000, controlled=None)  # warm up: imports, caches
    core = "unpinned" if cpu is None else f"CPU {cpu}"
    print(
        f"python {platform.python_version()}, {platform.machine()}, rsoccer mode, {core}; "
        f"ours {args.steps} steps, rSoccer VSSMA-v0 {args.rsoccer_steps} steps per round"
    )
    print(f"{'round':>6}  {'rSoccer':>9}  " + "  ".join(f"{n:>21}" for n in setups))
    theirs_all: list[float] = []
    rates: dict[str, list[float]] = {name: [] for name in setups}
    ratios: dict[str, list[float]] = {name: [] for name in setups}
    for k in range(1, args.rounds + 1):
        ours = {name: rate_of(args.steps) for name, rate_of in setups.items()}
        theirs = rsoccer_rate(python, script, args.rsoccer_steps, cpu)
        theirs_all.append(theirs)
        cells = []
        for name, rate in ours.items():
            rates[name].append(rate)
            ratios[name].append(rate / theirs)
            cells.append(f"{rate:8,.0f} /s {rate / theirs:6.1f}x")
        print(f"{k:>6}  {theirs:6,.0f} /s  " + "  ".join(f"{c:>21}" for c in cells))
    cells = [
        f"{statistics.median(rates[n]):8,.0f} /s {statistics.median(ratios[n]):6.1f}x"
        for n in setups
    ]
    print(f"{'median':>6}  {statistics.median(theirs_all):6,.0f} /s  "
          + "  ".join(f"{c:>21}" for c in cells))  # fmt: skip
    print("(the median ratio is the median of the rounds' ratios: ours / rSoccer)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 8, 32, 128])
    parser.add_argument(
        "--profiles", action="store_true",
        help="time Match.step under every arena.variation profile instead, alternating",
    )  # fmt: skip
    parser.add_argument(
        "--vs-rsoccer", action="store_true",
        help="time the training env against rSoccer's VSSMA-v0, alternating (module doc)",
    )  # fmt: skip
    parser.add_argument("--rounds", type=int, default=3, help="--vs-rsoccer rounds")
    parser.add_argument("--rsoccer-steps", type=int, default=5000)
    parser.add_argument("--rsoccer-python", default=str(RSOCCER_PYTHON))
    parser.add_argument("--rsoccer-script", default=str(RSOCCER_SCRIPT))
    args = parser.parse_args()
    cpu = None
    if hasattr(os, "sched_setaffinity"):
        cpu = sorted(os.sched_getaffinity(0))[0]
        os.sched_setaffinity(0, {cpu})
    if args.profiles:
        compare_profiles(args.steps, args.repeats)
        return
    if args.vs_rsoccer:
        compare_rsoccer(args, cpu)
        return
    cfg = ArenaConfig(mode=Mode.MATCH)
    actions = ou_actions(args.steps, seed=0)
    wheels = wheels_of(actions, cfg)
    rows = [
        ("match (Match.step: obs + events + rules)", run_match(actions, cfg)),
        ("pettingzoo (VsssParallelEnv.step, 6 agents)", run_pettingzoo(actions, cfg)),
        *(
            (f"vector N={n} (VsssVectorEnv.step, per match)", run_vector(actions, cfg, n))
            for n in args.envs
        ),
        ("physics (Physics.step + read)", run_physics(wheels, cfg)),
    ]
    print(
        f"python {platform.python_version()}, {platform.machine()}, {args.steps} steps, "
        f"best of {args.repeats}, one core"
    )
    rates = {}
    for name, fn in rows:
        if fn is None:
            continue
        rates[name] = best_rate(fn, args.steps, args.repeats)
        print(f"{name:48s} {rates[name]:10,.0f} steps/s  {1e6 / rates[name]:6.1f} us/step")
    raw_rate = raw_floor_rate(actions, cfg, args.repeats)
    name = "raw floor (the match's 5 x Space.step alone)"
    print(f"{name:48s} {raw_rate:10,.0f} steps/s  {1e6 / raw_rate:6.1f} us/step")
    print(f"match is {raw_rate / rates[rows[0][0]]:.2f}x the raw floor's time per step")


if __name__ == "__main__":
    main()
