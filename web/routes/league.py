"""The league-wide reads over HTTP: the leaderboard, head-to-head results, matches."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request, Response

from web import views
from web.conditional import check, etag
from web.deps import CachesDep, SessionDep, recent
from web.schemas import (
    EventsPerPageQuery,
    HeadToHead,
    IdPath,
    IdQuery,
    LeaderboardRow,
    MatchDetail,
    MatchPage,
    MatchStatusQuery,
    PageQuery,
    PerPageQuery,
    errors,
)

router = APIRouter(prefix="/api")


@router.get("/leaderboard", response_model=list[LeaderboardRow], tags=["leaderboard"])
def get_leaderboard(
    request: Request, response: Response, session: SessionDep, caches: CachesDep
) -> Any:
    """Ratings and results over every finished match the league recorded, best Elo first:
    the board the tournament worker last fitted (a few seconds behind the matches at most
    while it plays). Conditional: send its `ETag` back in `If-None-Match` for a 304."""
    board = recent(caches, session, ("board", None), lambda: views.board_view(session))
    tag = etag("leaderboard", None, board.version)
    return check(request, response, tag) or views.leaderboard_rows(session)


@router.get("/head-to-head", response_model=HeadToHead, tags=["leaderboard"], responses=errors(422))
def get_head_to_head(
    request: Request,
    response: Response,
    session: SessionDep,
    caches: CachesDep,
    tournament: IdQuery = None,
) -> Any:
    """Who beat whom, over every finished match or one tournament's, in leaderboard order
    (from the stored board, as `/api/leaderboard`)."""
    board = recent(
        caches, session, ("board", tournament), lambda: views.board_view(session, tournament)
    )
    tag = etag("head-to-head", tournament, board.version)
    return check(request, response, tag) or views.head_to_head_view(session, tournament)


@router.get("/matches", response_model=MatchPage, tags=["matches"], responses=errors(422))
def list_matches(
    session: SessionDep,
    agent: IdQuery = None,
    tournament: IdQuery = None,
    status: MatchStatusQuery = None,
    page: PageQuery = 1,
    per_page: PerPageQuery = 50,
) -> dict:
    """A page of matches of any status, newest first; `agent` matches either colour."""
    return views.list_matches(
        session, agent_id=agent, tournament_id=tournament, status=status,
        page=page, per_page=per_page,
    )  # fmt: skip


@router.get(
    "/matches/{match_id}", response_model=MatchDetail, tags=["matches"], responses=errors(404, 422)
)
def get_match(
    match_id: IdPath,
    session: SessionDep,
    events_page: PageQuery = 1,
    events_per_page: EventsPerPageQuery = 100,
) -> dict:
    """One match: score, arena config, team and robot KPIs, and a page of its events."""
    return views.get_match(
        session, match_id, events_page=events_page, events_per_page=events_per_page
    )
