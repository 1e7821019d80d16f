"""The web service reads the boards the worker stored and never fits one in a request; the
pages say how new the board is; every page and JSON read answers a conditional GET."""

from __future__ import annotations

import re

import pytest
from sqlalchemy import delete

import analytics.ratings
import league.boards
import league.leaderboard
from league.boards import refresh_boards
from league.models import StoredBoard
from tests.web.conftest import play_small_tournament


@pytest.fixture
def no_fits(monkeypatch):
    """Any rating fit or board computation fails the request that tries it."""

    def refuse(*args, **kwargs):
        raise AssertionError("a request fitted ratings")

    for module, name in [
        (league.boards, "fit_board"),
        (league.boards, "board_frame"),
        (league.leaderboard, "board_frame"),
        (league.leaderboard, "davidson_ratings"),
        (league.leaderboard, "davidson_analytic"),
        (analytics.ratings, "fit_davidson"),
        (analytics.ratings, "davidson_ratings"),
    ]:
        monkeypatch.setattr(module, name, refuse)


def text(response) -> str:
    """The page's text with its whitespace runs as one space."""
    return re.sub(r"\s+", " ", response.text)


def test_no_request_fits_ratings(web, played, no_fits):
    for path in [
        "/", "/leaderboard?sort=games&order=asc", f"/tournaments/{played}", "/agents/1",
        "/matches/1", "/api/leaderboard", f"/api/tournaments/{played}/leaderboard",
        "/api/head-to-head", f"/api/head-to-head?tournament={played}",
        f"/api/tournaments/{played}",
    ]:  # fmt: skip
        response = web.client.get(path)
        assert response.status_code == 200, (path, response.text[:300])
    rows = web.client.get("/api/leaderboard").json()
    assert sorted(r["agent"] for r in rows) == ["random", "scripted"]
    assert web.client.get(f"/api/tournaments/{played}").json()["pairings"]


def test_the_page_says_how_new_the_board_is(web, played, play):
    note = text(web.client.get("/leaderboard"))
    assert "Fitted over 2 matches" in note and "Intervals: bootstrap" in note
    assert "recorded since" not in note
    play(("scripted", "still"))  # recorded, and the boards refitted as the worker would
    assert "Fitted over 4 matches" in text(web.client.get("/leaderboard"))


def test_a_board_behind_its_matches_says_so_and_a_missing_one_is_being_fitted(web, played):
    play_small_tournament(web.db, web.data_dir, ("scripted", "still"), refit=False)
    page = text(web.client.get("/leaderboard"))
    assert "Fitted over 2 matches" in page and "2 more matches were recorded since" in page
    with web.db.session() as session:
        session.execute(delete(StoredBoard))
    page = text(web.client.get("/leaderboard"))
    assert "is being fitted by the tournament worker" in page and 'id="leaderboard"' not in page
    assert web.client.get("/api/leaderboard").json() == []


@pytest.mark.parametrize(
    "path",
    ["/", "/leaderboard", "/leaderboard?sort=agent", "/tournaments/{t}", "/agents/1", "/matches/1",
     "/api/leaderboard", "/api/tournaments/{t}/leaderboard", "/api/head-to-head",
     # tagged by their body (web.conditional.ConditionalGet)
     "/agents", "/tournaments", "/api/matches/1", "/api/tournaments/{t}", "/api/agents"],
)  # fmt: skip
def test_a_conditional_get_is_answered_304_until_the_page_changes(web, played, path):
    path = path.format(t=played)
    first = web.client.get(path)
    tag = first.headers["etag"]
    assert first.status_code == 200 and first.headers["cache-control"] == "no-cache"
    again = web.client.get(path, headers={"If-None-Match": tag})
    assert again.status_code == 304 and again.content == b"" and again.headers["etag"] == tag
    assert "content-security-policy" in again.headers  # the guards' headers still apply
    listed = web.client.get(path, headers={"If-None-Match": f'"other", {tag}'})
    assert listed.status_code == 304
    for other in ['"not-it"', "garbage", ""]:
        assert web.client.get(path, headers={"If-None-Match": other}).status_code == 200
    head = web.client.head(path, headers={"If-None-Match": tag})
    assert head.status_code == 304


def test_a_new_board_is_a_new_etag(web, played, play):
    tags = {p: web.client.get(p).headers["etag"] for p in ("/leaderboard", "/api/leaderboard")}
    play(("scripted", "still"))
    for path, tag in tags.items():
        response = web.client.get(path, headers={"If-None-Match": tag})
        assert response.status_code == 200 and response.headers["etag"] != tag
        assert "still" in response.text


def test_errors_and_writes_carry_no_etag(web, played):
    assert "etag" not in web.client.get("/matches/999999").headers
    assert "etag" not in web.client.get("/api/tournaments/999999").headers
    posted = web.client.post("/api/tournaments", json={})
    assert posted.status_code in (401, 422) and "etag" not in posted.headers


def test_a_busy_page_looks_its_version_up_once_per_ttl(web, played, play, monkeypatch):
    from web import views
    from web.deps import Recent

    looked = []
    real = views.board_view

    def counted(*args, **kwargs):
        looked.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(views, "board_view", counted)
    web.client.app.state.web.caches.versions = Recent(ttl_s=3600.0)
    first = web.client.get("/leaderboard").text
    for _ in range(5):
        assert web.client.get("/leaderboard").text == first
    assert len(looked) == 1  # one lookup for six views
    play(("scripted", "still"))
    assert "still" not in web.client.get("/leaderboard").text  # shown late, by at most the ttl
    web.client.app.state.web.caches.versions = Recent(ttl_s=0.0)
    assert "still" in web.client.get("/leaderboard").text


def test_recent_values_expire():
    import time

    from web.deps import Recent

    recent, calls = Recent(ttl_s=0.05, size=2), []
    assert recent.get("a", lambda: calls.append(1) or 1) == 1
    assert recent.get("a", lambda: calls.append(2) or 2) == 1
    time.sleep(0.06)
    assert recent.get("a", lambda: calls.append(3) or 3) == 3
    recent.get("b", lambda: 0), recent.get("c", lambda: 0)  # past size: "a" goes
    assert recent.get("a", lambda: 4) == 4 and calls == [1, 3]


@pytest.mark.parametrize(
    "path", ["/", "/leaderboard", "/tournaments/{t}", "/agents/1", "/matches/1"]
)
def test_the_cached_fast_path_serves_the_same_page_and_304(web, played, path):
    from web.deps import Recent

    path = path.format(t=played)
    web.client.app.state.web.caches.versions = Recent(ttl_s=3600.0)
    first = web.client.get(path)  # looked up and rendered (in a thread)
    again = web.client.get(path)  # from the caches, on the event loop
    assert first.status_code == again.status_code == 200
    assert again.text == first.text and again.headers["etag"] == first.headers["etag"]
    held = web.client.get(path, headers={"If-None-Match": first.headers["etag"]})
    assert held.status_code == 304 and held.content == b""


def test_an_analytic_board_says_so_until_its_bootstrap(web, played):
    from league.boards import refit

    with web.db.session() as session:
        session.execute(delete(StoredBoard))
    refit(web.db, None, intervals="analytic")
    page = text(web.client.get("/leaderboard"))
    assert "Intervals: analytic" in page and "none has run yet" in page
    assert "95 % analytic intervals" in page
    refresh_boards(web.db)
    page = text(web.client.get("/leaderboard"))
    assert "Intervals: bootstrap" in page and "95 % bootstrap intervals" in page
