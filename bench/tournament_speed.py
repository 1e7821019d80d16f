"""How fast the league plays: CPU per match, matches per minute on one and all cores.

    .venv/bin/python bench/tournament_speed.py [--lineup {paper,mlp}] [--matches-per-pair 50]
        [--quick]

Four teams play a round robin in `match` mode, recorded in a fresh SQLite database with
events, KPIs and trajectories, exactly as `vsss tournament run` does (bundles registered
through league.registration, the LocalExecutor with one worker per core). Two lineups:

- `paper` (the default): the built-in `scripted`, `random` and `still` teams and the best
  shipped MLP bundle, `maddpg-v3` (agents/bundles/README.md, the evaluation on today's arena:
  -5.67 goals a match against scripted where `matd3-v3` has -6.12, and -0.54 against -0.87
  against `chase`). This is what issue 19 asks the targets of.
- `mlp`: four MLP teams (the paper's actor: 40 -> 64 -> 64 -> 2, random weights, so every
  match is a real 2000-step match with moving robots), the lineup of the bench before.

The default is the paper lineup alone, not both: a full run of one lineup takes four minutes
or more on the 2-core machine, and issue 19's targets are the paper lineup's (the MLP
lineup's are the bench's older ones, kept to compare with).

Figures printed, each with its lineup, its target and PASS or FAIL:

1. CPU seconds (time.process_time, best of 3 after an untimed warm-up match) of one
   2000-step match, alone and per match in a lockstep batch of 10
   (agents.play.play_matches, record=True as the league plays):
   scripted vs random for `paper` (target: under 0.25 s in the batch), MLP vs MLP for `mlp`
   (target: under 0.5 s in the batch);
2. matches per minute of a small round robin (10 matches per pairing, 60 in all; 4 and 24
   with `--quick`) with 1 worker and with one worker per core, and the speed-up (target: at
   least 1.7x on two cores);
3. wall time of the full round robin, `--matches-per-pair` matches per pairing (6 pairings)
   on all cores (target: 300 matches in under 90 s on the 2-core machine, pro rata for
   another count). `--quick` skips it.

The process runs its native thread pools with one thread, as every league worker does
(LocalExecutor): a second BLAS thread spinning in an MLP forward pass would count as CPU.
"""

from __future__ import annotations

import os

# before numpy is imported: the names agents.sandbox.THREAD_VARS caps for every worker
os.environ.update(
    dict.fromkeys(
        ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS"), "1"
    )
)

import argparse
import dataclasses
import math
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from agents.play import Fixture, play_matches
from agents.registry import SHIPPED_DIR, make_team
from arena.config import ArenaConfig
from league.db import open_database
from league.executors import LocalExecutor
from league.registration import resolve_participants
from league.runner import TournamentRunner
from league.schedule import TournamentConfig
from league.store import create_tournament

BEST_MLP_BUNDLE = "maddpg-v3"  # see the module docstring for why this one
LOCKSTEP = 10  # matches per lockstep batch, the league runner's default batch size
REPEATS = 3  # the CPU figures are the best of this many runs
SPEED_UP_TARGET = 1.7  # on two cores
FULL_TARGET_S, FULL_TARGET_MATCHES = 90.0, 300  # on the 2-core machine


@dataclass(frozen=True, slots=True)
class Lineup:
    """Four teams of a round robin; the first two play the CPU-per-match figure."""

    name: str
    refs: tuple[str, ...]  # what resolve_participants and make_team take
    pair: str  # the CPU figure's match, in words
    cpu_target_s: float  # CPU per match in the lockstep batch


def make_lineup(name: str, out: Path) -> Lineup:
    if name == "paper":
        refs = ("scripted", "random", "still", str(SHIPPED_DIR / BEST_MLP_BUNDLE))
        return Lineup(name, refs, pair="scripted-vs-random", cpu_target_s=0.25)
    refs = tuple(str(p) for p in make_bundles(out / "bundles"))
    return Lineup(name, refs, pair="MLP-vs-MLP", cpu_target_s=0.5)


def make_bundles(out: Path, n: int = 4) -> list[Path]:
    # imported here: only the MLP lineup needs torch (to write the bundles, not to play them)
    import torch

    from agents.export import export_mlp_bundle

    paths = []
    for i in range(n):
        torch.manual_seed(100 + i)
        actor = torch.nn.Sequential(
            torch.nn.Linear(40, 64),
            torch.nn.ReLU(),
            torch.nn.Linear(64, 64),
            torch.nn.ReLU(),
            torch.nn.Linear(64, 2),
            torch.nn.Tanh(),
        )
        paths.append(
            export_mlp_bundle(actor, out / f"mlp-{i}", name=f"mlp-{i}", version="1", author="bench")
        )
    return paths


