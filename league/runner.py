"""The tournament runner: claim pending matches, have an executor play them, record results.

`TournamentRunner.run(id)` can be killed at any moment (SIGKILL included) and started again:
it releases the claims its dead predecessor left, plays what is still pending, and finishes
with exactly the planned matches (see league/store.py for the invariants). An sprt match-up is
played in rounds of pairs; after each round the sequential test decides whether to go on.

A database that refuses a write (locked by another writer past its busy timeout, or gone) is
tried again `DB_ATTEMPTS` times; if it still refuses, or a trajectory cannot be written (a full
disk), the run stops with `RunInterrupted`: what was recorded stays, the matches in flight go
back to pending, and running the tournament again resumes it. `run(id, retry_failed=True)`
plays a tournament's failed matches again (a bundle restored, say).
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TypeVar

from sqlalchemy import func, update
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session

from league import store
from league.db import Database
from league.executors import Executor
from league.jobs import MatchJob
from league.models import Tournament
from league.schedule import TournamentConfig, plan_sprt_pairs

log = logging.getLogger(__name__)

OPEN_STATUSES = ("pending", "running")
DEFAULT_LEASE_S = 3600.0  # a claim older than this is taken to be dead, wherever its runner
DB_ATTEMPTS = 3  # tries of each database step; each waits out the busy timeout (SQLite: 30 s)
DB_BACKOFF_S = 1.0  # pause before the second try, doubled before each further one
T = TypeVar("T")


@dataclasses.dataclass(frozen=True, slots=True)
class Progress:
    tournament_id: int
    planned: int
    finished: int
    failed: int
    matches_per_s: float | None  # matches per second in this run

    @property
    def eta_s(self) -> float | None:
        if not self.matches_per_s:
            return None
        return max(self.planned - self.finished, 0) / self.matches_per_s


ProgressCallback = Callable[[Progress], None]


class TournamentError(RuntimeError):
    """A tournament that cannot be run (unknown id, bad stored config)."""


class RunInterrupted(RuntimeError):
    """A run that stopped because a result could not be recorded (the database refused, the
    disk is full); nothing recorded is lost and running the tournament again resumes it."""


class TournamentRunner:
    def __init__(
        self,
        db: Database,
        executor: Executor,
        *,
        data_dir: Path,
        batch_size: int = 10,
        lease_s: float = DEFAULT_LEASE_S,
        progress: ProgressCallback | None = None,
        should_stop: Callable[[], bool] | None = None,
    ) -> None:
        if batch_size < 1:
            raise ValueError("batch_size must be at least 1")
        self.db = db
        self.executor = executor
        self.data_dir = Path(data_dir)
        self.batch_size = batch_size
        self.lease_s = lease_s
        self.progress = progress
        # asked before each claim: True stops claiming, the batches in flight still finish and
        # the tournament is left resumable (its unclaimed matches pending)
        self.should_stop = should_stop or (lambda: False)
        self.runner_id = store.new_runner_id()

    def run(self, tournament_id: int, *, retry_failed: bool = False) -> Tournament:
        """Play the tournament to its end (or until it is cancelled); returns its final row.
        With `retry_failed`, its failed matches are played again (a finished tournament is
        reopened for them).

        Raises:
            TournamentError: The tournament cannot be run (unknown, or a bad stored config).
            RunInterrupted: A result could not be recorded (see the module docstring).
        """
        self.runner_id = store.new_runner_id()  # one per run: an ended run's claims are dead
        try:
            return self._run(tournament_id, retry_failed=retry_failed)
        except (OperationalError, store.RecordingError) as err:
            raise RunInterrupted(_interrupted(tournament_id, err)) from err
        finally:
            self._release_claims()

    def _run(self, tournament_id: int, *, retry_failed: bool) -> Tournament:
        with self.db.session() as session:
            tournament = session.get(Tournament, tournament_id)
            if tournament is None:
                raise TournamentError(f"no tournament with id {tournament_id}")
            try:
                config = TournamentConfig.from_dict(tournament.config)
            except ValueError as err:
                raise TournamentError(f"tournament {tournament_id}: {err}") from None
            if retry_failed and tournament.status != "cancelled":
                reopened = store.reopen_failed(session, tournament_id)
                if reopened:
                    log.info("%d failed matches to play again", reopened)
                    session.refresh(tournament)
            if tournament.status in ("finished", "cancelled"):
                return tournament
            released = store.release_dead_claims(session, tournament_id, lease_s=self.lease_s)
            if released:
                log.info("released %d matches claimed by a runner that is gone", released)
            # guarded: a runner finishing this tournament meanwhile must not see it reopened
            now = store.utcnow()
            session.execute(
                update(Tournament)
                .where(Tournament.id == tournament_id, Tournament.status.in_(OPEN_STATUSES))
                .values(
                    status="running",
                    started_at=func.coalesce(Tournament.started_at, now),
                    updated_at=now,  # a live runner, even before its first claim
                )
            )
            session.refresh(tournament)
            if tournament.status in ("finished", "cancelled"):
                return tournament
        self._started = time.perf_counter()
        self._recorded = 0
        while True:
            self._play_pending(tournament_id)
            if self._cancelled(tournament_id) or self.should_stop():
                break
            if config.format != "sprt" or not self._extend_sprt(tournament_id, config):
                break
        return self._finish(tournament_id, config)

    # --- one round: everything pending -------------------------------------------------------
    def _play_pending(self, tournament_id: int) -> None:
        # closed at once on an error, so the executor stops the batches in flight
        with contextlib.closing(self.executor.run(self._batches(tournament_id))) as results:
            for outcomes in results:
                for outcome in outcomes:
                    recorded = self._retrying(
                        store.record_outcome,
                        self.db,
                        outcome,
                        runner_id=self.runner_id,
                        data_dir=self.data_dir,
                    )
                    if not recorded:
                        log.warning("match %d: claim lost, result dropped", outcome.match_id)
                    self._recorded += int(recorded)
                self._retrying(self._report, tournament_id)

    def _batches(self, tournament_id: int) -> Iterator[list[MatchJob]]:
        while not self._cancelled(tournament_id) and not self.should_stop():
            jobs = self._retrying(self._claim, tournament_id)
            if not jobs:
                return
            yield jobs

    def _claim(self, tournament_id: int) -> list[MatchJob]:
        with self.db.session() as session:
            size = self.batch_size
            claimed = store.claim_batch(session, tournament_id, self.runner_id, size=size)
            return [store.job_for(m) for m in claimed]

    def _retrying(self, step: Callable[..., T], *args: object, **kwargs: object) -> T:
        """`step(*args, **kwargs)`, tried `DB_ATTEMPTS` times while the database refuses (each
        try is one transaction, rolled back when refused, so trying again is safe)."""
        for attempt in range(1, DB_ATTEMPTS + 1):
            try:
                return step(*args, **kwargs)
            except OperationalError as err:
                if attempt == DB_ATTEMPTS:
                    raise
                pause_s = DB_BACKOFF_S * 2 ** (attempt - 1)
                log.warning("the database refused (%s); trying again in %.0f s", err.orig, pause_s)
                time.sleep(pause_s)
        raise AssertionError("unreachable")

    def _release_claims(self) -> None:
        """Give back what this run still claims (matches in flight when it stopped early)."""
        store.runner_ended(self.runner_id)  # even if the release below is refused
        try:
            with self.db.session() as session:
                released = store.release_claims(session, self.runner_id)
        except OperationalError as err:
            log.warning("claims not released (%s): the next run releases them", err.orig)
            return
        if released:
            log.info("%d matches in flight went back to pending", released)

    def _cancelled(self, tournament_id: int) -> bool:
        with self.db.session() as session:
            return session.get(Tournament, tournament_id).status == "cancelled"

    def _report(self, tournament_id: int) -> None:
        elapsed = time.perf_counter() - self._started
        rate = self._recorded / elapsed if elapsed > 0 and self._recorded else None
        with self.db.session() as session:
            session.execute(
                update(Tournament).where(Tournament.id == tournament_id).values(matches_per_s=rate)
            )
            t = session.get(Tournament, tournament_id)
            progress = Progress(tournament_id, t.planned, t.finished, t.failed, rate)
        if self.progress is not None:
            self.progress(progress)

    # --- sprt --------------------------------------------------------------------------------
    def _extend_sprt(self, tournament_id: int, config: TournamentConfig) -> bool:
        """Plan the next round of pairs unless the test has decided or the cap is reached."""
        with self.db.session() as session:
            decision = sprt_state(session, tournament_id, config)
            if decision["decision"] is not None:
                return False
            tournament = session.get(Tournament, tournament_id)
            next_pair = tournament.planned // 2
            if next_pair >= config.max_pairs:
                return False
            # a round keeps every worker busy with a couple of lockstep batches
            pairs = max(self.executor.workers * self.batch_size, 2)
            store.add_matches(
                session, tournament, plan_sprt_pairs(config, next_pair, pairs), config
            )
        return True

    def _finish(self, tournament_id: int, config: TournamentConfig) -> Tournament:
        with self.db.session() as session:
            counts = store.count_matches(session, tournament_id)
            tournament = session.get(Tournament, tournament_id)
            if tournament.status == "cancelled":
                store.release_claims(session, self.runner_id)
                return tournament
            if counts["pending"] or counts["running"]:
                return tournament  # another runner holds some: it finishes the tournament
            # guarded by the status: of two runners that end at once, one finishes (and rates)
            ended = session.execute(
                update(Tournament)
                .where(Tournament.id == tournament_id, Tournament.status == "running")
                .values(status="finished", finished_at=store.utcnow()),
                execution_options={"synchronize_session": False},
            )
            session.refresh(tournament)
            if ended.rowcount != 1:
                return tournament
            if config.format == "sprt":
                tournament.result = sprt_state(session, tournament_id, config)
            from league.leaderboard import snapshot_ratings

            snapshot_ratings(session, tournament_id=tournament_id)
        return tournament


def _interrupted(tournament_id: int, err: Exception) -> str:
    if isinstance(err, OperationalError):
        cause = f"the database refused a write after {DB_ATTEMPTS} tries ({err.orig})"
    else:
        cause = str(err)
    return (
        f"tournament {tournament_id} stopped: {cause}. Nothing recorded is lost and the "
        "matches in flight will be played again: fix the cause, then run the tournament again"
    )


def sprt_state(session: Session, tournament_id: int, config: TournamentConfig) -> dict:
    """The sequential test over the recorded pairs of an sprt match-up, as a JSON record."""
    from analytics.stats import SprtParams, pentanomial, sprt
    from league.models import Agent
    from league.queries import games_frame

    a, b = (session.get(Agent, agent_id).label for agent_id in config.agents)
    games = games_frame(session, tournament_id=tournament_id)
    params = SprtParams(config.elo0, config.elo1, config.alpha, config.beta)
    counts = pentanomial(games, a, b)
    result = sprt(counts, params)
    numbers = {
        k: getattr(result, k) for k in ("llr", "lower", "upper", "elo", "elo_low", "elo_high")
    }
    return {
        "agent": a,
        "opponent": b,
        "pentanomial": [int(c) for c in counts],
        "decision": result.decision,
        "pairs": int(result.pairs),
        # JSON has no infinity: an interval without data is stored open (None)
        **{k: float(v) if math.isfinite(v) else None for k, v in numbers.items()},
    }
