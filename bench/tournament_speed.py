"""How fast the league plays: CPU per match, matches per minute on one and all cores.

    .venv/bin/python bench/tournament_speed.py [--matches-per-pair 50] [--quick]

Four MLP teams (the paper's actor: 40 -> 64 -> 64 -> 2, random weights, so every match is
a real 2000-step match with moving robots) play a round robin in `match` mode, recorded in a
fresh SQLite database with events, KPIs and trajectories, exactly as `vsss tournament run`
does. Figures printed:

1. CPU seconds of one 2000-step MLP-vs-MLP match, alone and per match in a lockstep batch
   of 10 (target: under 0.5 s);
2. matches per minute of a 4-team round robin with 1 worker and with one worker per core,
   and the speed-up (target: at least 1.7x on two cores);
3. wall time of the full round robin with `--matches-per-pair` matches per pairing on all
   cores (target: 300 matches in under 90 s on the 2-core machine).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import torch

from agents.export import export_mlp_bundle
from agents.play import Fixture, play_matches
from agents.registry import make_team
from arena.config import ArenaConfig
from league.db import open_database
from league.executors import LocalExecutor
from league.registration import resolve_participants
from league.runner import TournamentRunner
from league.schedule import TournamentConfig
from league.store import create_tournament


def make_bundles(out: Path, n: int = 4) -> list[Path]:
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


def cpu_per_match(paths: list[Path]) -> tuple[float, float]:
    teams = [make_team(paths[0]), make_team(paths[1])]
    cfg = ArenaConfig()
    start = time.process_time()
    (report,) = play_matches(teams, [Fixture(0, 1, 1)], cfg=cfg, record=True)
    alone = time.process_time() - start
    assert report.steps == 2000
    fixtures = [Fixture(i % 2, 1 - i % 2, i // 2) for i in range(10)]
    start = time.process_time()
    play_matches(teams, fixtures, cfg=cfg, record=True)
    lockstep = (time.process_time() - start) / len(fixtures)
    return alone, lockstep


def round_robin(paths: list[Path], data: Path, *, per_pair: int, workers: int) -> float:
    """Wall seconds to play a 4-team round robin (after the workers have started)."""
    db = open_database(f"sqlite:///{data / f'league-{workers}-{per_pair}.db'}")
    with db.session() as session:
        agents = resolve_participants(session, [str(p) for p in paths])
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
    return wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--matches-per-pair", type=int, default=50)
    parser.add_argument("--quick", action="store_true", help="small round robins only")
    args = parser.parse_args()
    cores = os.cpu_count() or 1
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp)
        paths = make_bundles(data / "bundles")
        alone, lockstep = cpu_per_match(paths)
        print(f"CPU per 2000-step MLP match: {alone:.3f} s alone, {lockstep:.3f} s in lockstep x10")
        per_pair = 4 if args.quick else 10
        n = 6 * per_pair
        one = round_robin(paths, data, per_pair=per_pair, workers=1)
        many = round_robin(paths, data, per_pair=per_pair, workers=cores)
        print(f"round robin, {n} matches: 1 worker {n / one * 60:.0f} matches/min ({one:.1f} s)")
        print(f"round robin, {n} matches: {cores} workers {n / many * 60:.0f} matches/min ")
        print(f"speed-up on {cores} cores: {one / many:.2f}x")
        if not args.quick:
            full = 6 * args.matches_per_pair
            wall = round_robin(paths, data, per_pair=args.matches_per_pair, workers=cores)
            print(f"full round robin, {full} matches on {cores} workers: {wall:.1f} s")


if __name__ == "__main__":
    main()