def cpu_per_match(lineup: Lineup) -> tuple[float, float]:
    """CPU seconds of the lineup's first two teams' 2000-step match: alone, and per match in
    a lockstep batch of `LOCKSTEP` (colours alternating)."""
    teams = [make_team(lineup.refs[0]), make_team(lineup.refs[1])]
    cfg = ArenaConfig()
    # a short match first, untimed: the first use in a process loads the compiled kernels
    # (arena.jit) from numba's cache, which a league worker does once for all its matches
    play_matches(teams, [Fixture(0, 1, 0)], cfg=dataclasses.replace(cfg, match_steps=50))
    alone = lockstep = math.inf
    fixtures = [Fixture(i % 2, 1 - i % 2, i // 2) for i in range(LOCKSTEP)]
    for _ in range(REPEATS):  # best of REPEATS: a shared VM's slow spells only add
        start = time.process_time()
        (report,) = play_matches(teams, [Fixture(0, 1, 1)], cfg=cfg, record=True)
        alone = min(alone, time.process_time() - start)
        assert report.steps == 2000
        start = time.process_time()
        reports = play_matches(teams, fixtures, cfg=cfg, record=True)
        lockstep = min(lockstep, (time.process_time() - start) / len(fixtures))
        assert all(r.steps == 2000 for r in reports)
    return alone, lockstep


def round_robin(
    lineup: Lineup, data: Path, *, per_pair: int, workers: int, label: str
) -> tuple[int, float]:
    """Matches played and wall seconds of the lineup's round robin, in a fresh database
    (timed after the workers have started)."""
    db = open_database(f"sqlite:///{data / f'league-{lineup.name}-{label}.db'}")
    with db.session() as session:
        agents = resolve_participants(session, list(lineup.refs))
        config = TournamentConfig(
            format="round-robin", agents=tuple(a.id for a in agents), matches_per_pair=per_pair
        )
        tid = create_tournament(session, config).id
    with LocalExecutor(workers=workers) as executor:
        list(executor.run(iter([])))  # start the workers before the clock
        runner = TournamentRunner(db, executor, data_dir=data)
        start = time.perf_counter()
        tournament = runner.run(tid)
        wall = time.perf_counter() - start
    assert tournament.finished == tournament.planned and tournament.failed == 0
    db.dispose()
    return tournament.planned, wall


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def measure(lineup: Lineup, data: Path, *, per_pair: int, quick: bool, cores: int) -> None:
    tag = f"[{lineup.name}]"
    print(f"{tag} lineup: {', '.join(Path(r).name for r in lineup.refs)}")
    alone, lockstep = cpu_per_match(lineup)
    target = lineup.cpu_target_s
    print(
        f"{tag} CPU per 2000-step {lineup.pair} match: {alone:.3f} s alone, {lockstep:.3f} s "
        f"in lockstep x{LOCKSTEP} (target < {target} s in lockstep): {verdict(lockstep < target)}"
    )
    small = 4 if quick else 10
    n, one = round_robin(lineup, data, per_pair=small, workers=1, label="1w")
    _, many = round_robin(lineup, data, per_pair=small, workers=cores, label=f"{cores}w")
    print(f"{tag} round robin, {n} matches: 1 worker {n / one * 60:.0f} matches/min ({one:.1f} s)")
    print(
        f"{tag} round robin, {n} matches: {cores} workers {n / many * 60:.0f} matches/min "
        f"({many:.1f} s)"
    )
    speed_up = one / many
    print(
        f"{tag} speed-up on {cores} cores: {speed_up:.2f}x (target >= {SPEED_UP_TARGET}x on 2 "
        f"cores): {verdict(speed_up >= SPEED_UP_TARGET)}"
    )
    if quick:
        return
    full, wall = round_robin(lineup, data, per_pair=per_pair, workers=cores, label="full")
    target_s = FULL_TARGET_S * full / FULL_TARGET_MATCHES
    target = f"target < {FULL_TARGET_S:.0f} s on 2 cores"
    if full != FULL_TARGET_MATCHES:
        target = (
            f"target < {target_s:.1f} s, pro rata of {FULL_TARGET_MATCHES} in "
            f"{FULL_TARGET_S:.0f} s on 2 cores"
        )
    print(
        f"{tag} full round robin, {full} matches on {cores} workers: {wall:.1f} s "
        f"({full / wall * 60:.0f} matches/min; {target}): {verdict(wall < target_s)}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--lineup",
        choices=("paper", "mlp"),
        default="paper",
        help="paper: scripted, random, still and the best shipped MLP bundle (the issue's "
        "targets); mlp: four random-weight MLP teams",
    )
    parser.add_argument("--matches-per-pair", type=int, default=50)
    parser.add_argument("--quick", action="store_true", help="small round robins only")
    args = parser.parse_args()
    cores = os.cpu_count() or 1
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp)
        lineup = make_lineup(args.lineup, data)
        measure(lineup, data, per_pair=args.matches_per_pair, quick=args.quick, cores=cores)


if __name__ == "__main__":
    main()
