"""The standing ladder: every agent on it is rated continuously, on the pairs that teach the
board most.

A ladder is a `Tournament` of format "ladder", one per mode and variation profile
(`ensure_ladder`; `match` / `standard` by default), made by the tournament worker when it
starts (`league.daemon`). It is the league's, no user's (`created_by` None: the quotas count
its matches against nobody), it never finishes by itself, and cancelling it stops it for good
(its games and board stay; no worker makes another of its mode and variation).

- **Roster** (`roster`): every agent not retired whose owner did not keep it off
  (`Agent.ladder`, chosen at registration; the built-in and shipped teams are on). A retired
  agent leaves it; its games stay in the ladder's ratings. An agent becomes one of the
  ladder's entries (`TournamentEntry`) when it is first scheduled.
- **Scheduling** (`extend`): a worker with nothing of the ladder left to claim plans the next
  colour-swapped pairs, `analytics.ladder.next_pairs` over the ladder's finished games, the
  roster and the pairs planned but not finished (to play, or failed): a new agent's
  `PLACEMENT_PAIRS` first, a floor so that every pairing meets now and then, else the pair
  that most narrows the board's intervals. Pair p is matches 2p (a blue) and 2p + 1 (b
  blue) on one opening seed derived from the ladder's seed and p alone
  (`schedule.plan_ladder_pairs`), so the same seed and the same results plan the same
  ladder again. The planning transaction locks the ladder's row first, so workers planning
  at once (PostgreSQL) take turns and the ordinals and pair numbers stay unique and
  consecutive. Planned matches are claimed, played and recorded as any tournament's
  (`league.store`): a killed worker loses and doubles nothing.
- **Benched**: an agent whose last `BENCH_FAILURES` recorded ladder matches all failed,
  against two opponents at least (its bundle gone, say), sits out until `BENCH_S` after the
  latest of them, so a broken agent costs a few failed matches now and then, not a loop of
  them.
- **Rating history**: the board keeper (`league.boards`) stores a `RatingSnapshot` set
  (method davidson) of a ladder each time it fits the ladder's board with the bootstrap (once
  matches have stopped for `QUIET_S`, and every `BOOTSTRAP_EVERY_S` while they keep coming)
  and the ladder has recorded matches since the last set; `rating_history` reads an agent's.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Iterable
from typing import Any

from sqlalchemy import func, or_, select, update
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import Session

from analytics.ladder import next_pairs
from arena.config import Mode
from league.boards import read_board
from league.models import Agent, Match, RatingSnapshot, Tournament, TournamentEntry, utcnow
from league.queries import games_frame
from league.schedule import LADDER, TournamentConfig, plan_ladder_pairs
from league.store import add_matches

DEFAULT_MODE = "match"
DEFAULT_VARIATION = "standard"
PLACEMENT_PAIRS = 3  # pairs a new agent plays first, against opponents spread over the board
DEFAULT_SEED = 1
BENCH_FAILURES = 4
BENCH_S = 600.0
OPEN_STATUSES = ("pending", "running")
UNFINISHED = ("pending", "running", "failed")


def ladder_key(mode: Mode | str, variation: str) -> str:
    """The unique key of the ladder of a mode and variation profile: "match/standard"."""
    return f"{getattr(mode, 'value', mode)}/{variation}"


def find_ladder(
    session: Session, *, mode: Mode | str = DEFAULT_MODE, variation: str = DEFAULT_VARIATION
) -> Tournament | None:
    """The ladder of `mode` and `variation` (whatever its status), None if there is none
    (or the names are no mode's and profile's)."""
    key = ladder_key(mode, variation)
    return session.scalars(select(Tournament).where(Tournament.ladder_key == key)).first()


def ensure_ladder(
    session: Session,
    *,
    mode: Mode | str = DEFAULT_MODE,
    variation: str = DEFAULT_VARIATION,
    seed: int = DEFAULT_SEED,
    match_steps: int | None = None,
) -> Tournament:
    """The ladder of `mode` and `variation`, made (pending, no matches yet) if there is none.
    `seed` and `match_steps` (None: the mode's length) apply only to a ladder made now.

    Idempotent, and safe when several processes ask at once: the key is unique and the
    insert does nothing when another made the ladder first (on PostgreSQL it waits for that
    one's transaction). Raises `ScheduleError` for an unknown mode or profile."""
    config = TournamentConfig(
        format=LADDER, agents=(), mode=mode, variation=variation, seed=seed,
        match_steps=match_steps,
    )  # fmt: skip
    found = find_ladder(session, mode=config.mode, variation=config.variation)
    if found is not None:
        return found
    key = ladder_key(config.mode, config.variation)
    values = {
        "name": f"ladder {key}",
        "format": LADDER,
        "config": config.to_dict(),
        "seed": config.seed,
        "status": "pending",
        "planned": 0,
        "finished": 0,
        "failed": 0,
        "created_by": None,
        "created_at": utcnow(),
        "ladder_key": key,
    }
    dialect = session.get_bind().dialect.name
    if dialect in ("sqlite", "postgresql"):
        insert = sqlite.insert if dialect == "sqlite" else postgresql.insert
        session.execute(insert(Tournament).values(values).on_conflict_do_nothing())
    else:
        session.add(Tournament(**values))
        session.flush()
    found = find_ladder(session, mode=config.mode, variation=config.variation)
    if found is None:  # unreachable: the insert or the other process's made it
        raise RuntimeError(f"the ladder {key} could not be made")
    return found


def is_ladder(tournament: Tournament) -> bool:
    return tournament.format == LADDER


def roster(session: Session, ladder: Tournament) -> list[Agent]:
    """The agents on the ladder, by id: every one not retired and not kept off by its owner
    (the same for every ladder; `ladder` names which one is asked about)."""
    query = select(Agent).where(Agent.retired_at.is_(None), Agent.ladder.is_(True))
    return list(session.scalars(query.order_by(Agent.id)))


def benched(session: Session, ladder: Tournament, *, now: dt.datetime | None = None) -> set[int]:
    """Ids of the agents sitting out for now (see the module docstring)."""
    now = now or utcnow()
    window = 50 * BENCH_FAILURES  # the latest recorded matches looked at
    recent = session.execute(
        select(Match.blue_id, Match.yellow_id, Match.status, Match.finished_at)
        .where(Match.tournament_id == ladder.id, Match.status.in_(("finished", "failed")))
        .order_by(Match.finished_at.desc(), Match.id.desc())
        .limit(window)
    ).all()
    seen: dict[int, list[tuple[bool, int, dt.datetime | None]]] = {}
    for blue, yellow, status, at in recent:
        for agent, opponent in ((blue, yellow), (yellow, blue)):
            record = seen.setdefault(agent, [])
            if len(record) < BENCH_FAILURES:
                record.append((status == "failed", opponent, _aware(at)))
    out = set()
    for agent, record in seen.items():
        latest = record[0][2]
        if (
            len(record) == BENCH_FAILURES
            and all(failed for failed, _, _ in record)
            and len({opponent for _, opponent, _ in record}) >= 2
            and latest is not None
            and (now - latest).total_seconds() < BENCH_S
        ):
            out.add(agent)
    return out


def players(session: Session, ladder: Tournament) -> list[Agent]:
    """The roster less the agents benched now: who the next pairs are chosen among."""
    out = benched(session, ladder)
    return [a for a in roster(session, ladder) if a.id not in out]


def playable(session: Session, ladder: Tournament) -> bool:
    """Whether a worker has anything to do on the ladder now: planned matches not yet
    played, or two players at least to plan more for (the worker daemon asks before taking
    it on, so a ladder that is waiting for agents costs one look per poll)."""
    if ladder.status not in OPEN_STATUSES:
        return False
    pending = select(Match.id).where(Match.tournament_id == ladder.id, Match.status == "pending")
    if session.execute(pending.limit(1)).first() is not None:
        return True
    return len(players(session, ladder)) >= 2


def extend(session: Session, ladder_id: int, *, pairs: int) -> int:
    """Plan the ladder's next `pairs` colour-swapped pairs (see the module docstring);
    returns how many were planned: 0 for a ladder that has ended or fewer than two players."""
    now = utcnow()
    # the row lock first (PostgreSQL; SQLite: the write lock), so planners take turns
    locked = session.execute(
        update(Tournament)
        .where(
            Tournament.id == ladder_id,
            Tournament.format == LADDER,
            Tournament.status.in_(OPEN_STATUSES),
        )
        .values(updated_at=now),
        execution_options={"synchronize_session": False},
    )
    if locked.rowcount != 1 or pairs < 1:
        return 0
    ladder = session.get(Tournament, ladder_id, populate_existing=True)
    config = TournamentConfig.from_dict(ladder.config)
    agents = players(session, ladder)
    if len(agents) < 2:
        return 0
    labels = {a.id: a.label for a in session.scalars(select(Agent))}
    ids = {labels[a.id]: a.id for a in agents}
    picks = next_pairs(
        games_frame(session, tournament_id=ladder_id),
        [a.label for a in agents],
        count=pairs,
        pending=[(labels[a], labels[b]) for a, b in unfinished_pairs(session, ladder_id)],
        placement_pairs=PLACEMENT_PAIRS,
    )
    last = session.scalar(select(func.max(Match.pair)).where(Match.tournament_id == ladder_id))
    chosen = [(ids[a], ids[b]) for a, b in picks]
    _enter(session, ladder_id, (agent for pair in chosen for agent in pair))
    add_matches(session, ladder, plan_ladder_pairs(config, 0 if last is None else last + 1,
                                                   chosen), config)  # fmt: skip
    return len(chosen)


def unfinished_pairs(session: Session, ladder_id: int) -> list[tuple[int, int]]:
    """The (a, b) agent ids of the ladder's pairs with no finished game, in pair order: to
    be played, being played, or failed. The scheduler counts them as scheduled (a pair with
    a finished game counts in the games already), so a failed pair moves a placement on to
    its next opponent rather than planning the same pair again."""
    rows = session.execute(
        select(Match.pair, Match.blue_id, Match.yellow_id)
        .where(Match.tournament_id == ladder_id, Match.status.in_(UNFINISHED))
        .order_by(Match.ordinal)
    ).all()
    begun = set(
        session.scalars(
            select(Match.pair).where(
                Match.tournament_id == ladder_id,
                Match.status == "finished",
                Match.pair.in_({r.pair for r in rows}),
            )
        )
    )
    out: dict[int, tuple[int, int]] = {}
    for pair, blue, yellow in rows:
        if pair not in begun:
            out.setdefault(pair, (blue, yellow))
    return list(out.values())


def _enter(session: Session, ladder_id: int, agent_ids: Iterable[int]) -> None:
    """Entries for the agents of `agent_ids` the ladder has none for yet, seated in turn."""
    entries = session.execute(
        select(TournamentEntry.agent_id, TournamentEntry.seat).where(
            TournamentEntry.tournament_id == ladder_id
        )
    ).all()
    entered = {agent for agent, _ in entries}
    seat = max((s for _, s in entries), default=-1) + 1
    for agent in dict.fromkeys(agent_ids):
        if agent not in entered:
            session.add(TournamentEntry(tournament_id=ladder_id, agent_id=agent, seat=seat))
            entered.add(agent)
            seat += 1
    session.flush()


# --- what users see --------------------------------------------------------------------------


def placement(session: Session, ladder: Tournament, agent_id: int) -> dict[str, Any]:
    """How far an agent is through its placement: `pairs_played` (its finished ladder games
    over two, rounded down), `placement_pairs` and `placed`."""
    games = session.scalar(
        select(func.count())
        .select_from(Match)
        .where(
            Match.tournament_id == ladder.id,
            Match.status == "finished",
            or_(Match.blue_id == agent_id, Match.yellow_id == agent_id),
        )
    )
    played = int(games or 0) // 2
    return {
        "pairs_played": played,
        "placement_pairs": PLACEMENT_PAIRS,
        "placed": played >= PLACEMENT_PAIRS,
    }


def rating_history(session: Session, agent_id: int, *, ladder: Tournament) -> list[dict[str, Any]]:
    """An agent's ladder ratings as the board keeper stored them, oldest first: `at` (ISO
    8601, UTC), `matches_seen` (the ladder's finished matches then), `rating`, `low`,
    `high` (Elo and its 95 % bootstrap interval) and `games` (its games then)."""
    rows = session.scalars(
        select(RatingSnapshot)
        .where(
            RatingSnapshot.tournament_id == ladder.id,
            RatingSnapshot.agent_id == agent_id,
            RatingSnapshot.method == "davidson",
        )
        .order_by(RatingSnapshot.created_at, RatingSnapshot.id)
    )
    return [
        {
            "at": _aware(r.created_at).isoformat(),
            "matches_seen": r.matches_seen,
            "rating": r.rating,
            "low": r.low,
            "high": r.high,
            "games": r.games,
        }
        for r in rows
    ]


def ladder_board_rows(session: Session, ladder: Tournament) -> list[dict[str, Any]]:
    """The ladder's stored board (`league.boards`), best Elo first, for the agents on its
    roster: `agent_id`, `label`, `rating`, `low`, `high` (the interval the board shows),
    `games` and `last_game_at` (ISO 8601, UTC). Empty before its first board."""
    board = read_board(session, ladder.id)
    if board is None:
        return []
    on = {a.id for a in roster(session, ladder)}
    last = last_games(session, ladder.id)
    return [
        {
            "agent_id": row["agent_id"],
            "label": row["agent"],
            "rating": row["elo"],
            "low": row["elo_low"],
            "high": row["elo_high"],
            "games": row["games"],
            "last_game_at": last.get(row["agent_id"]),
        }
        for row in board.rows
        if row.get("agent_id") in on
    ]


def last_games(session: Session, ladder_id: int) -> dict[int, str]:
    """agent id -> when its latest finished game of the ladder ended (ISO 8601, UTC)."""
    last: dict[int, dt.datetime] = {}
    for side in (Match.blue_id, Match.yellow_id):
        query = (
            select(side, func.max(Match.finished_at))
            .where(Match.tournament_id == ladder_id, Match.status == "finished")
            .group_by(side)
        )
        for agent, at in session.execute(query):
            at = _aware(at)
            if at is not None and (agent not in last or at > last[agent]):
                last[agent] = at
    return {agent: at.isoformat() for agent, at in last.items()}


def _aware(value: dt.datetime | None) -> dt.datetime | None:
    if value is not None and value.tzinfo is None:
        return value.replace(tzinfo=dt.UTC)  # SQLite drops the zone
    return value
