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

`share(admit, on_end)` plays several tournaments side by side on one executor (the worker
daemon's way): each free worker gets a batch of the owner served least recently, so users'
tournaments take turns batch by batch, however many matches each planned (`FairShare`).
A cancelled tournament's batches in flight are stopped within `CANCEL_CHECK_S` or so (the
executor terminates their worker or cancels their task) and nothing of them is recorded:
their matches stay pending in the cancelled tournament.

A ladder (`league.ladder`) is played in the gaps: a batch is claimed from it only when no
other tournament in play has one to claim, and it takes no owner's turn. When nothing of it
is left to claim, the runner plans its next pairs (`LADDER_BATCHES_PER_WORKER` batches for
each worker, the pairs in flight counted as planned), up to `ladder_rounds` times a run; it
never finishes: a ladder with fewer than two players to plan for (or out of rounds, or
stopped) goes back to pending once nothing of it is in flight, for the next worker.
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import logging
import math
import time
from collections.abc import Callable, Collection, Iterable, Sequence
from pathlib import Path
from typing import TypeVar

from sqlalchemy import func, select, update
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session

from league import store
from league.db import Database
from league.executors import Executor
from league.jobs import MatchJob, MatchOutcome
from league.ladder import extend as extend_ladder
from league.models import Tournament
from league.schedule import LADDER, TournamentConfig, plan_sprt_pairs

log = logging.getLogger(__name__)

OPEN_STATUSES = ("pending", "running")
DEFAULT_LEASE_S = 3600.0  # a claim older than this is taken to be dead, wherever its runner
DB_ATTEMPTS = 3  # tries of each database step; each waits out the busy timeout (SQLite: 30 s)
DB_BACKOFF_S = 1.0  # pause before the second try, doubled before each further one
LADDER_BATCHES_PER_WORKER = 2  # a ladder plans this many batches (of one pair) per worker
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
EndCallback = Callable[[int, "Tournament | Exception"], None]
"""Told of each tournament a `share` stops playing: its final row, or what broke it."""
CANCELLED_LOOK_S = 0.5  # between looks at the open tournaments' status while batches play


class TournamentError(RuntimeError):
    """A tournament that cannot be run (unknown id, bad stored config)."""


class RunInterrupted(RuntimeError):
    """A run that stopped because a result could not be recorded (the database refused, the
    disk is full); nothing recorded is lost and running the tournament again resumes it."""


class FairShare:
    """Whose batch is next: the owner (a tournament's creator) served least recently, one
    never served first (ties: the owner of the oldest tournament); then, among that owner's
    tournaments, the one served least recently. So owners take turns batch by batch, and a
    user's several tournaments share that user's turn."""

    def __init__(self) -> None:
        self._turns = itertools.count()
        self._owner_served: dict[str | None, int] = {}
        self._served: dict[int, int] = {}

    def order(self, candidates: Iterable[tuple[int, str | None]]) -> list[int]:
        """The (tournament id, owner) candidates' ids, in the order they get a batch."""

        def turn(candidate: tuple[int, str | None]) -> tuple[int, int, int]:
            tid, owner = candidate
            return self._owner_served.get(owner, -1), self._served.get(tid, -1), tid

        return [tid for tid, _ in sorted(candidates, key=turn)]

    def served(self, tournament_id: int, owner: str | None) -> None:
        turn = next(self._turns)
        self._owner_served[owner] = turn
        self._served[tournament_id] = turn


