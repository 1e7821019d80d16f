"""What the scripted team costs in lockstep batches: one `act` per match against `act_batch`.

    .venv/bin/python bench/scripted_batch.py             # both parts, 2000-step matches
    .venv/bin/python bench/scripted_batch.py --steps 600 --sizes 1 10 32
    .venv/bin/python bench/scripted_batch.py --parts 1 --sizes 1 10 --repeats 7

Figures printed (CPU seconds, `time.process_time`, best of `--repeats`):

1. the scripted team's cost per match and step for a batch of B matches, B = 1, 10, 32, 128:
   the per-match loop (`BaseTeam.act_batch`: one copy of the team per match, each calling
   `act`) and `act_batch` (one compiled call for the whole batch). The observations are those
   of real scripted-vs-random matches under the `standard` variation, replayed, so only the
   team is timed; the variants take turns, repeat after repeat;
2. the CPU seconds of a 2000-step scripted-vs-random match within a lockstep batch of 10
   (`agents.play.play_matches`, recording trajectories as the league does; scripted blue in
   half of them) with each of those, and still-vs-random as the floor that the arena, the
   recording and the random team cost without any scripted team (target: under 0.25 s).

Measured before the team was compiled (issue 19, 2026-12-17, `--repeats 3`, the plain-float
`act` and the numpy batch it had then, on a 2-core VM where the raw physics ran at half the
speed of earlier days), in CPU us per match and step:

        B   per-match loop   numpy batch   the default then
        1             84.9        1166.5               71.8
       10             65.3         109.9               63.0
       32             83.7          59.1               69.3
      128             84.4          31.0               32.2

   part 2, the default then: 0.697 s a match, of which the scripted team 0.367 s over a floor
   of 0.330 s. The compiled team's figures are in the README (Performance).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

from agents.base import BaseTeam, RandomTeam, StillTeam, Team, TeamObservation, observe_team
from agents.play import Fixture, play_matches
from agents.scripted import ScriptedTeam
from arena.config import ArenaConfig, Mode
from arena.match import Match
from arena.state import other_team
from arena.variation import PROFILES


class LoopTeam(ScriptedTeam):
    """The scripted team played one copy per match, each calling `act`."""

    reset_batch = BaseTeam.reset_batch
    act_batch = BaseTeam.act_batch


VARIANTS: dict[str, Callable[[], Team]] = {
    "per-match act": LoopTeam,
    "act_batch": ScriptedTeam,
}


def config(steps: int) -> ArenaConfig:
    return ArenaConfig(mode=Mode.MATCH, match_steps=steps, variation=PROFILES["standard"])


def recorded_matches(n: int, steps: int) -> list[list[TeamObservation]]:
    """The scripted team's observations in n scripted-vs-random matches (blue on even seeds)."""
    out = []
    for seed in range(n):
        side = "blue" if seed % 2 == 0 else "yellow"
        match = Match(config(steps))
        result = match.reset(seed=seed)
        scripted, rnd = ScriptedTeam(), RandomTeam()
        rnd.reset(seed)
        seen = []
        while not result.done:
            observation = observe_team(result, side, privileged=True)
            seen.append(observation)
            ours = scripted.act(observation)
            theirs = rnd.act(observe_team(result, other_team(side), privileged=False))
            result = match.step(*((ours, theirs) if side == "blue" else (theirs, ours)))
        out.append(seen)
    return out


def per_step_us(make: Callable[[], Team], matches: list[list[TeamObservation]], size: int) -> float:
    """CPU microseconds per match and step of one act_batch call for `size` matches (row i
    replays recorded match i mod len(matches))."""
    team = make()
    team.reset_batch(list(range(size)))
    feeds = [matches[i % len(matches)] for i in range(size)]
    steps = min(len(f) for f in feeds)
    start = time.process_time()
    for k in range(steps):
        team.act_batch([feed[k] for feed in feeds])
    return (time.process_time() - start) / steps / size * 1e6


def cpu_per_match(scripted: Team | None, *, size: int, steps: int) -> float:
    """CPU seconds per match of a lockstep batch of `size` scripted-vs-random matches
    (still-vs-random when `scripted` is None)."""
    teams = [scripted if scripted is not None else StillTeam(), RandomTeam()]
    fixtures = [Fixture(i % 2, 1 - i % 2, i) for i in range(size)]
    start = time.process_time()
    reports = play_matches(teams, fixtures, cfg=config(steps), record=True)
    assert all(r.steps == steps and r.forfeited is None for r in reports)
    return (time.process_time() - start) / size


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 10, 32, 128])
    parser.add_argument("--steps", type=int, default=2000, help="match length for part 2")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--parts", type=int, nargs="+", default=[1, 2], choices=[1, 2])
    args = parser.parse_args()

    def best(fn: Callable[..., float], *fn_args: object, **kwargs: object) -> float:
        return min(fn(*fn_args, **kwargs) for _ in range(args.repeats))

    if 1 in args.parts:
        matches = recorded_matches(8, 300)
        print("1. scripted team, CPU us per match and step")
        print(f"{'B':>5}" + "".join(f"{name:>20}" for name in VARIANTS))
        for size in args.sizes:
            # the variants take turns, so that a slow spell of a shared machine hits them all
            runs = [
                [per_step_us(make, matches, size) for make in VARIANTS.values()]
                for _ in range(args.repeats)
            ]
            print(f"{size:>5}" + "".join(f"{min(us):>20.1f}" for us in zip(*runs, strict=True)))

    if 2 in args.parts:
        print(f"2. CPU s per {args.steps}-step match vs random, lockstep batch of 10")
        floor = best(cpu_per_match, None, size=10, steps=args.steps)
        for name, make in VARIANTS.items():
            cpu = best(lambda make=make: cpu_per_match(make(), size=10, steps=args.steps))
            print(f"   scripted, {name:<18} {cpu:.3f} s (the team: {cpu - floor:.3f} s)")
        print(f"   still (the floor)           {floor:.3f} s")


if __name__ == "__main__":
    main()
