"""Writing the league's records: tournaments and their planned matches, claims, outcomes.

The invariants that make a tournament survive a killed runner:

- A tournament's matches are rows planned up front (`pending`), unique by (tournament,
  ordinal), so a restarted runner plays what is left and can never plan a match twice.
- A runner claims matches (`running`, with its id) in one UPDATE guarded by the status, so
  two runners never claim the same match. Claims of a runner that died are released, and so
  are those of a runner of this process whose run has ended (`runner_ended`).
- A finished match is recorded in one transaction: the match row, its events, its KPI rows
  and the tournament's counters, guarded by the claim, so it is recorded completely or not
  at all, and never twice. Its trajectory file is written (atomically) just before; a file
  that cannot be written (a full disk) records nothing of the match (`RecordingError`).
- A failed match keeps its reason; `reopen_failed` puts a tournament's failed matches back
  to pending, to be played again once their cause is fixed (a bundle restored, say).
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import os
import socket
import time
import uuid
from collections.abc import Sequence
from pathlib import Path

from sqlalchemy import exists, func, insert, select, update
from sqlalchemy.orm import Session

from arena.config import DYNAMICS_VERSION, ArenaConfig
from arena.trajectory import Trajectory, write_trajectory_file
from league.db import Database
from league.jobs import AgentSpec, MatchJob, MatchOutcome
from league.models import Agent, Event, Match, RobotKpi, TeamKpi, Tournament, TournamentEntry
from league.schedule import LADDER, PlannedMatch, TournamentConfig, plan

# how long a claimer waits for another runner's claim under way (its rows locked) to commit
LOCKED_RETRY_S = 0.01
_COMMON_EVENT_FIELDS = ("kind", "step", "sim_time_s", "team", "robot", "x", "y")
# runners of this process whose run has ended: their pid is alive (it is ours), but their
# claims are dead. Process-local knowledge, so a process-level set.
_ENDED_RUNNERS: set[str] = set()


class RecordingError(RuntimeError):
    """An outcome that could not be written (its trajectory file, on a full disk, say);
    nothing of it was recorded and its match is still claimed."""


def utcnow() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


def new_runner_id() -> str:
    """host:pid:random — the host and pid let a restarted runner see that a claim is dead."""
    return f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"


def create_tournament(
    session: Session,
    config: TournamentConfig,
    *,
    name: str | None = None,
    created_by: str | None = None,
) -> Tournament:
    """A tournament with its entries and (except for sprt) every planned match. Not a
    ladder: `league.ladder.ensure_ladder` makes the one of its mode and variation."""
    if config.format == LADDER:
        raise ValueError("a ladder is made by league.ladder.ensure_ladder, not scheduled")
    agents = {a.id: a for a in session.scalars(select(Agent).where(Agent.id.in_(config.agents)))}
    missing = [a for a in config.agents if a not in agents]
    if missing:
        raise ValueError(f"no agents with ids {missing}")
    retired = [agents[a].label for a in config.agents if agents[a].retired_at is not None]
    if retired:
        raise ValueError(f"retired agents cannot enter a tournament: {', '.join(retired)}")
    labels = " vs ".join(agents[a].label for a in config.agents)
    tournament = Tournament(
        name=(name or f"{config.format} {labels}")[:200],
        format=config.format,
        config=config.to_dict(),
        seed=config.seed,
        status="pending",
        planned=0,
        finished=0,
        failed=0,
        created_by=created_by,
    )
    tournament.entries = [
        TournamentEntry(agent_id=agent_id, seat=seat) for seat, agent_id in enumerate(config.agents)
    ]
    session.add(tournament)
    session.flush()
    add_matches(session, tournament, plan(config), config)
    return tournament


def add_matches(
    session: Session,
    tournament: Tournament,
    planned: Sequence[PlannedMatch],
    config: TournamentConfig,
) -> None:
    """Insert planned matches (pending) and count them in the tournament."""
    if not planned:
        return
    ids = {m.blue for m in planned} | {m.yellow for m in planned}  # a ladder's roster varies
    query = select(Agent.id, Agent.sha256).where(Agent.id.in_(ids))
    hashes = {row.id: row.sha256 for row in session.execute(query)}
    arena = config.arena_config().to_dict()
    rows = [
        {
            "tournament_id": tournament.id,
            "ordinal": m.ordinal,
            "pair": m.pair,
            "blue_id": m.blue,
            "yellow_id": m.yellow,
            "blue_sha256": hashes[m.blue],
            "yellow_sha256": hashes[m.yellow],
            "seed": m.seed,
            "arena": arena,
            "step_budget_s": config.step_budget_s,
            "max_faults": config.max_faults,
            "status": "pending",
            "created_at": utcnow(),
        }
        for m in planned
    ]
    session.execute(insert(Match), rows)
    session.execute(
        update(Tournament)
        .where(Tournament.id == tournament.id)
        .values(planned=Tournament.planned + len(rows))
    )


def release_dead_claims(session: Session, tournament_id: int, *, lease_s: float) -> int:
    """Put back to pending the running matches whose runner is gone (see `claim_is_dead`).
    Returns how many."""
    released = 0
    running = session.execute(
        select(Match.id, Match.claimed_by, Match.claimed_at).where(
            Match.tournament_id == tournament_id, Match.status == "running"
        )
    ).all()
    for match_id, claimed_by, claimed_at in running:
        if claim_is_dead(claimed_by, claimed_at, lease_s=lease_s):
            session.execute(
                update(Match)
                .where(Match.id == match_id, Match.status == "running")
                .values(status="pending", claimed_by=None, claimed_at=None)
            )
            released += 1
    return released


def claim_is_dead(
    claimed_by: str | None, claimed_at: dt.datetime | None, *, lease_s: float
) -> bool:
    """Whether a claim's runner is gone: on this host, a pid that no longer exists, or a
    runner of this process whose run has ended; anywhere, a claim older than `lease_s` (or
    one without a time)."""
    if claimed_by in _ENDED_RUNNERS:
        return True
    claim_host, _, rest = (claimed_by or "").partition(":")
    pid = rest.partition(":")[0]
    if claim_host == socket.gethostname() and pid.isdigit() and not _pid_alive(int(pid)):
        return True
    if claimed_at is None:
        return True
    if claimed_at.tzinfo is None:
        claimed_at = claimed_at.replace(tzinfo=dt.UTC)  # SQLite drops the zone
    return claimed_at < utcnow() - dt.timedelta(seconds=lease_s)


def runner_ended(runner_id: str) -> None:
    """Mark a runner of this process as ended, so that its claims (any left because the
    database refused to release them) count as dead."""
    _ENDED_RUNNERS.add(runner_id)


def release_claims(session: Session, runner_id: str, *, tournament_id: int | None = None) -> int:
    """Put the matches `runner_id` still claims (of one tournament, if given: a runner may
    play several side by side) back to pending; returns how many."""
    query = update(Match).where(Match.claimed_by == runner_id, Match.status == "running")
    if tournament_id is not None:
        query = query.where(Match.tournament_id == tournament_id)
    done = session.execute(query.values(status="pending", claimed_by=None, claimed_at=None))
    return done.rowcount


def requeue(session: Session, tournament_id: int, runner_id: str) -> None:
    """Release `runner_id`'s claims of a tournament and, unless another runner holds some,
    put it back from running to pending (for the next worker; a cancelled one stays so)."""
    release_claims(session, runner_id, tournament_id=tournament_id)
    held = exists().where(Match.tournament_id == tournament_id, Match.status == "running")
    session.execute(
        update(Tournament)
        .where(Tournament.id == tournament_id, Tournament.status == "running", ~held)
        .values(status="pending", updated_at=utcnow())
    )


def reopen_failed(session: Session, tournament_id: int) -> int:
    """Put a tournament's failed matches back to pending (their counts taken off the
    tournament's) and a finished tournament back to running; returns how many. A failed
    match has no events, KPI rows or trajectory, so nothing is left to double."""
    done = session.execute(
        update(Match)
        .where(Match.tournament_id == tournament_id, Match.status == "failed")
        .values(
            status="pending",
            claimed_by=None,
            claimed_at=None,
            ended=None,
            error=None,
            wall_s=None,
            cpu_s=None,
            finished_at=None,
        )
    )
    reopened = done.rowcount
    if reopened:
        session.execute(
            update(Tournament)
            .where(Tournament.id == tournament_id)
            .values(
                finished=Tournament.finished - reopened,
                failed=Tournament.failed - reopened,
                updated_at=utcnow(),
            )
        )
        session.execute(
            update(Tournament)
            .where(Tournament.id == tournament_id, Tournament.status == "finished")
            .values(status="running", finished_at=None)
        )
    return reopened


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def claim_batch(session: Session, tournament_id: int, runner_id: str, *, size: int) -> list[Match]:
    """Claim up to `size` pending matches between the same two agents (lowest ordinals first),
    so that a worker plays them in lockstep. Empty only when nothing is pending.

    Another runner may claim the batch between this one's read and its update; then the
    update claims none of it and the next pending batch is looked for (each lost race means
    another claim succeeded, so this ends). On PostgreSQL the reads skip rows another claim
    has locked (FOR UPDATE SKIP LOCKED), so two runners rarely even meet; SQLite has one
    writer at a time and ignores the clause."""
    while True:
        ids = _pending_batch(session, tournament_id, size=size)
        if ids is None:
            return []
        if not ids:  # claimed between the two reads, or locked by a claim under way
            continue
        session.execute(
            update(Match)
            .where(Match.id.in_(ids), Match.status == "pending")
            .values(status="running", claimed_by=runner_id, claimed_at=utcnow())
        )
        claimed = list(
            session.scalars(
                select(Match)
                .where(Match.id.in_(ids), Match.claimed_by == runner_id, Match.status == "running")
                .order_by(Match.ordinal)
            )
        )
        if claimed:
            for match in claimed:  # planned by an older arena: it is played by this one
                match.arena = played_arena(match.arena)
            return claimed


def _pending_batch(session: Session, tournament_id: int, *, size: int) -> list[int] | None:
    """Up to `size` pending match ids of the first pending pairing; None when nothing is
    pending. The two reads are not one snapshot (SQLite's driver reads outside a
    transaction until the first write), so the list can be empty: another runner claimed
    that pairing's last matches in between."""
    pending = (Match.tournament_id == tournament_id, Match.status == "pending")
    first = session.execute(
        select(Match.blue_id, Match.yellow_id)
        .where(*pending)
        .order_by(Match.ordinal)
        .limit(1)
        .with_for_update(skip_locked=True)
    ).first()
    if first is None:
        # SKIP LOCKED also hides the pending rows another runner's claim has locked and not
        # yet committed: wait for that claim (a few ms) rather than report nothing pending
        # (seen on PostgreSQL with two claimers on two busy cores)
        if session.execute(select(Match.id).where(*pending).limit(1)).first() is None:
            return None
        time.sleep(LOCKED_RETRY_S)
        return []
    a, b = first
    return list(
        session.scalars(
            select(Match.id)
            .where(
                *pending,
                ((Match.blue_id == a) & (Match.yellow_id == b))
                | ((Match.blue_id == b) & (Match.yellow_id == a)),
            )
            .order_by(Match.ordinal)
            .limit(size)
            .with_for_update(skip_locked=True)
        )
    )


