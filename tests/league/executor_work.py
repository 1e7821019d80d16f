"""Tiny work functions for the executor tests, imported by the executors' worker processes.

Workers name them "executor_work:<function>": pytest puts this folder on sys.path (the tests
have no __init__.py, so it imports test modules by their folder), spawned processes inherit
the parent's sys.path, and the Ray tests hand the folder to Ray's workers in PYTHONPATH.
"""

from __future__ import annotations

import os
import time

from league.jobs import MatchJob, MatchOutcome

HANG, CRASH, RAISE, WRONG_COUNT = -1, -2, -3, -4  # seeds that make `by_seed` misbehave


def echo(jobs: list[MatchJob]) -> list[MatchOutcome]:
    """A full-time outcome per job: score (seed, 0), steps = the worker's pid."""
    return [
        MatchOutcome(match_id=j.match_id, ended="full_time", score=(j.seed, 0), steps=os.getpid())
        for j in jobs
    ]


def slow(jobs: list[MatchJob]) -> list[MatchOutcome]:
    """`echo`, after sleeping 10 ms per unit of each job's seed."""
    time.sleep(sum(0.01 * j.seed for j in jobs))
    return echo(jobs)


def sleep_forever(jobs: list[MatchJob]) -> list[MatchOutcome]:
    while True:
        time.sleep(60)


def crash(jobs: list[MatchJob]) -> list[MatchOutcome]:
    os._exit(3)


def raise_error(jobs: list[MatchJob]) -> list[MatchOutcome]:
    raise ValueError(f"cannot play {len(jobs)} jobs " + "x" * 1000)


def wrong_count(jobs: list[MatchJob]) -> list[MatchOutcome]:
    return echo(jobs)[1:]


def thread_env(jobs: list[MatchJob]) -> list[MatchOutcome]:
    """`echo` with the worker's OMP_NUM_THREADS in `error`."""
    outcomes = echo(jobs)
    return [
        MatchOutcome(match_id=o.match_id, ended=o.ended, error=os.environ.get("OMP_NUM_THREADS"))
        for o in outcomes
    ]


def by_seed(jobs: list[MatchJob]) -> list[MatchOutcome]:
    """Misbehave as the first job's seed says (HANG, CRASH, RAISE, WRONG_COUNT), else `echo`."""
    behaviour = {HANG: sleep_forever, CRASH: crash, RAISE: raise_error, WRONG_COUNT: wrong_count}
    return behaviour.get(jobs[0].seed, echo)(jobs)


def hanging_team(jobs):
    """The real work function, with a built-in team whose act never returns (registered here,
    in the worker process) and a short stall slack, so the watchdog fires within seconds."""
    import league.batch as batch
    from agents.base import BaseTeam
    from agents.registry import BUILTINS

    class Hang(BaseTeam):
        name = "hang"

        def act(self, observation):
            time.sleep(3600)

    BUILTINS["hang"] = (lambda **params: Hang(), "never answers")
    batch.STALL_SLACK_S = 1.0
    return batch.play_batch(jobs)
