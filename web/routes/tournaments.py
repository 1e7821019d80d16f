"""Tournaments over HTTP: schedule one (the worker plays it), list, read, rank, cancel."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends

from league.db import Database
from league.models import User
from web import services, views
from web.auth import require_user
from web.deps import get_database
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
    user: Annotated[User, Depends(require_user)],
    db: Annotated[Database, Depends(get_database)],
) -> dict:
    """Schedule a tournament: it is stored as pending with its planned matches, and the
    worker (`vsss worker`) plays it; follow it with GET /api/tournaments/{id}."""
    tournament_id = services.schedule_tournament(
        db, user, agents=body.agents, format=body.format, matches_per_pair=body.matches_per_pair,
        mode=body.mode, steps=body.steps, seed=body.seed, name=body.name,
    )  # fmt: skip
    with db.session() as session:
        return views.get_tournament(session, tournament_id)


@router.get("", response_model=TournamentPage, responses=errors(422))
def list_tournaments(
    db: Annotated[Database, Depends(get_database)],
    status: TournamentStatusQuery = None,
    page: PageQuery = 1,
    per_page: PerPageQuery = 50,
) -> dict:
    """A page of tournaments, newest first."""
    with db.session() as session:
        return views.list_tournaments(session, status=status, page=page, per_page=per_page)


@router.get("/{tournament_id}", response_model=TournamentPublic, responses=errors(404, 422))
def get_tournament(tournament_id: IdPath, db: Annotated[Database, Depends(get_database)]) -> dict:
    """One tournament with its progress (planned, finished, failed, ETA)."""
    with db.session() as session:
        return views.get_tournament(session, tournament_id)


@router.get(
    "/{tournament_id}/leaderboard",
    response_model=list[LeaderboardRow],
    responses=errors(404, 422),
)
def tournament_leaderboard(
    tournament_id: IdPath, db: Annotated[Database, Depends(get_database)]
) -> list[dict]:
    """The tournament's ratings and results so far (its finished matches only)."""
    with db.session() as session:
        views.get_tournament(session, tournament_id)  # a 404 for a tournament that is not there
        return views.leaderboard_rows(session, tournament_id=tournament_id)


@router.post(
    "/{tournament_id}/cancel",
    response_model=TournamentPublic,
    responses=errors(401, 403, 404, 409, 422),
)
def cancel_tournament(
    tournament_id: IdPath,
    user: Annotated[User, Depends(require_user)],
    db: Annotated[Database, Depends(get_database)],
) -> dict:
    """Cancel a pending or running tournament you created (an admin: any). Matches already
    played stay recorded; the worker stops at its next batch. A 409 if it already ended."""
    services.cancel_tournament(db, user, tournament_id)
    with db.session() as session:
        return views.get_tournament(session, tournament_id)
