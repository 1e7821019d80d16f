"""Writing a match's Rerun replay: .rrd size and write time for one full match-mode match.

    .venv/bin/python bench/replay_speed.py [--seed 0] [--repeats 3]

Plays scripted (blue) against random (yellow), 2000 steps in match mode, with the trajectory
recorded, then times `arena.replay.write_rrd` (field, bodies, trails, events and stats) as the
best of `--repeats` writes. The first write also pays for importing the Rerun SDK, so it is
reported on its own. Targets: under 5 MB and under 2 s.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from agents.play import play_match
from agents.registry import make_builtin
from arena.config import ArenaConfig, Mode
from arena.replay import write_rrd

TARGET_MB = 5.0
TARGET_S = 2.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    cfg = ArenaConfig(mode=Mode.MATCH)
    report = play_match(
        make_builtin("scripted"), make_builtin("random"), cfg=cfg, seed=args.seed, record=True
    )
    assert report.trajectory is not None
    print(
        f"match: {report.steps} steps, score {report.score[0]}-{report.score[1]}, "
        f"{len(report.events)} events"
    )
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "match.rrd"
        for _ in range(max(args.repeats, 1)):
            started = time.perf_counter()
            write_rrd(path, report.trajectory, report.events, cfg)
            times.append(time.perf_counter() - started)
        size_mb = path.stat().st_size / 1e6
    best = min(times)
    print(f"first write (with the SDK import): {times[0]:.3f} s")
    size_ok, time_ok = _verdict(size_mb, TARGET_MB), _verdict(best, TARGET_S)
    print(f"rrd size:   {size_mb:.2f} MB  (target < {TARGET_MB:g} MB)  {size_ok}")
    print(f"write time: {best:.3f} s  best of {len(times)}  (target < {TARGET_S:g} s)  {time_ok}")


def _verdict(value: float, target: float) -> str:
    return "ok" if value < target else "OVER"


if __name__ == "__main__":
    main()
