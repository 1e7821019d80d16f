"""The ladder over HTTP: `GET /api/ladder` (its board), `GET /api/agents/{id}/rating-history`,
and the home page, which shows the default ladder's board.

Both JSON reads are conditional like the league's other reads (`web.conditional`): the ETag
comes from the ladder's version (`web.ladder.LadderState.version`) or the agent's snapshots,
looked up at most every `VSSS_PAGE_VERSION_TTL_S`, before any rows are read. `mode` and
`variation` name another ladder than the default (match/standard); an unknown value is a 422,
a ladder that does not exist a 404.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request, Response
from fastapi.responses import HTMLResponse
from markupsafe import Markup
from starlette.concurrency import run_in_threadpool

from league.db import Database
from web import charts
from web import ladder as ladder_views
from web.conditional import check, client_has, etag, not_modified, tagged
from web.deps import CachesDep, DatabaseDep, SessionDep, app_state, recent
from web.schemas import (
    IdPath,
    LadderModeQuery,
    LadderPublic,
    LadderVariationQuery,
    RatingPoint,
    errors,
)
from web.services import ServiceError
from web.templating import render

DEFAULT_MODE = ladder_views.DEFAULT_MODE
DEFAULT_VARIATION = ladder_views.DEFAULT_VARIATION

router = APIRouter(prefix="/api", tags=["ladder"])
pages = APIRouter(include_in_schema=False)


@router.get("/ladder", response_model=LadderPublic, responses=errors(404, 422))
def get_ladder(
    request: Request,
    response: Response,
    session: SessionDep,
    caches: CachesDep,
    mode: LadderModeQuery = DEFAULT_MODE,
    variation: LadderVariationQuery = DEFAULT_VARIATION,
) -> Any:
    """The ladder's board: one row per agent (its rating, 95 % interval `low`..`high`,
    games and last game), best first, then the roster's agents with no game yet; and how
    the board was fitted (`intervals`, `fitted_at`). The worker refits it as the ladder
    plays (a few seconds behind at most). Conditional: send its `ETag` back in
    `If-None-Match` for a 304."""
    state = recent(
        caches,
        session,
        ("ladder", mode, variation),
        lambda: ladder_views.ladder_state(session, mode=mode, variation=variation),
    )
    if state is None:
        raise ladder_views.no_ladder(mode, variation)
    tag = etag("ladder", mode, variation, state.version)
    return check(request, response, tag) or ladder_views.ladder_board(session, state)


@router.get(
    "/agents/{agent_id}/rating-history",
    response_model=list[RatingPoint],
    responses=errors(404, 422),
)
def get_rating_history(
    agent_id: IdPath,
    request: Request,
    response: Response,
    session: SessionDep,
    caches: CachesDep,
    mode: LadderModeQuery = DEFAULT_MODE,
    variation: LadderVariationQuery = DEFAULT_VARIATION,
) -> Any:
    """The agent's ladder rating each time it was computed, oldest first (empty before
    the first); conditional like `/api/ladder`."""
    ladder = ladder_views.require_ladder(session, mode=mode, variation=variation)
    version = recent(
        caches,
        session,
        ("rating-history", agent_id, ladder.id),
        lambda: ladder_views.history_version(session, agent_id, ladder.id),
    )
    if version is None:
        raise ServiceError(404, f"no agent with id {agent_id}")
    tag = etag("rating-history", agent_id, version)
    return check(request, response, tag) or ladder_views.rating_history(session, agent_id, ladder)


# --- the home page: the default ladder's board ------------------------------------------------


def _db_key(db: Database) -> tuple[str, int]:
    return (str(db.engine.url), id(db.engine))  # as `web.deps.recent` keys a session's league


def _page_ids(db: Database, state: ladder_views.LadderState | None) -> tuple[str, tuple]:
    """(ETag, page-cache key) of the home page: the fast and the slow path must agree."""
    version = None if state is None else state.version
    return etag("ladder-page", version), ("ladder-page", _db_key(db), version)


_VERSION_KEY = ("ladder", DEFAULT_MODE, DEFAULT_VARIATION)
_UNKNOWN = object()


@pages.get("/", response_class=HTMLResponse, name="home_page")
async def home_page(request: Request, db: DatabaseDep) -> Response:
    """The default ladder's board: every agent's rating with its interval, games and last
    game (a whole page per ladder version, and a 304 for a browser that holds it)."""
    caches = app_state(request).caches
    state = caches.versions.peek((*_db_key(db), *_VERSION_KEY), _UNKNOWN)
    if state is not _UNKNOWN:  # the fast path, on the event loop (see the leaderboard's)
        tag, key = _page_ids(db, state)
        if client_has(request.headers, tag):
            return not_modified(tag)
        if (cached := caches.board_pages.get(key)) is not None:
            return tagged(HTMLResponse(cached), tag)
    return await run_in_threadpool(_home_page, request, db)


def _home_page(request: Request, db: Database) -> Response:
    caches = app_state(request).caches
    with db.session() as session:
        state = caches.versions.get(
            (*_db_key(db), *_VERSION_KEY), lambda: ladder_views.ladder_state(session)
        )
        tag, key = _page_ids(db, state)
        if client_has(request.headers, tag):
            return not_modified(tag)
        # the rows are read only when the page of this version is to be built
        body = caches.board_pages.get(
            key,
            lambda: _ladder_page(
                request, state, [] if state is None else ladder_views.ladder_rows(session, state)
            ),
        )
    return tagged(HTMLResponse(body), tag)


def _ladder_page(
    request: Request, state: ladder_views.LadderState | None, rows: list[dict[str, Any]]
) -> bytes:
    caches = app_state(request).caches
    rated = [r for r in rows if r["rating"] is not None]
    for rank, row in enumerate(rated, start=1):
        row["rank"] = rank
    chart = None
    if rated:
        # the chart's data is its key: the same ratings never get drawn twice
        points = tuple((r["label"], r["rating"], r["low"], r["high"]) for r in rated)
        chart = caches.charts.get(
            ("ratings", *points),
            lambda: charts.ratings_chart(
                [p[0] for p in points],
                [p[1] for p in points],
                low=[p[2] for p in points],
                high=[p[3] for p in points],
            ),
        )
    response = render(
        request, "ladder.html", state=state, ladder=None if state is None else state.ladder,
        board=None if state is None else state.board, rated=rated,
        waiting=[r for r in rows if r["rating"] is None], chart=Markup(chart or ""),
    )  # fmt: skip
    return bytes(response.body)
