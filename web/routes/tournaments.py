"""Tournaments over HTTP: schedule one (the worker plays it), list, read, rank, cancel."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request, Response

from web import services, views
from web.conditional import check, etag
from web.deps import CachesDep, CurrentUser, DatabaseDep, SessionDep, recent
from web.schemas import (
    IdPath,
    LeaderboardRow,
    PageQuery,
    PerPageQuery,
    TournamentCreate,
    TournamentPage,
    TournamentPublic,
    TournamentStatusQuery,
    errors,
)

router = APIRouter(prefix="/api/tournaments", tags=["tournaments"])


@router.post(
    "",
    status_code=201,
    response_model=TournamentPublic,
    response_description="the tournament, pending",
    responses=errors(400, 401, 422),
)
def create_tournament(
    body: TournamentCreate,
    user: CurrentUser,
    db: DatabaseDep,
) -> dict:
    """Schedule a tournament: it is stored as pending with its planned matches, and the
    worker (`vsss worker`) plays it; follow it with GET /api/tournaments/{id}."""
    tournament_id = services.schedule_tournament(
        db, user, agents=body.agents, format=body.format, matches_per_pair=body.matches_per_pair,
        mode=body.mode, steps=body.steps, seed=body.seed, name=body.name,
        variation=body.variation,
    )  # fmt: skip
    with db.session() as session:
        return views.get_tournament(session, tournament_id)


@router.get("", response_model=TournamentPage, responses=errors(422))
def list_tournaments(
    session: SessionDep,
    status: TournamentStatusQuery = None,
    page: PageQuery = 1,
    per_page: PerPageQuery = 50,
) -> dict:
    """A page of tournaments, newest first."""
    return views.list_tournaments(session, status=status, page=page, per_page=per_page)


@router.get("/{tournament_id}", response_model=TournamentPublic, responses=errors(404, 422))
def get_tournament(tournament_id: IdPath, session: SessionDep) -> dict:
    """One tournament with its progress (planned, finished, failed, ETA)."""
    return views.get_tournament(session, tournament_id)


@router.get(
    "/{tournament_id}/leaderboard",
    response_model=list[LeaderboardRow],
    responses=errors(404, 422),
)
def tournament_leaderboard(
    tournament_id: IdPath,
    request: Request,
    response: Response,
    session: SessionDep,
    caches: CachesDep,
) -> Any:
    """The tournament's ratings and results so far (its finished matches only), from its
    stored board (see `/api/leaderboard`)."""
    views.require_tournament(session, tournament_id)  # a 404 for one that is not there
    board = recent(
        caches, session, ("board", tournament_id),
        lambda: views.board_view(session, tournament_id),
    )  # fmt: skip
    tag = etag("leaderboard", tournament_id, board.version)
    return check(request, response, tag) or views.leaderboard_rows(
        session, tournament_id=tournament_id
    )


@router.post(
    "/{tournament_id}/cancel",
    response_model=TournamentPublic,
    responses=errors(401, 403, 404, 409, 422),
)
def cancel_tournament(
    tournament_id: IdPath,
    user: CurrentUser,
    db: DatabaseDep,
) -> dict:
    """Cancel a pending or running tournament you created (an admin: any). Matches already
    played stay recorded; the worker stops at its next batch. A 409 if it already ended."""
    services.cancel_tournament(db, user, tournament_id)
    with db.session() as session:
        return views.get_tournament(session, tournament_id)
