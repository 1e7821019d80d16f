"""The HTML pages: the leaderboard, agents, tournaments and matches, and the forms that write
(the home page, the ladder's board, is `web.routes.ladder`'s).

Server-rendered (Jinja2, autoescaped) and usable without JavaScript: tables sort through
header links, a tournament that is still going refreshes itself with
`<meta http-equiv="refresh">`, and every form posts and then redirects (303). Reads come from
`web.views` (the dicts the JSON API returns), writes go through `web.services` with the API
token typed into the form; a refused form is shown again with the message and the 4xx status
the service chose. Charts are inline SVG from `web.charts`.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable
from html import escape
from http import HTTPStatus
from typing import Annotated, Any
from urllib.parse import urlencode

from fastapi import APIRouter, File, Form, Path, Query, Request, UploadFile
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from markupsafe import Markup
from starlette.concurrency import run_in_threadpool

from arena.variation import PROFILES
from league.db import Database
from league.models import User
from league.queries import events_frame
from league.tournaments import FINAL_STATUSES
from web import charts, services, views
from web import ladder as ladder_views
from web.conditional import client_has, conditional, etag, not_modified, tagged
from web.deps import DatabaseDep, SettingsDep, app_state, user_for_token
from web.presenters import (
    MODES,
    ScheduleForm,
    builtin_choices,
    manifest_rows,
    normalise_sort,
    result_for,
    sort_leaderboard,
)
from web.routes.replays import viewer_fragment
from web.schemas import MAX_ID
from web.services import ServiceError
from web.templating import render as _render

log = logging.getLogger("vsss.web.pages")
router = APIRouter(include_in_schema=False)

Id = Annotated[int, Path(ge=1, le=MAX_ID, description="a record id")]
Page = Annotated[int, Query(ge=1, le=views.MAX_PAGE)]
Token = Annotated[str, Form()]
PER_PAGE = 50
EVENTS_PER_PAGE = 100
RESULTS_PER_PAGE = 100
MAX_MESSAGE = 300  # a ?msg= flash is cut to this many characters
TREND_MATCHES = 200  # the agent page charts its latest matches
MAX_CACHED_RESULTS_PAGE = 20  # a tournament's results pages kept, at most
_STALE = object()  # no fresh version known


# --- rendering --------------------------------------------------------------------------------


def _db_key(db: Database) -> tuple[str, int]:
    """Which league a cached page belongs to (one process may serve several, as tests do)."""
    return (str(db.engine.url), id(db.engine))


def _recent(request: Request, db: Database, key: tuple, look_up: Callable[[], Any]) -> Any:
    """`look_up()` (a version a page is keyed by), reused for `page_version_ttl_s`."""
    return app_state(request).caches.versions.get((*_db_key(db), *key), look_up)


def _board_page_ids(
    request: Request, db: Database, board: views.BoardView, sort: str, order: str
) -> tuple[str, tuple]:
    """(ETag, page-cache key) of a leaderboard page: the fast and the slow path must agree."""
    parts = (board.version, request.url.path, sort, order)
    return etag("board-page", *parts), ("board-page", _db_key(db), *parts)


def _tournament_page_ids(
    db: Database, tournament_id: int, page: int, version: Any, board: views.BoardView
) -> tuple[str, tuple]:
    """(ETag, page-cache key) of a tournament page (see `_board_page_ids`)."""
    parts = (tournament_id, page, version, board.version)
    return etag("tournament-page", *parts), ("tournament-page", _db_key(db), *parts)


def _last_page(total: int, per_page: int) -> int:
    return max(1, -(-total // per_page))


# What a cached page may depend on is its key: the league's version and the parameters the
# route validated (a page number within the real pages, a known sort column), never the raw
# query string or the Host header, so crafted requests cannot multiply a page's entries and
# evict the real ones. Pages hold no absolute URL; the one a match page needs (the Rerun
# viewer, on another origin, fetches the replay) is put into each response, not the cache.


def error_page(request: Request, status: int, message: str) -> HTMLResponse:
    """The HTML error page for every non-/api error (web.app calls it)."""
    try:
        title = HTTPStatus(status).phrase
    except ValueError:
        title = "Error"
    try:
        return _render(
            request, "error.html", status=status, code=status, title=title, message=message
        )
    except Exception:  # the error page itself must never fail
        log.exception("the error page could not be rendered")
        body = f"<!doctype html><title>{status}</title><h1>{status}</h1><p>{escape(message)}</p>"
        return HTMLResponse(body, status_code=status)


def _redirect(url: str, **query: str) -> RedirectResponse:
    return RedirectResponse(f"{url}?{urlencode(query)}" if query else url, status_code=303)


def _user(db: Database, token: str) -> User:
    """The user of a form's token, or a 401 the page shows beside the form."""
    if not token.strip():
        raise ServiceError(401, "enter your API token (from `vsss users create`) to do this")
    user = user_for_token(db, token)
    if user is None:
        raise ServiceError(401, "the API token is not valid (unknown or revoked)")
    return user