def played_arena(arena: dict) -> dict:
    """The arena config a match planned with `arena` is played with now: the same, under this
    arena's dynamics (a match planned before a physics change records the version that
    actually played it, so that `vsss replay --verify` re-simulates it)."""
    if arena.get("dynamics_version") == DYNAMICS_VERSION:
        return arena
    try:
        cfg = ArenaConfig.from_dict(arena)
    except (TypeError, ValueError):
        return arena  # the worker reports the bad config as the match's failure
    return dataclasses.replace(cfg, dynamics_version=DYNAMICS_VERSION).to_dict()


def job_for(match: Match) -> MatchJob:
    """The worker's job for a claimed match."""
    return MatchJob(
        match_id=match.id,
        blue=_spec(match.blue),
        yellow=_spec(match.yellow),
        seed=match.seed,
        arena=dict(match.arena),
        step_budget_s=match.step_budget_s,
        max_faults=match.max_faults,
    )


def _spec(agent: Agent) -> AgentSpec:
    return AgentSpec(agent.id, agent.label, agent.source, agent.sha256)


def trajectory_relpath(match: Match) -> str:
    return f"trajectories/t{match.tournament_id or 0}/m{match.id}.npz"


def record_outcome(db: Database, outcome: MatchOutcome, *, runner_id: str, data_dir: Path) -> bool:
    """Record one outcome in one transaction; False if the claim was lost (not recorded).

    Raises:
        RecordingError: The trajectory file cannot be written (nothing was recorded).
        sqlalchemy.exc.OperationalError: The database refused (locked, unreachable, full).
    """
    with db.session() as session:
        match = session.get(Match, outcome.match_id)
        if match is None or match.status != "running" or match.claimed_by != runner_id:
            return False
        values: dict = {
            "status": "failed" if outcome.failed else "finished",
            "ended": outcome.ended,
            # PostgreSQL text cannot hold NUL, and an error message may quote anything
            "error": None if outcome.error is None else outcome.error.replace("\x00", "\\0"),
            "wall_s": outcome.wall_s,
            "cpu_s": outcome.cpu_s,
            "finished_at": utcnow(),
        }
        if not outcome.failed:
            values.update(_result_values(outcome, match, data_dir))
        done = session.execute(
            update(Match)
            .where(Match.id == match.id, Match.status == "running", Match.claimed_by == runner_id)
            .values(**values)
        )
        if done.rowcount != 1:
            session.rollback()
            return False
        if not outcome.failed:
            _insert_details(session, outcome, match)
        if match.tournament_id is not None:
            session.execute(
                update(Tournament)
                .where(Tournament.id == match.tournament_id)
                .values(
                    finished=Tournament.finished + 1,
                    failed=Tournament.failed + int(outcome.failed),
                    updated_at=utcnow(),
                )
            )
    return True


