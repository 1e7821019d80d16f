"""The tournament worker: plays the tournaments that the web service (or anyone) stores.

`TournamentDaemon.run()` picks up tournaments with status `pending` and plays them side by
side with a `TournamentRunner` on one executor, local worker processes or a Ray cluster (it
lives as long as the worker, so a new tournament starts at once): the workers are shared
fairly between the tournaments' owners, round-robin by batch (`runner.FairShare`), so one
user's 20,000 matches delay another user's tournament by one batch at most, not until they
end. A tournament that becomes runnable while others play is taken on at the next claim;
when nothing is pending it polls the database every `poll_s` seconds. It also resumes a
`running` tournament whose runner is gone: one with a match claimed by a dead runner
(`store.claim_is_dead`, whose claims the runner releases), or one holding no claims at all
and untouched for `orphan_after_s` (a runner that died before its first claim; a live one
claims within the executor's start-up limit).

- **Cancelled** (status set by the API): the runner looks before every claim and, while
  batches play, every second or so: the tournament's batches in flight are stopped (their
  worker terminated, their Ray task cancelled) and nothing of them is recorded; what was
  played before stays, and the other tournaments' batches go on.
- **Stop** (`stop()`, from SIGTERM or SIGINT in `vsss worker`): no new batch is claimed, the
  batches in flight finish and are recorded, and the tournaments go back to `pending`, so
  the next worker resumes them. A second signal abandons the batches in flight; their claims
  are released the same way.
- **Boards**: a `league.boards.BoardKeeper` thread refits the stored leaderboards while
  matches are recorded (every few seconds at most; the web service only reads them), and a
  run with `once` leaves them all final (bootstrap intervals).
- **The ladder** (`league.ladder`): with `ladder` (the default) the worker makes the default
  ladder (match / standard) when it starts, if there is none, and plays every ladder in the
  gaps between the tournaments' batches (`league.runner`): tournaments first, then the
  ladder, which never ends. A ladder with fewer than two players is not taken on, so a
  waiting ladder costs one look per poll; it is taken on again once two agents can play
  (a new upload, say). With `once`, a ladder plans its next pairs once and then stops.
  `ladder=False` leaves every ladder out.
- **Errors** in one tournament never end the worker: one that cannot be run at all (a stored
  config that no longer reads) is marked `failed`; any other error is logged, the tournament
  goes back to `pending`, and this worker retries it after `retry_s` (an error that concerns
  every tournament, a database that refuses, puts all those in play back to `pending`).
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import logging
import os
import time
from collections.abc import Collection
from pathlib import Path
from typing import Self

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from league import store
from league.boards import BoardKeeper
from league.db import Database
from league.executors import Executor, make_executor
from league.ladder import ensure_ladder, playable
from league.models import Match, Tournament
from league.runner import (
    DEFAULT_LEASE_S,
    FairShare,
    ProgressCallback,
    RunInterrupted,
    TournamentError,
    TournamentRunner,
)
from league.schedule import LADDER

log = logging.getLogger(__name__)

DEFAULT_POLL_S = 1.0
# a live runner claims its first batch within the executor's 120 s start-up limit
ORPHAN_AFTER_S = 180.0
RETRY_S = 60.0
IDLE_SLICE_S = 0.1


@dataclasses.dataclass(frozen=True, slots=True)
class RunResult:
    """What one tournament run ended as: its status, or "error" for a run that broke off."""

    tournament_id: int
    status: str
    finished: int
    planned: int


def runnable_tournaments(
    session: Session,
    *,
    lease_s: float = DEFAULT_LEASE_S,
    orphan_after_s: float = ORPHAN_AFTER_S,
    exclude: Collection[int] = (),
    ladders: bool = True,
) -> list[int]:
    """Ids of the tournaments a worker should run now, oldest first: every pending one, and
    every running one whose runner is gone (see the module docstring), but those in
    `exclude` (the ones it plays already). A ladder only with `ladders`, and only when it
    has something to play (`league.ladder.playable`)."""
    rows = session.scalars(
        select(Tournament)
        .where(Tournament.status.in_(("pending", "running")))
        .order_by(Tournament.created_at, Tournament.id)
    )
    out = []
    for t in rows:
        if t.id in exclude or (t.format == LADDER and not ladders):
            continue
        if t.status != "pending" and not _orphaned(session, t, lease_s, orphan_after_s):
            continue
        if t.format == LADDER and not playable(session, t):
            continue  # waiting for players: not a loop of takes that play nothing
        out.append(t.id)
    return out


def _orphaned(session: Session, tournament: Tournament, lease_s: float, idle_s: float) -> bool:
    claims = session.execute(
        select(Match.claimed_by, Match.claimed_at).where(
            Match.tournament_id == tournament.id, Match.status == "running"
        )
    ).all()
    if claims:
        return all(store.claim_is_dead(by, at, lease_s=lease_s) for by, at in claims)
    touched = max((t for t in (tournament.updated_at, tournament.started_at) if t), default=None)
    if touched is None:
        return True
    if touched.tzinfo is None:
        touched = touched.replace(tzinfo=dt.UTC)  # SQLite drops the zone
    return touched < store.utcnow() - dt.timedelta(seconds=idle_s)


class TournamentDaemon:
    """Runs stored tournaments, sharing its workers between them (see the module
    docstring); closes its executor on `close()` or when used as a context manager.

    It plays on `executor` if given, else on one it makes with `make_executor(executor_kind,
    workers=workers, address=address)`: "local" worker processes, or "ray" tasks on the
    cluster at `address` (None: a local Ray instance), `workers` batches in flight.
    """

    def __init__(
        self,
        db: Database,
        *,
        data_dir: Path,
        workers: int | None = None,
        executor: Executor | None = None,
        executor_kind: str = "local",
        address: str | None = None,
        poll_s: float = DEFAULT_POLL_S,
        batch_size: int = 10,
        lease_s: float = DEFAULT_LEASE_S,
        orphan_after_s: float = ORPHAN_AFTER_S,
        retry_s: float = RETRY_S,
        exit_with_parent: bool = False,
        progress: ProgressCallback | None = None,
        boards: bool = True,
        ladder: bool = True,
    ) -> None:
        if poll_s <= 0:
            raise ValueError(f"poll_s must be positive, got {poll_s}")
        if executor is not None and (executor_kind != "local" or address is not None):
            raise ValueError("pass an executor, or the kind and address of one to make, not both")
        self.db = db
        self.data_dir = Path(data_dir)
        self.poll_s = poll_s
        self.batch_size = batch_size
        self.lease_s = lease_s
        self.orphan_after_s = orphan_after_s
        self.retry_s = retry_s
        self.progress = progress
        self.ladder = ladder  # make the default ladder and play the ladders in the gaps
        # the stored leaderboards, kept in step with the matches this worker records
        self.keeper = BoardKeeper(db) if boards else None
        self._stop = False  # a plain flag: an Event's lock is not safe in a signal handler
        # started by `vsss serve`: a worker whose parent is gone stops (it would serve nobody)
        self._parent = os.getppid() if exit_with_parent else None
        self._retry_at: dict[int, float] = {}
        self._fair = FairShare()  # whose turn it is, kept from one share to the next
        # made last, so that no error here leaves a pool running or a Ray connection open
        self.executor = executor or make_executor(executor_kind, workers=workers, address=address)

    # --- control ---------------------------------------------------------------------------
    def stop(self) -> None:
        """Claim no more batches; `run` returns once the batches in flight are recorded.
        Safe to call from a signal handler."""
        self._stop = True

    @property
    def stopping(self) -> bool:
        if self._parent is not None and os.getppid() != self._parent:
            if not self._stop:
                log.warning("the parent process is gone: stopping")
            self._stop = True
        return self._stop

    def close(self) -> None:
        self.executor.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # --- the loop ----------------------------------------------------------------------------
    def run(self, *, once: bool = False) -> list[RunResult]:
        """Run tournaments until stopped; with `once`, run each tournament that is runnable
        now (and any that becomes so meanwhile) once, then return. Returns what was run, in
        the order the tournaments ended."""
        results: list[RunResult] = []
        log.info(
            "tournament worker started (%s, %d batches at a time)",
            type(self.executor).__name__,
            self.executor.workers,
        )
        if self.ladder:
            self._ensure_ladder()
        if self.keeper is not None:
            self.keeper.start()
        try:
            self._loop(results, once=once)
        finally:
            if self.keeper is not None:
                # a run with `once` leaves every board final; a stopped worker leaves at once
                self.keeper.stop(final=once)
        log.info("tournament worker stopped")
        return results

    def _loop(self, results: list[RunResult], *, once: bool) -> None:
        tried: set[int] = set()
        while not self.stopping:
            try:
                skip = tried if once else set()
                if self._runnable(skip, ()) and self._share(results, tried if once else None):
                    continue
            except Exception:  # the database unreachable, say: the next poll tries again
                log.exception("tournament worker: error between tournaments")
            if once:
                break
            self._idle()

    def _ensure_ladder(self) -> None:
        """Make the default ladder if there is none (an error is logged: the worker plays
        the tournaments all the same)."""
        try:
            with self.db.session() as session:
                ladder = ensure_ladder(session)
                log.info("ladder %d (%s): %s", ladder.id, ladder.ladder_key, ladder.status)
        except Exception:
            log.exception("tournament worker: the default ladder could not be made")

    def _idle(self) -> None:
        """Sleep `poll_s`, in short slices so that a stop is seen at once."""
        until = time.monotonic() + self.poll_s
        while not self.stopping and (left := until - time.monotonic()) > 0:
            time.sleep(min(left, IDLE_SLICE_S))

    def _runnable(self, skip: Collection[int], playing: Collection[int]) -> list[int]:
        """The runnable tournaments not in `skip` nor `playing`, nor waiting for a retry."""
        now = time.monotonic()
        with self.db.session() as session:
            ids = runnable_tournaments(
                session, lease_s=self.lease_s, orphan_after_s=self.orphan_after_s,
                exclude=playing, ladders=self.ladder,
            )  # fmt: skip
        return [t for t in ids if t not in skip and self._retry_at.get(t, 0.0) <= now]

    def _share(self, results: list[RunResult], tried: set[int] | None) -> int:
        """Play every runnable tournament side by side (and those that become runnable
        meanwhile) until none is left; append a result per tournament as it ends. Returns
        how many were taken on."""
        runner = TournamentRunner(
            self.db,
            self.executor,
            data_dir=self.data_dir,
            batch_size=self.batch_size,
            lease_s=self.lease_s,
            progress=self.progress,
            should_stop=lambda: self.stopping,
            fair=self._fair,
            ladder_rounds=None if tried is None else 1,  # `once`: one planning of the ladder
        )
        started: dict[int, float] = {}

        def admit(playing: Collection[int]) -> list[int]:
            if self.stopping:
                return []
            ids = self._runnable(tried or (), playing)
            for tid in ids:
                started[tid] = time.perf_counter()
                if tried is not None:
                    tried.add(tid)
            return ids

        def on_end(tid: int, result: Tournament | Exception) -> None:
            results.append(self._ended(tid, result, runner.runner_id, started.get(tid)))

        try:
            return runner.share(admit, on_end)
        except RunInterrupted as err:  # a known stop (database refused, disk full): one line
            log.error("%s; retried in %.0f s", err, self.retry_s)
            results.extend(self._broke_off(runner))
        except Exception:
            log.exception(
                "tournaments %s: the run broke off; back to pending, retried in %.0f s",
                ", ".join(map(str, runner.open_ids)),
                self.retry_s,
            )
            results.extend(self._broke_off(runner))
        except BaseException:  # a second signal: abandon the batches in flight
            for tid in runner.open_ids:
                self._requeue(tid, runner.runner_id)
            raise
        return len(started)

    def _broke_off(self, runner: TournamentRunner) -> list[RunResult]:
        retry_at = time.monotonic() + self.retry_s
        ended = []
        for tid in runner.open_ids:
            self._retry_at[tid] = retry_at
            ended.append(self._requeue(tid, runner.runner_id, status="error"))
        return ended

    def _ended(
        self, tid: int, result: Tournament | Exception, runner_id: str, started: float | None
    ) -> RunResult:
        """What a tournament that the runner stopped playing ends as (see the docstring)."""
        if isinstance(result, TournamentError):
            log.error("tournament %d cannot be run, marked failed: %s", tid, result)
            return self._mark_failed(tid)
        if isinstance(result, Exception):
            log.error("tournament %d: the run broke off (%s); back to pending, retried in "
                      "%.0f s", tid, result, self.retry_s)  # fmt: skip
            self._retry_at[tid] = time.monotonic() + self.retry_s
            return self._requeue(tid, runner_id, status="error")
        self._retry_at.pop(tid, None)
        if result.status == "running" and self.stopping:
            ended = self._requeue(tid, runner_id)
            log.info("tournament %d: stopped after %d matches, back to pending",
                     tid, ended.finished)  # fmt: skip
            return ended
        if result.format == LADDER and result.status == "pending":
            log.info("ladder %d: paused after %d matches (a run with `once` played its one "
                     "planning, fewer than two players are left, or the worker is stopping)",
                     tid, result.finished)  # fmt: skip
            return RunResult(tid, result.status, result.finished, result.planned)
        log.info(
            "tournament %d: %s, %d/%d matches (%d failed) in %.1f s",
            tid,
            result.status,
            result.finished,
            result.planned,
            result.failed,
            time.perf_counter() - (started or time.perf_counter()),
        )
        return RunResult(tid, result.status, result.finished, result.planned)

    def _requeue(self, tournament_id: int, runner_id: str, *, status: str = "") -> RunResult:
        """Release this runner's claims and, unless another runner holds some, put a running
        tournament back to pending (a cancelled one stays cancelled)."""
        with self.db.session() as session:
            store.requeue(session, tournament_id, runner_id)
            return self._result(session, tournament_id, status)

    def _mark_failed(self, tournament_id: int) -> RunResult:
        with self.db.session() as session:
            session.execute(
                update(Tournament)
                .where(
                    Tournament.id == tournament_id, Tournament.status.in_(("pending", "running"))
                )
                .values(status="failed", updated_at=store.utcnow())
            )
            return self._result(session, tournament_id, "")

    @staticmethod
    def _result(session: Session, tournament_id: int, status: str) -> RunResult:
        t = session.get(Tournament, tournament_id)
        if t is None:  # deleted meanwhile
            return RunResult(tournament_id, status or "gone", 0, 0)
        return RunResult(tournament_id, status or t.status, t.finished, t.planned)