# --- leaderboard ------------------------------------------------------------------------------


@router.get("/leaderboard", response_class=HTMLResponse, name="leaderboard_page")
async def leaderboard_page(
    request: Request,
    db: DatabaseDep,
    sort: str | None = None,
    order: str | None = None,
) -> Response:
    """Every agent that played, by Elo (or the column asked for), as the worker last fitted
    the board; a whole page per board version, and a 304 for a browser that holds it."""
    caches = app_state(request).caches
    sort, order = normalise_sort(sort, order)  # unknown values: the default table
    board = caches.versions.peek((*_db_key(db), "board", None))
    if board is not None:  # the fast path, on the event loop: nothing to look up or render
        tag, key = _board_page_ids(request, db, board, sort, order)
        if client_has(request.headers, tag):
            return not_modified(tag)
        if (cached := caches.board_pages.get(key)) is not None:
            return tagged(HTMLResponse(cached), tag)
    return await run_in_threadpool(_leaderboard_page, request, db, sort, order)


def _leaderboard_page(request: Request, db: Database, sort: str, order: str) -> Response:
    caches = app_state(request).caches
    with db.session() as session:
        board = _recent(request, db, ("board", None), lambda: views.board_view(session))
        tag, key = _board_page_ids(request, db, board, sort, order)
        if client_has(request.headers, tag):
            return not_modified(tag)
        # a whole page at one board version: a busy page costs a lookup, not a render
        # built once per version however many ask at once (the others wait for it)
        cached = caches.board_pages.get(key, lambda: _board_page(
            request, board, [dict(r) for r in views.leaderboard_rows(session)],
            sort=sort, order=order,
        ))  # fmt: skip
    return tagged(HTMLResponse(cached), tag)


def _board_page(
    request: Request, board: views.BoardView, rows: list[dict[str, Any]], *, sort: str, order: str
) -> bytes:
    caches = app_state(request).caches
    for rank, row in enumerate(rows, start=1):
        row["rank"] = rank
    chart = None
    if rows:
        # the chart's data is its key: the same ratings never get drawn twice
        points = ((r["agent"], r["elo"], r["elo_low"], r["elo_high"]) for r in rows)
        chart = caches.charts.get(
            ("ratings", *points),
            lambda: charts.ratings_chart(
                [r["agent"] for r in rows],
                [r["elo"] for r in rows],
                low=[r["elo_low"] for r in rows],
                high=[r["elo_high"] for r in rows],
            ),
        )
    table = sort_leaderboard(rows, sort=sort, order=order)
    response = _render(
        request, "leaderboard.html", table=table, chart=Markup(chart or ""), board=board
    )
    return bytes(response.body)


# --- agents -----------------------------------------------------------------------------------


def _agents(request: Request, db: Database, *, status: int = 200, **extra: Any) -> HTMLResponse:
    with db.session() as session:
        agents = views.list_agents(session, include_retired=True)
    return _render(request, "agents.html", status=status, agents=agents, **extra)


@router.get("/agents", response_class=HTMLResponse, name="agents_page")
def agents_page(request: Request, db: DatabaseDep, msg: str | None = None) -> HTMLResponse:
    """The registered agents and the upload form."""
    return _agents(request, db, message=_flash(msg))


