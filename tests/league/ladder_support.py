"""Helpers for the ladder tests: an executor that plays batches in this process with drawn
results, and the checks every ladder must pass (its pairs unique, consecutive, colour-swapped
on their seed, each match recorded once)."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable

from sqlalchemy import func, select

from league.db import Database
from league.jobs import MatchJob, MatchOutcome
from league.ladder import ensure_ladder
from league.models import Agent, Match, TeamKpi, Tournament
from league.schedule import TournamentConfig, derive_seed

STRENGTH = {"scripted": 2, "chase": 1, "random": 1, "still": 0}


def drawn(job: MatchJob) -> MatchOutcome:
    """A result that depends on the seed and the two agents alone (stronger ones score more)."""
    blue = STRENGTH.get(job.blue.name, 1) + (job.seed >> 3) % 2
    yellow = STRENGTH.get(job.yellow.name, 1) + (job.seed >> 5) % 2
    return MatchOutcome(match_id=job.match_id, ended="full_time", score=(blue, yellow), steps=1)


class InlineExecutor:
    """Plays batches in this process with `outcome`, `workers` of them in flight, and logs
    each batch in the order it was claimed; `on_claim(n)` runs after the n-th claim. Agents
    named in `failing` fail their matches."""

    def __init__(
        self,
        workers: int = 1,
        *,
        outcome: Callable[[MatchJob], MatchOutcome] = drawn,
        on_claim: Callable[[int], None] | None = None,
        failing: Iterable[str] = (),
    ) -> None:
        self.workers = workers
        self.outcome = outcome
        self.on_claim = on_claim or (lambda n: None)
        self.failing = set(failing)
        self.claims: list[list[MatchJob]] = []

    def play(self, job: MatchJob) -> MatchOutcome:
        if {job.blue.name, job.yellow.name} & self.failing:
            return MatchOutcome(match_id=job.match_id, ended="failed", error="broken bundle")
        return self.outcome(job)

    def run(self, batches):
        source, in_flight, exhausted = iter(batches), deque(), False
        while True:
            while not exhausted and len(in_flight) < self.workers:
                try:
                    jobs = next(source)
                except StopIteration:
                    exhausted = True
                    break
                if not jobs:  # nothing to claim now: ask again after the next batch
                    break
                self.claims.append(jobs)
                in_flight.append(jobs)
                self.on_claim(len(self.claims))
            if not in_flight:
                return
            yield [self.play(job) for job in in_flight.popleft()]

    def close(self) -> None:
        pass


def make_ladder(db: Database, **settings) -> int:
    settings.setdefault("match_steps", 20)
    with db.session() as session:
        return ensure_ladder(session, **settings).id


def set_on_ladder(db: Database, names: Iterable[str], on: bool) -> None:
    with db.session() as session:
        for agent in session.scalars(select(Agent).where(Agent.name.in_(list(names)))):
            agent.ladder = on


def agent_ids(db: Database) -> dict[str, int]:
    with db.session() as session:
        return {a.label: a.id for a in session.scalars(select(Agent))}


def ladder_matches(db: Database, ladder_id: int) -> list[tuple]:
    """(ordinal, pair, blue, yellow, seed, status, score) of every match, by ordinal."""
    with db.session() as session:
        labels = {a.id: a.label for a in session.scalars(select(Agent))}
        rows = session.scalars(
            select(Match).where(Match.tournament_id == ladder_id).order_by(Match.ordinal)
        )
        return [
            (m.ordinal, m.pair, labels[m.blue_id], labels[m.yellow_id], m.seed, m.status,
             (m.score_blue, m.score_yellow))
            for m in rows
        ]  # fmt: skip


def pairs_of(matches: list[tuple]) -> list[tuple[str, str]]:
    """The (a, b) of each pair, in pair order (a blue in its first match)."""
    return [(m[2], m[3]) for m in matches if m[0] % 2 == 0]


def check_ladder(db: Database, ladder_id: int, *, kpis: bool = False) -> list[tuple]:
    """Assert what every ladder holds, whatever stopped its workers: ordinals 0..n-1 and
    pairs 0..n/2-1 once each, pair p = matches 2p (a blue) and 2p+1 (b blue) on the seed the
    ladder's seed and p derive, every match recorded once (the counters, and with `kpis` two
    team KPI rows each). Returns `ladder_matches`."""
    matches = ladder_matches(db, ladder_id)
    with db.session() as session:
        ladder = session.get(Tournament, ladder_id)
        config = TournamentConfig.from_dict(ladder.config)
        planned, finished, failed = ladder.planned, ladder.finished, ladder.failed
        kpi_rows = session.scalar(
            select(func.count())
            .select_from(TeamKpi)
            .join(Match, Match.id == TeamKpi.match_id)
            .where(Match.tournament_id == ladder_id)
        )
    n = len(matches)
    assert n % 2 == 0 and planned == n
    assert [m[0] for m in matches] == list(range(n))
    assert [m[1] for m in matches] == [o // 2 for o in range(n)]
    for first, second in zip(matches[::2], matches[1::2], strict=True):
        assert (second[2], second[3]) == (first[3], first[2]) and first[2] != first[3]
        assert first[4] == second[4] == derive_seed(config.seed, first[1])
    recorded = [m for m in matches if m[5] in ("finished", "failed")]
    assert finished == len(recorded)
    assert failed == sum(m[5] == "failed" for m in matches)
    if kpis:
        assert kpi_rows == 2 * sum(m[5] == "finished" for m in matches)
    return matches
