"""The ladder's read side: its board (each agent's rating, interval, games and last game),
an agent's rating history and its placement, as the dicts the JSON API returns and the pages
render.

The ladder is a tournament of format "ladder" (`league.ladder`, one per mode and variation
profile); its board is that tournament's stored board (`league.boards`), read as it is, never
fitted here. The rows are the board's agents that are on the ladder's roster, best Elo first,
then the roster's agents with no rating yet (their rating None: no game, or none on the
board yet). `LadderState.version` changes whenever
any of that would: the stored board, the ladder's recorded matches, the roster.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from league import ladder as league_ladder
from league.boards import BOOTSTRAP_EVERY_S
from league.models import Agent, RatingSnapshot, Tournament
from web import charts, views
from web.services import ServiceError

DEFAULT_MODE = league_ladder.DEFAULT_MODE
DEFAULT_VARIATION = league_ladder.DEFAULT_VARIATION


@dataclasses.dataclass(frozen=True, slots=True)
class LadderState:
    """What a ladder's board is now, without its rows (a few small queries): the ladder's
    record, its stored board's view and the roster's agent ids."""

    ladder: dict[str, Any]
    board: views.BoardView
    roster: tuple[int, ...]

    @property
    def version(self) -> str:
        """A cache key and ETag part: the board, the matches it is compared with, the roster."""
        return f"{self.ladder['id']}|{self.ladder['status']}|{self.board.version}|{self.roster}"


def ladder_record(ladder: Tournament) -> dict[str, Any]:
    """The ladder's public fields: its tournament id, mode, variation profile, status."""
    config = ladder.config or {}
    return {
        "id": ladder.id,
        "name": ladder.name,
        "mode": str(config.get("mode", DEFAULT_MODE)),
        "variation": str(config.get("variation") or DEFAULT_VARIATION),
        "status": ladder.status,
    }


def no_ladder(mode: str, variation: str) -> ServiceError:
    """The 404 for a ladder that does not exist (yet)."""
    return ServiceError(
        404,
        f"there is no {mode}/{variation} ladder: the tournament worker creates the default "
        f"one ({DEFAULT_MODE}/{DEFAULT_VARIATION}) when it starts, `vsss ladder run --mode "
        f"{mode} --variation {variation}` this one",
    )


def ladder_state(
    session: Session, *, mode: str = DEFAULT_MODE, variation: str = DEFAULT_VARIATION
) -> LadderState | None:
    """The ladder of `mode` and `variation` as it stands (None: there is no such ladder)."""
    ladder = league_ladder.find_ladder(session, mode=mode, variation=variation)
    if ladder is None:
        return None
    roster = tuple(sorted(a.id for a in league_ladder.roster(session, ladder)))
    return LadderState(ladder_record(ladder), views.board_view(session, ladder.id), roster)


def ladder_rows(session: Session, state: LadderState) -> list[dict[str, Any]]:
    """One row per agent: the stored board's agents on the roster (best Elo first: `id`,
    `label`, `rating`, `low` and `high` its 95 % interval, `games`, `last_game_at`), then the
    roster's agents with no rating yet (`rating`, `low`, `high` None)."""
    ladder = session.get(Tournament, state.ladder["id"])
    if ladder is None:  # deleted since its state was read
        return []
    rows = [
        {"id": r["agent_id"], "label": r["label"], "rating": views.plain(r["rating"]),
         "low": views.plain(r["low"]), "high": views.plain(r["high"]),
         "games": int(r["games"] or 0), "last_game_at": r["last_game_at"]}
        for r in league_ladder.ladder_board_rows(session, ladder)
    ]  # fmt: skip
    rated = {r["id"] for r in rows}
    waiting = [a for a in state.roster if a not in rated]
    if waiting:
        last = league_ladder.last_games(session, ladder.id)
        agents = session.scalars(select(Agent).where(Agent.id.in_(waiting)).order_by(Agent.id))
        rows += [
            {"id": a.id, "label": a.label, "rating": None, "low": None, "high": None,
             "games": 0, "last_game_at": last.get(a.id)}
            for a in agents
        ]  # fmt: skip
    return rows


def ladder_board(session: Session, state: LadderState) -> dict[str, Any]:
    """`GET /api/ladder`: the ladder, its board's fit (`intervals` "bootstrap" or
    "analytic", None before the first; `fitted_at`; `matches` it reflects of `recorded`)
    and `ladder_rows`."""
    board = state.board
    return state.ladder | {
        "intervals": board.intervals,
        "fitted_at": board.fitted_at,
        "matches": board.matches,
        "recorded": board.recorded,
        "rows": ladder_rows(session, state),
    }


def require_ladder(session: Session, *, mode: str, variation: str) -> Tournament:
    """The ladder of `mode` and `variation`, or a 404."""
    ladder = league_ladder.find_ladder(session, mode=mode, variation=variation)
    if ladder is None:
        raise no_ladder(mode, variation)
    return ladder


def history_version(session: Session, agent_id: int, ladder_id: int) -> tuple | None:
    """What changes whenever the agent's rating history on the ladder does (its snapshots'
    count and last id); None: no such agent."""
    if session.get(Agent, agent_id) is None:
        return None
    count, last = session.execute(
        select(func.count(RatingSnapshot.id), func.max(RatingSnapshot.id)).where(
            RatingSnapshot.agent_id == agent_id,
            RatingSnapshot.tournament_id == ladder_id,
        )
    ).one()
    return ladder_id, int(count or 0), last


def rating_history(session: Session, agent_id: int, ladder: Tournament) -> list[dict[str, Any]]:
    """The agent's ladder ratings as they were computed, oldest first (`at`, `matches_seen`,
    `rating`, `low`, `high`, `games`); empty before its first; a 404 for no such agent."""
    if session.get(Agent, agent_id) is None:
        raise ServiceError(404, f"no agent with id {agent_id}")
    return [
        {k: views.plain(point.get(k)) for k in ("at", "matches_seen", "rating", "low", "high",
                                                "games")}
        for point in league_ladder.rating_history(session, agent_id, ladder=ladder)
    ]  # fmt: skip


def agent_ladder(session: Session, agent_id: int) -> dict[str, Any] | None:
    """The agent page's ladder section: the default ladder (`ladder_record`), whether the
    agent is on its roster, its placement (`pairs_played`, `placement_pairs`, `placed`) and
    its rating history; None when there is no default ladder."""
    ladder = league_ladder.find_ladder(session)
    if ladder is None:
        return None
    on_roster = any(a.id == agent_id for a in league_ladder.roster(session, ladder))
    return {
        "ladder": ladder_record(ladder),
        "on_roster": on_roster,
        "placement": dict(league_ladder.placement(session, ladder, agent_id)),
        "history": rating_history(session, agent_id, ladder),
        # how often a playing ladder's board is bootstrapped (each time, a history point)
        "bootstrap_every": f"{BOOTSTRAP_EVERY_S / 60:g} minutes",
    }


def history_chart(history: list[dict[str, Any]]) -> str:
    """The agent page's chart of `rating_history` points (`charts.rating_history_chart`)."""
    return charts.rating_history_chart(
        [p["matches_seen"] for p in history],
        [p["rating"] for p in history],
        low=[p["low"] for p in history],
        high=[p["high"] for p in history],
    )