@router.post("/agents/upload", response_class=HTMLResponse)
def upload_page(
    request: Request,
    db: DatabaseDep,
    cfg: SettingsDep,
    token: Token = "",
    bundle: Annotated[UploadFile | None, File()] = None,
    ladder: Annotated[bool, Form()] = True,
) -> Response:
    """Upload a bundle with the form's token (and whether it joins the ladder); on success,
    go to the new agent's page."""
    try:
        user = _user(db, token)
        if bundle is None or not bundle.filename:
            raise ServiceError(422, "choose a bundle (.zip) to upload")
        data = bundle.file.read(cfg.max_upload_bytes + 1)
        agent, created = services.upload_agent(db, cfg, user, data, ladder=ladder)
    except ServiceError as err:
        return _agents(request, db, status=err.status, error=err.message)
    url = str(request.url_for("agent_page", agent_id=agent.id))
    return _redirect(url) if created else _redirect(url, msg="this bundle was already registered")


def _agent(
    request: Request, db: Database, *, agent_id: int, status: int = 200, page: int = 1,
    cache: bool = False, version: Any = _STALE, **extra: Any,
) -> HTMLResponse:  # fmt: skip
    """The agent page; with `cache`, kept by the agent's version (`views.agent_version`: a
    match of its that starts or ends, or its retirement, makes a new one), the one given or
    else read first (the page is then at least as new as its key)."""
    caches = app_state(request).caches
    with db.session() as session:
        if version is _STALE:
            version = views.agent_version(session, agent_id)
        key = ("agent-page", _db_key(db), agent_id, page, version)
        if cache and version is not None:
            cached = caches.pages.get(key)
            if cached is not None:
                return HTMLResponse(cached)
        agent = views.get_agent(session, agent_id)
        matches = views.list_matches(session, agent_id=agent_id, page=page, per_page=PER_PAGE)

        def draw() -> str | None:
            kpis = views.agent_trend(session, agent_id, last=TREND_MATCHES)
            if not kpis["goals"]:
                return None
            return charts.kpi_trend_chart(
                kpis["goals"], kpis["goals_against"], possession=kpis["possession"]
            )

        # drawn once per version of the agent (whichever page of it asks), not per view
        trend = caches.charts.get(("agent-trend", _db_key(db), agent_id, version), draw)
        ladder = ladder_views.agent_ladder(session, agent_id)
    history = None
    if ladder is not None and ladder["history"]:
        history = caches.charts.get(
            ("rating-history", _db_key(db), agent_id, version),
            lambda: ladder_views.history_chart(ladder["history"]),
        )
    for m in matches["items"]:
        m["result"] = result_for(m, agent_id)
    response = _render(
        request, "agent.html", status=status, agent=agent, matches=matches,
        trend=Markup(trend or ""), manifest=manifest_rows(agent["manifest"]), ladder=ladder,
        history=Markup(history or ""), **extra,
    )  # fmt: skip
    if cache and page <= _last_page(matches["total"], PER_PAGE):
        caches.pages.put(key, bytes(response.body))
    return response


@router.get("/agents/{agent_id}", response_class=HTMLResponse, name="agent_page")
async def agent_page(
    request: Request,
    agent_id: Id,
    db: DatabaseDep,
    page: Page = 1,
    msg: str | None = None,
) -> HTMLResponse:
    """One agent: its manifest, its ladder rating history and placement, its matches and KPI
    trends (a 304 for a browser that holds the page at the agent's version)."""
    if msg:  # a note after a redirect: shown once, not kept
        return await run_in_threadpool(
            functools.partial(_agent, request, db, agent_id=agent_id, page=page,
                              message=_flash(msg))
        )  # fmt: skip
    caches = app_state(request).caches
    version = caches.versions.peek((*_db_key(db), "agent", agent_id), _STALE)
    if version is not _STALE and version is not None:  # the fast path (see the board's)
        tag = etag("agent-page", agent_id, page, version)
        if client_has(request.headers, tag):
            return not_modified(tag)
        key = ("agent-page", _db_key(db), agent_id, page, version)
        if (cached := caches.pages.get(key)) is not None:
            return tagged(HTMLResponse(cached), tag)
    return await run_in_threadpool(_agent_page, request, db, agent_id, page)