@dataclasses.dataclass(eq=False)
class _Open:
    """A tournament being played: what the runner knows of it between batches."""

    tournament_id: int
    config: TournamentConfig
    owner: str | None
    rounds_left: int | None = None  # a ladder's plannings left in this run (None: no end)
    in_flight: int = 0  # batches claimed and not yet answered
    drained: bool = False  # nothing was pending at its last claim
    recorded: int = 0
    started_s: float = dataclasses.field(default_factory=time.perf_counter)

    @property
    def ladder(self) -> bool:
        return self.config.format == LADDER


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
        fair: FairShare | None = None,
        ladder_rounds: int | None = None,
    ) -> None:
        if batch_size < 1:
            raise ValueError("batch_size must be at least 1")
        if ladder_rounds is not None and ladder_rounds < 0:
            raise ValueError("ladder_rounds must be at least 0 (or None)")
        self.db = db
        self.executor = executor
        self.data_dir = Path(data_dir)
        self.batch_size = batch_size
        self.lease_s = lease_s
        self.progress = progress
        # asked before each claim: True stops claiming, the batches in flight still finish and
        # the tournament is left resumable (its unclaimed matches pending)
        self.should_stop = should_stop or (lambda: False)
        self.fair = fair or FairShare()  # a daemon passes its own, kept between shares
        # how many times a run plans a ladder's next pairs (None: until it is stopped)
        self.ladder_rounds = ladder_rounds
        self.runner_id = store.new_runner_id()
        self._play: _Play | None = None

    @property
    def open_ids(self) -> list[int]:
        """The tournaments the current (or last) run or share was playing when it ended."""
        return [] if self._play is None else list(self._play.open)

    def run(self, tournament_id: int, *, retry_failed: bool = False) -> Tournament:
        """Play the tournament to its end (or until it is cancelled); returns its final row.
        With `retry_failed`, its failed matches are played again (a finished tournament is
        reopened for them).

        Raises:
            TournamentError: The tournament cannot be run (unknown, or a bad stored config).
            RunInterrupted: A result could not be recorded (see the module docstring).
        """
        ended: dict[int, Tournament | Exception] = {}
        self.runner_id = store.new_runner_id()  # one per run: an ended run's claims are dead
        self._play = play = _Play(self, admit=None, on_end=ended.__setitem__, isolate=False)
        try:
            opened = self._open(tournament_id, retry_failed=retry_failed)
            if isinstance(opened, Tournament):
                return opened
            play.open[tournament_id] = opened
            play.play()
        except (OperationalError, store.RecordingError) as err:
            raise RunInterrupted(_interrupted(tournament_id, err)) from err
        finally:
            self._release_claims()
        result = ended[tournament_id]
        if isinstance(result, Exception):
            raise result
        return result

    def share(self, admit: Callable[[Collection[int]], Sequence[int]], on_end: EndCallback) -> int:
        """Play tournaments side by side, sharing the executor's workers fairly between their
        owners (`FairShare`), until none is left to play or `should_stop`; returns how many
        were taken on.

        `admit(open_ids)` is asked before each claim for the ids of tournaments to take on
        (the daemon: the runnable ones); `on_end(id, result)` is told of each one this stops
        playing: its final row (finished, cancelled, or still running after a stop), or the
        exception that broke it (a `TournamentError`: it cannot be run at all). Errors that
        concern every tournament (the database refused, a disk full: `RunInterrupted`; the
        executor broke) are raised; `open_ids` then says which tournaments were in play.
        """
        self.runner_id = store.new_runner_id()
        self._play = play = _Play(self, admit=admit, on_end=on_end, isolate=True)
        try:
            play.play()
        except (OperationalError, store.RecordingError) as err:
            ids = ", ".join(map(str, play.open)) or "?"
            raise RunInterrupted(_interrupted(ids, err)) from err
        finally:
            self._release_claims()
        return play.admitted

    # --- one tournament's steps --------------------------------------------------------------
    def _open(self, tournament_id: int, *, retry_failed: bool = False) -> _Open | Tournament:
        """Take a tournament on: an `_Open` to play, or its row if it has ended already."""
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
            rounds = self.ladder_rounds if config.format == LADDER else None
            return _Open(tournament_id, config, tournament.created_by, rounds_left=rounds)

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
            tournament = session.get(Tournament, tournament_id)
            return tournament is None or tournament.status == "cancelled"

    def _report(self, run: _Open) -> None:
        elapsed = time.perf_counter() - run.started_s
        rate = run.recorded / elapsed if elapsed > 0 and run.recorded else None
        with self.db.session() as session:
            session.execute(
                update(Tournament)
                .where(Tournament.id == run.tournament_id)
                .values(matches_per_s=rate)
            )
            t = session.get(Tournament, run.tournament_id)
            progress = Progress(run.tournament_id, t.planned, t.finished, t.failed, rate)
        if self.progress is not None:
            self.progress(progress)

    def _row(self, tournament_id: int) -> Tournament:
        with self.db.session() as session:
            return session.get(Tournament, tournament_id)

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

    # --- ladder ------------------------------------------------------------------------------
    def _extend_ladder(self, tournament_id: int) -> int:
        """Plan a ladder's next pairs: a couple of batches for each worker. Returns how many
        pairs (0: fewer than two players, or the ladder ended)."""
        pairs = max(LADDER_BATCHES_PER_WORKER * self.executor.workers, 2)
        with self.db.session() as session:
            return extend_ladder(session, tournament_id, pairs=pairs)

    def _park(self, tournament_id: int) -> Tournament:
        """A ladder this runner stops playing: back to pending (unless another runner holds
        some of its matches), for the next worker; its row."""
        with self.db.session() as session:
            store.requeue(session, tournament_id, self.runner_id)
            return session.get(Tournament, tournament_id)

    def _finish(self, tournament_id: int, config: TournamentConfig) -> Tournament:
        with self.db.session() as session:
            counts = store.count_matches(session, tournament_id)
            tournament = session.get(Tournament, tournament_id)
            if tournament.status == "cancelled":
                store.release_claims(session, self.runner_id, tournament_id=tournament_id)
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