def _result_values(outcome: MatchOutcome, match: Match, data_dir: Path) -> dict:
    values: dict = {
        "score_blue": outcome.score[0],
        "score_yellow": outcome.score[1],
        "forfeited": outcome.forfeited,
        "winner": outcome.winner,
        "steps": outcome.steps,
        "faults_blue": outcome.faults.get("blue", 0),
        "faults_yellow": outcome.faults.get("yellow", 0),
    }
    if outcome.trajectory is not None:
        rel = trajectory_relpath(match)
        Trajectory.from_bytes(outcome.trajectory)  # refuse a damaged payload
        target = data_dir / rel
        # a runner killed while writing this match's file left its temporary file; the claim
        # makes this runner the only one writing it now
        for stale in target.parent.glob(f"{target.name}*.tmp"):
            stale.unlink(missing_ok=True)
        # the worker's bytes are `to_bytes()` already: written as they are, not re-encoded
        try:
            values["trajectory_sha256"] = write_trajectory_file(target, outcome.trajectory)
        except OSError as err:  # the transaction rolls back: the match stays claimed, unplayed
            reason = err.strerror or str(err)
            raise RecordingError(f"match {match.id}: cannot write {target}: {reason}") from err
        values["trajectory_path"] = rel
    return values


def _insert_details(session: Session, outcome: MatchOutcome, match: Match) -> None:
    agent_of = {"blue": match.blue_id, "yellow": match.yellow_id}
    if outcome.events:
        rows = []
        for seq, event in enumerate(outcome.events):
            row = {k: event.get(k) for k in _COMMON_EVENT_FIELDS}
            row["details"] = {k: v for k, v in event.items() if k not in _COMMON_EVENT_FIELDS}
            rows.append({"match_id": match.id, "seq": seq, **row})
        session.execute(insert(Event), rows)
    for model, records in ((TeamKpi, outcome.team_kpis), (RobotKpi, outcome.robot_kpis)):
        if not records:
            continue
        columns = set(model.__table__.columns.keys()) - {"id", "match_id", "agent_id"}
        rows = [
            {
                "match_id": match.id,
                "agent_id": agent_of[r["side"]],
                **{k: v for k, v in r.items() if k in columns},
            }
            for r in records
        ]
        session.execute(insert(model), rows)


def count_matches(session: Session, tournament_id: int) -> dict[str, int]:
    """Matches of a tournament by status."""
    rows = session.execute(
        select(Match.status, func.count())
        .where(Match.tournament_id == tournament_id)
        .group_by(Match.status)
    ).all()
    counts = dict.fromkeys(("pending", "running", "finished", "failed"), 0)
    counts.update({status: int(n) for status, n in rows})
    return counts