def _agent_page(request: Request, db: Database, agent_id: int, page: int) -> Response:
    with db.session() as session:
        version = _recent(
            request, db, ("agent", agent_id), lambda: views.agent_version(session, agent_id)
        )
    tag = etag("agent-page", agent_id, page, version)
    if client_has(request.headers, tag):
        return not_modified(tag)
    if page == 1 and version is not None:  # the busy page: built once per version
        key = ("agent-page", _db_key(db), agent_id, page, version)
        body = app_state(request).caches.pages.get(key, lambda: bytes(
            _agent(request, db, agent_id=agent_id, page=page, version=version).body
        ))  # fmt: skip
        return tagged(HTMLResponse(body), tag)
    return conditional(
        request, tag,
        lambda: _agent(request, db, agent_id=agent_id, page=page, cache=True, version=version),
    )  # fmt: skip


@router.post("/agents/{agent_id}/delete", response_class=HTMLResponse)
def delete_agent_page(
    request: Request, agent_id: Id, db: DatabaseDep, cfg: SettingsDep, token: Token = ""
) -> Response:
    """Delete the agent (or retire it, when results refer to it), then list the agents."""
    with db.session() as session:
        label = views.get_agent(session, agent_id)["label"]
    try:
        outcome = services.delete_agent(db, cfg, _user(db, token), agent_id)
    except ServiceError as err:
        if err.status == 404:
            raise
        return _agent(request, db, agent_id=agent_id, status=err.status, error=err.message)
    return _redirect(str(request.url_for("agents_page")), msg=f"{label} was {outcome}")


@router.post("/agents/{agent_id}/ladder", response_class=HTMLResponse)
def agent_ladder_page(
    request: Request,
    agent_id: Id,
    db: DatabaseDep,
    token: Token = "",
    ladder: Annotated[bool, Form()] = False,
) -> Response:
    """Put the agent on the standing ladder or take it off (its owner or an admin), then show
    its page again."""
    try:
        agent = services.set_ladder(db, _user(db, token), agent_id, ladder)
    except ServiceError as err:
        if err.status == 404:
            raise
        return _agent(request, db, agent_id=agent_id, status=err.status, error=err.message)
    note = "joined the ladder" if agent.ladder else "left the ladder (its games stay on the board)"
    url = str(request.url_for("agent_page", agent_id=agent_id))
    return _redirect(url, msg=f"{agent.label} {note}")


# --- tournaments ------------------------------------------------------------------------------


def _tournaments(
    request: Request, db: Database, *, form: ScheduleForm, status: int = 200, page: int = 1,
    **extra: Any,
) -> HTMLResponse:  # fmt: skip
    with db.session() as session:
        tournaments = views.list_tournaments(session, page=page, per_page=PER_PAGE)
        agents = views.list_agents(session, include_retired=True)
    choices = [(str(a["id"]), a["label"]) for a in agents if not a["retired"]]
    choices += builtin_choices(a["label"] for a in agents)
    return _render(
        request, "tournaments.html", status=status, tournaments=tournaments, choices=choices,
        form=form, modes=MODES, formats=services.FORMATS, variations=PROFILES, **extra,
    )  # fmt: skip


@router.get("/tournaments", response_class=HTMLResponse, name="tournaments_page")
def tournaments_page(request: Request, db: DatabaseDep, page: Page = 1) -> HTMLResponse:
    """The tournaments, newest first, and the form that schedules one."""
    return _tournaments(request, db, page=page, form=ScheduleForm())