class _Play:
    """The tournaments one `run` or `share` plays, and the batch source it hands the
    executor: each pull claims the next batch in `FairShare` order, and `cancelled(jobs)`
    tells the executor which batches in flight to stop."""

    def __init__(
        self,
        runner: TournamentRunner,
        *,
        admit: Callable[[Collection[int]], Sequence[int]] | None,
        on_end: EndCallback,
        isolate: bool,
    ) -> None:
        self.runner = runner
        self.admit = admit
        self.on_end = on_end
        self.isolate = isolate  # a tournament's own error ends it alone (share), or the run
        self.open: dict[int, _Open] = {}
        self.admitted = 0
        self.claims = 0
        self.batch_of: dict[int, int] = {}  # match id in flight -> its tournament's id
        self.cancelled_ids: set[int] = set()
        self.looked_s = -math.inf

    def play(self) -> None:
        """Rounds of the executor (one `run` each) until nothing is left to claim."""
        runner = self.runner
        while True:
            claims = self.claims
            # closed at once on an error, so the executor stops the batches in flight
            with contextlib.closing(runner.executor.run(self)) as results:
                for outcomes in results:
                    self.record(outcomes)
            # every batch has been answered now; an sprt that planned another round after
            # the source ran dry is still open, so another round plays it
            idle = self.claims == claims  # an executor that took nothing: do not spin
            for run in list(self.open.values()):
                run.in_flight = 0
                if runner.should_stop() or idle:
                    tid = run.tournament_id
                    self.end(run, runner._park(tid) if run.ladder else runner._row(tid))
                elif run.drained:
                    self.settle(run)
            if not self.open:
                return

    # --- the executor's batch source ---------------------------------------------------------
    def __iter__(self) -> _Play:
        return self

    def __next__(self) -> list[MatchJob]:
        runner = self.runner
        while not runner.should_stop():
            self.take_on()
            self.look(every_s=0.0)
            claimable = [
                run
                for run in self.open.values()
                if not run.drained and run.tournament_id not in self.cancelled_ids
            ]
            # the tournaments first, in fair order; a ladder only when none has a batch
            order = runner.fair.order((r.tournament_id, r.owner) for r in claimable if not r.ladder)
            order += sorted(r.tournament_id for r in claimable if r.ladder)
            if not order:
                break
            for tid in order:
                run = self.open[tid]
                jobs = runner._retrying(runner._claim, tid)
                if jobs:
                    if not run.ladder:  # the league's ladder takes no owner's turn
                        runner.fair.served(tid, run.owner)
                    self.claims += 1
                    run.in_flight += 1
                    self.batch_of.update((job.match_id, tid) for job in jobs)
                    return jobs
                if run.ladder and self.plan_ladder(run):
                    break  # its next pairs are planned (or it broke off): look again
                run.drained = True
                if run.in_flight == 0:
                    self.settle(run)  # it ends, or an sprt plans more: look again
                    break
        playing = any(run.in_flight for run in self.open.values())
        if self.admit is not None and playing and not runner.should_stop():
            # nothing to claim now, but a tournament may come in while those play: the
            # executor asks again soon instead of leaving its idle workers idle
            return []
        raise StopIteration

    def cancelled(self, jobs: list[MatchJob]) -> bool:
        """Whether a batch in flight belongs to a cancelled tournament; True means the
        executor stops it now and answers nothing for it (see `Executor`)."""
        tid = self.batch_of.get(jobs[0].match_id) if jobs else None
        if tid is None or tid not in self.open:
            return False
        try:
            self.look(every_s=CANCELLED_LOOK_S)
        except OperationalError as err:  # looked at again at the next check
            log.warning("cannot look for cancelled tournaments (%s)", err.orig)
            return False
        if tid not in self.cancelled_ids:
            return False
        log.info("tournament %d cancelled: its batch in flight is stopped, not recorded", tid)
        for job in jobs:
            self.batch_of.pop(job.match_id, None)
        run = self.open[tid]
        run.in_flight -= 1
        if run.in_flight == 0:
            self.settle(run)  # its claims released: those matches stay pending
        return True

    # --- steps -------------------------------------------------------------------------------
    def take_on(self) -> None:
        """Open the tournaments `admit` names (the daemon's runnable ones)."""
        if self.admit is None:
            return
        try:
            ids = [tid for tid in self.admit(set(self.open)) if tid not in self.open]
        except Exception:  # the database unreachable, say: the next claim asks again
            log.exception("cannot look for tournaments to run")
            return
        for tid in ids:
            self.admitted += 1
            log.info("tournament %d: running", tid)
            try:
                opened = self.runner._open(tid)
            except Exception as err:
                self.on_end(tid, err)
                continue
            if isinstance(opened, Tournament):
                self.on_end(tid, opened)
            else:
                self.open[tid] = opened

    def look(self, *, every_s: float) -> None:
        """Read which open tournaments are cancelled, unless done within `every_s`."""
        now = time.monotonic()
        if now < self.looked_s + every_s or not self.open:
            return
        self.looked_s = now
        with self.runner.db.session() as session:
            live = set(
                session.scalars(
                    select(Tournament.id).where(
                        Tournament.id.in_(list(self.open)), Tournament.status != "cancelled"
                    )
                )
            )
        self.cancelled_ids = set(self.open) - live
        for tid in self.cancelled_ids & set(self.open):
            if self.open[tid].in_flight == 0:
                self.settle(self.open[tid])

    def record(self, outcomes: list[MatchOutcome]) -> None:
        """Record one batch's outcomes; settle its tournament once nothing of it is left."""
        if not outcomes:
            return
        runner = self.runner
        tid = self.batch_of.get(outcomes[0].match_id)
        for outcome in outcomes:
            self.batch_of.pop(outcome.match_id, None)
            recorded = runner._retrying(
                store.record_outcome,
                runner.db,
                outcome,
                runner_id=runner.runner_id,
                data_dir=runner.data_dir,
            )
            if not recorded:
                log.warning("match %d: claim lost, result dropped", outcome.match_id)
            if tid in self.open:
                self.open[tid].recorded += int(recorded)
        run = self.open.get(tid) if tid is not None else None
        if run is None:
            return
        run.in_flight -= 1
        runner._retrying(runner._report, run)
        if run.in_flight == 0 and (run.drained or runner._cancelled(run.tournament_id)):
            self.settle(run)

    def plan_ladder(self, run: _Open) -> bool:
        """Plan a ladder's next pairs, if it has rounds left in this run; True if it did, or
        if planning broke the ladder off with nothing of it in flight (then it has ended):
        either way, look again."""
        if run.rounds_left == 0:
            return False
        runner = self.runner
        try:
            planned = runner._retrying(runner._extend_ladder, run.tournament_id)
        except (OperationalError, store.RecordingError):
            raise  # every tournament's problem: the run stops
        except Exception as err:
            if not self.isolate:
                raise
            log.exception("ladder %d: its next pairs could not be planned", run.tournament_id)
            if run.in_flight:  # its batches in flight are recorded first; then one more try
                return False
            self.end(run, err)
            return True
        if not planned:
            return False
        if run.rounds_left is not None:
            run.rounds_left -= 1
        log.debug("ladder %d: %d pairs planned", run.tournament_id, planned)
        return True

    def settle(self, run: _Open) -> None:
        """A tournament with nothing in flight and nothing pending (or cancelled): plan an
        sprt's next round or a ladder's next pairs, or end it (a ladder goes back to
        pending: it never finishes)."""
        runner, tid = self.runner, run.tournament_id
        try:
            if run.ladder:
                if runner._cancelled(tid):
                    return self.end(run, runner._finish(tid, run.config))
                if not runner.should_stop() and self.plan_ladder(run):
                    run.drained = False  # (or it broke off, and has ended)
                    return None
                return self.end(run, runner._park(tid))
            if run.config.format == "sprt" and not runner._cancelled(tid):
                if runner.should_stop():
                    return self.end(run, runner._row(tid))
                if runner._extend_sprt(tid, run.config):
                    run.drained = False
                    return None
            return self.end(run, runner._finish(tid, run.config))
        except (OperationalError, store.RecordingError):
            raise  # every tournament's problem: the run stops
        except Exception as err:
            if not self.isolate:
                raise
            log.exception("tournament %d broke off", tid)
            return self.end(run, err)

    def end(self, run: _Open, result: Tournament | Exception) -> None:
        del self.open[run.tournament_id]
        self.cancelled_ids.discard(run.tournament_id)
        self.on_end(run.tournament_id, result)


def _interrupted(tournament_id: int | str, err: Exception) -> str:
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