@router.post("/tournaments/new", response_class=HTMLResponse)
def schedule_page(
    request: Request,
    db: DatabaseDep,
    token: Token = "",
    agents: Annotated[list[str] | None, Form()] = None,
    matches_per_pair: Annotated[str, Form()] = "10",
    steps: Annotated[str, Form()] = "",
    seed: Annotated[str, Form()] = "1",
    mode: Annotated[str, Form()] = "match",
    format: Annotated[str, Form()] = "round-robin",
    name: Annotated[str, Form()] = "",
    variation: Annotated[str, Form()] = "",
) -> Response:
    """Schedule a tournament from the form; the worker plays it."""
    form = ScheduleForm(
        agents=tuple(agents or ()), matches_per_pair=matches_per_pair, steps=steps, seed=seed,
        mode=mode, format=format, name=name, variation=variation,
    )  # fmt: skip
    try:
        user = _user(db, token)
        tid = services.schedule_tournament(db, user, **form.arguments(max_id=MAX_ID))
    except ServiceError as err:
        return _tournaments(request, db, form=form, status=err.status, error=err.message)
    return _redirect(str(request.url_for("tournament_page", tournament_id=tid)))


def _tournament(
    request: Request, db: Database, *, tournament_id: int, status: int = 200, page: int = 1,
    **extra: Any,
) -> HTMLResponse:  # fmt: skip
    with db.session() as session:
        tournament = views.get_tournament(session, tournament_id)
        board_info = views.board_view(session, tournament_id)
        board, h2h = views.board_content(session, tournament_id)
        results = views.list_matches(
            session, tournament_id=tournament_id, page=page, per_page=RESULTS_PER_PAGE
        )
    h2h = dict(h2h)
    h2h["colours"] = [[charts.score_colour(s) for s in row] for row in h2h["score"]]
    final = tournament["status"] in FINAL_STATUSES
    return _render(
        request, "tournament.html", status=status, t=tournament, board=board, h2h=h2h,
        board_info=board_info, results=results, final=final, **extra,
    )  # fmt: skip


@router.get("/tournaments/{tournament_id}", response_class=HTMLResponse, name="tournament_page")
async def tournament_page(
    request: Request, tournament_id: Id, db: DatabaseDep, page: Page = 1
) -> Response:
    """One tournament: status and progress, head-to-head, standings and results; kept by
    its version and its board's (a page refreshing every 3 s costs a lookup, or a 304)."""
    caches = app_state(request).caches
    found = caches.versions.peek((*_db_key(db), "tournament", tournament_id))
    if found is not None and found[0] is not None:  # the fast path (see the board's)
        version, board = found
        tag, key = _tournament_page_ids(db, tournament_id, page, version, board)
        if client_has(request.headers, tag):
            return not_modified(tag)
        if (cached := caches.pages.get(key)) is not None:
            return tagged(HTMLResponse(cached), tag)
    return await run_in_threadpool(_tournament_page, request, db, tournament_id, page)


def _tournament_page(request: Request, db: Database, tournament_id: int, page: int) -> Response:
    caches = app_state(request).caches
    with db.session() as session:
        version, board = _recent(request, db, ("tournament", tournament_id), lambda: (
            views.tournament_version(session, tournament_id),
            views.board_view(session, tournament_id),
        ))  # fmt: skip
    if version is None:
        raise ServiceError(404, f"no tournament with id {tournament_id}")
    tag, key = _tournament_page_ids(db, tournament_id, page, version, board)
    if client_has(request.headers, tag):
        return not_modified(tag)

    def build() -> bytes:
        return bytes(_tournament(request, db, tournament_id=tournament_id, page=page).body)

    if page <= MAX_CACHED_RESULTS_PAGE:  # built once per version; crafted pages take no room
        return tagged(HTMLResponse(caches.pages.get(key, build)), tag)
    return tagged(HTMLResponse(build()), tag)


@router.post("/tournaments/{tournament_id}/cancel", response_class=HTMLResponse)
def cancel_page(
    request: Request, tournament_id: Id, db: DatabaseDep, token: Token = ""
) -> Response:
    """Cancel a tournament that has not finished; played matches stay recorded."""
    try:
        services.cancel_tournament(db, _user(db, token), tournament_id)
    except ServiceError as err:
        if err.status == 404:
            raise
        return _tournament(
            request, db, tournament_id=tournament_id, status=err.status, error=err.message
        )
    return _redirect(str(request.url_for("tournament_page", tournament_id=tournament_id)))


# --- matches ----------------------------------------------------------------------------------


@router.get("/matches/{match_id}", response_class=HTMLResponse, name="match_page")
async def match_page(
    request: Request, match_id: Id, db: DatabaseDep, events_page: Page = 1
) -> Response:
    """One match: the score, team and robot KPIs, possession, zones, events and the replay
    (a 304 for a browser that holds the page of the match as it is)."""
    state = app_state(request)
    version = state.caches.versions.peek((*_db_key(db), "match", match_id))
    if version is not None and version[0] in ("finished", "failed"):  # the fast path
        tag = etag("match-page", match_id, events_page, version, str(request.base_url),
                   state.viewer_url)  # fmt: skip
        if client_has(request.headers, tag):
            return not_modified(tag)
        key = ("match-page", _db_key(db), match_id, events_page)
        if (body := state.caches.pages.get(key)) is not None:
            return tagged(_with_replay(request, match_id, body), tag)
    return await run_in_threadpool(_match_page_checked, request, db, match_id, events_page)


def _match_page_checked(
    request: Request, db: Database, match_id: int, events_page: int
) -> Response:
    with db.session() as session:
        version = _recent(
            request, db, ("match", match_id), lambda: views.match_version(session, match_id)
        )
    tag = etag("match-page", match_id, events_page, version, str(request.base_url),
               app_state(request).viewer_url)  # fmt: skip
    return conditional(request, tag, lambda: _match_page(request, db, match_id, events_page))


def _match_page(request: Request, db: Database, match_id: int, events_page: int) -> HTMLResponse:
    caches = app_state(request).caches
    key = ("match-page", _db_key(db), match_id, events_page)
    # only recorded matches are kept (they never change), and only their real events pages
    cached = caches.pages.get(key)
    if cached is None:
        body, final = _match_body(request, db, match_id=match_id, events_page=events_page)
        if final:
            caches.pages.put(key, body)
    else:
        body = cached
    return _with_replay(request, match_id, body)


def _with_replay(request: Request, match_id: int, body: bytes) -> HTMLResponse:
    # the replay section names this server's absolute URL (the viewer wants one): it is
    # rendered for each request, never kept in the cache
    replay = viewer_fragment(request, match_id, viewer_url=app_state(request).viewer_url)
    return HTMLResponse(body.replace(REPLAY_SLOT.encode(), replay.encode(), 1))


REPLAY_SLOT = "<!-- the replay section -->"  # a comment: page text is escaped, never this


def _match_body(
    request: Request, db: Database, *, match_id: int, events_page: int
) -> tuple[bytes, bool]:
    """The match page with `REPLAY_SLOT` where the replay goes; whether it may be kept."""
    caches = app_state(request).caches
    with db.session() as session:
        match = views.get_match(
            session, match_id, events_page=events_page, events_per_page=EVENTS_PER_PAGE
        )
        labels = {"blue": match["blue"]["label"], "yellow": match["yellow"]["label"]}

        def draw() -> tuple[str | None, list[str]]:
            steps = match["steps"] or 0
            timeline = None
            if steps:
                segments = charts.possession_segments(events_frame(session, match_id), steps=steps)
                dt_s = float(match["arena"].get("dt_s", 0.025))
                timeline = charts.possession_timeline(segments, steps=steps, dt_s=dt_s)
            zones = [
                charts.zones_heatmap(k["zones"], side=k["side"], label=labels[k["side"]])
                for k in match["team_kpis"]
            ]
            return timeline, zones

        # a recorded match never changes: its charts are drawn once
        final = match["status"] in ("finished", "failed")
        timeline, zones = (
            caches.charts.get(("match", _db_key(db), match_id), draw) if final else draw()
        )
    zones = [Markup(z) for z in zones]
    response = _render(
        request, "match.html", m=match, labels=labels, timeline=Markup(timeline or ""),
        zones=zones, replay=Markup(REPLAY_SLOT),
    )  # fmt: skip
    events = match["events"]
    keep = final and events_page <= _last_page(events["total"], EVENTS_PER_PAGE)
    return bytes(response.body), keep


def _flash(message: str | None) -> str | None:
    """A `?msg=` note from a redirect, cut short (it is only ever escaped text)."""
    return message[:MAX_MESSAGE] if message else None
