"""The ladder on the pages: the home page shows the default ladder's board (or says plainly
that there is no ladder, or no game on it yet), the league's board stays at /leaderboard, an
agent page shows its ladder rating history and placement, and the upload form can keep an
agent off the ladder."""

from __future__ import annotations

import re

import pytest
from ladder_setup import make_ladder, play_ladder_pairs
from sqlalchemy import select
from test_pages import assert_svg, figure_svg, table, text_of

from league.ladder import find_ladder, roster
from league.models import Agent

PAIRS = [("scripted", "random"), ("scripted", "still"), ("random", "still")]


@pytest.fixture
def ladder(web) -> int:
    return play_ladder_pairs(web.db, web.data_dir, PAIRS)


def agent_id(web, name: str) -> int:
    with web.db.session() as session:
        return session.scalars(select(Agent.id).where(Agent.name == name)).one()


def words(html: str) -> str:
    """The page's text, tags removed and whitespace runs as one space."""
    return " ".join(re.sub(r"<[^>]+>", " ", html).split())


# --- the home page ------------------------------------------------------------------------------


def test_the_home_page_is_the_ladders_board(web, ladder, played):
    html = web.client.get("/").text
    assert "<h1>Ladder</h1>" in html
    assert re.search(r'<a href="/"\s+aria-current="page">Ladder</a>', html)
    header, *rows = table(html, "ladder")
    assert header == ["#", "Agent", "Elo (95 % interval)", "Games", "Last game"]
    api = web.client.get("/api/ladder").json()["rows"]
    rated = [r for r in api if r["rating"] is not None]
    assert [r[1] for r in rows] == [r["label"] for r in rated]
    for shown, row in zip(rows, rated, strict=True):
        assert shown[2] == f"{row['rating']:,.0f} [{row['low']:,.0f}, {row['high']:,.0f}]"
        assert shown[3] == str(row["games"]) == "4"
        assert re.fullmatch(r"\d{4}-\d\d-\d\d \d\d:\d\d UTC", shown[4])
    assert f'href="/agents/{agent_id(web, "scripted")}"' in html
    chart = figure_svg(html, "ratings-chart")
    assert_svg(chart)
    assert all(label in chart for label in ("scripted", "random", "still"))
    # the built-in that has not played yet waits for its placement pairs
    assert "Waiting for placement" in html and text_of(html, r'id="ladder-waiting">(.*?)</section>')
    assert "chase" in text_of(html, r'id="ladder-waiting">(.*?)</section>')
    assert 'href="/leaderboard"' in html


def test_the_leagues_board_stays_at_leaderboard(web, ladder, played):
    html = web.client.get("/leaderboard").text
    assert "<h1>Leaderboard</h1>" in html
    assert re.search(r'<a href="/leaderboard"\s+aria-current="page">Leaderboard</a>', html)
    _, *rows = table(html, "leaderboard")
    # every finished match: the ladder's six and the small tournament's two
    assert sorted(r[1] for r in rows) == ["random", "scripted", "still"]


def test_without_a_ladder_the_home_page_says_so(web, played):
    response = web.client.get("/")
    assert response.status_code == 200
    text = words(response.text)
    assert "There is no ladder yet." in text
    assert "vsss serve" in text and "vsss ladder run" in text
    assert 'id="ladder"' not in response.text and 'href="/leaderboard"' in response.text


def test_a_ladder_with_no_games_yet_says_so(web):
    make_ladder(web.db)
    text = words(web.client.get("/").text)
    assert "The ladder has no games yet." in text
    assert "4 agents are on its roster, waiting for the worker to play their placement pairs" in (
        text
    )
    assert "vsss worker" in text


def test_a_ladder_whose_board_is_not_fitted_yet_says_so(web):
    play_ladder_pairs(web.db, web.data_dir, PAIRS[:1], refit=False)
    text = words(web.client.get("/").text)
    assert "The ladder has no games yet on its board (it is being fitted)." in text
    assert "The board of 2 recorded matches is being fitted" in text


def test_the_home_page_answers_a_conditional_get_and_follows_new_games(web, ladder):
    first = web.client.get("/")
    tag = first.headers["etag"]
    assert web.client.get("/", headers={"If-None-Match": tag}).status_code == 304
    assert "chase" not in table(first.text, "ladder")[1:][0]
    play_ladder_pairs(web.db, web.data_dir, [("chase", "still")])
    again = web.client.get("/", headers={"If-None-Match": tag})
    assert again.status_code == 200 and again.headers["etag"] != tag
    assert "chase" in [r[1] for r in table(again.text, "ladder")[1:]]
    assert "Waiting for placement" not in again.text


# --- an agent page -----------------------------------------------------------------------------


def test_an_agent_page_shows_its_rating_history_and_placement(web, ladder):
    play_ladder_pairs(web.db, web.data_dir, [("random", "scripted")])
    html = web.client.get(f"/agents/{agent_id(web, 'still')}").text
    section = text_of(html, r'<section id="ladder">(.*?)</section>')
    assert "On the match/standard ladder" in section
    assert text_of(html, r'<span id="placement">(.*?)</span>') == "Placement: 2 of 3 pairs played"
    chart = figure_svg(html, "rating-history")
    assert_svg(chart)
    assert 'aria-label="Ladder rating over time, with 95 % intervals"' in chart
    assert len(re.findall(r'h0(?=[M"])', chart)) == 2  # a dot per snapshot, on a line
    scripted = web.client.get(f"/agents/{agent_id(web, 'scripted')}").text
    placed = text_of(scripted, r'<span id="placement">(.*?)</span>')
    assert placed == "Placed: 3 pairs played (placement takes 3)"


def test_an_agent_with_no_ladder_game_has_no_chart_yet(web, ladder):
    html = web.client.get(f"/agents/{agent_id(web, 'chase')}").text
    assert text_of(html, r'<span id="placement">(.*?)</span>') == "Placement: 0 of 3 pairs played"
    assert "No ladder rating yet" in html and 'id="rating-history"' not in html


def test_an_agent_with_games_but_no_snapshot_yet_says_when_it_comes(web):
    play_ladder_pairs(web.db, web.data_dir, [("still", "random")], refit=False)
    html = web.client.get(f"/agents/{agent_id(web, 'still')}").text
    assert text_of(html, r'<span id="placement">(.*?)</span>') == "Placement: 1 of 3 pairs played"
    assert "No rating history yet" in html and "every 2 minutes" in html
    assert 'id="rating-history"' not in html


def test_an_agent_page_says_when_it_is_off_the_ladder(web, ladder):
    with web.db.session() as session:
        session.get(Agent, agent_id(web, "still")).ladder = False
    html = web.client.get(f"/agents/{agent_id(web, 'still')}").text
    assert "Off the ladder: its owner kept it off." in words(html)
    assert 'id="rating-history"' in html  # its games stay, and so does its history


def test_an_agent_page_without_a_ladder_says_so(web, played):
    html = web.client.get(f"/agents/{agent_id(web, 'scripted')}").text
    assert "There is no ladder yet" in text_of(html, r'<section id="ladder">(.*?)</section>')


def test_the_agent_page_follows_a_new_snapshot(web, ladder):
    path = f"/agents/{agent_id(web, 'still')}"
    tag = web.client.get(path).headers["etag"]
    assert web.client.get(path, headers={"If-None-Match": tag}).status_code == 304
    play_ladder_pairs(web.db, web.data_dir, [("random", "scripted")])
    changed = web.client.get(path, headers={"If-None-Match": tag})
    assert changed.status_code == 200


# --- the upload form -----------------------------------------------------------------------------


def test_the_upload_form_offers_the_ladder_joined_by_default(web):
    html = web.client.get("/agents").text
    form = text_of(html, r'(<form id="upload-form".*?</form>)')
    assert "join it" in form and "stay off it" in form
    assert re.search(r'name="ladder" value="true" checked', html)


@pytest.mark.parametrize(("value", "joined"), [("true", True), ("false", False)])
def test_an_upload_from_the_form_joins_the_ladder_or_stays_off(web, bundle_zip, value, joined):
    path = bundle_zip("1.0.0", f"form-{value}")
    with open(path, "rb") as f:
        response = web.client.post(
            "/agents/upload",
            data={"token": web.bob, "ladder": value},
            files={"bundle": (path.name, f, "application/zip")},
            follow_redirects=False,
        )
    assert response.status_code == 303, response.text
    make_ladder(web.db)
    with web.db.session() as session:
        names = {a.name for a in roster(session, find_ladder(session))}
    assert (f"form-{value}" in names) is joined


def test_the_agent_page_takes_an_agent_off_the_ladder_and_back(web, ladder):
    still = agent_id(web, "still")
    page = web.client.get(f"/agents/{still}").text
    assert 'id="ladder-form"' in page and "Take it off the ladder" in page
    refused = web.client.post(
        f"/agents/{still}/ladder", data={"token": web.alice, "ladder": "false"}
    )
    assert refused.status_code == 403 and "belongs to someone else" in refused.text
    missing = web.client.post(f"/agents/{still}/ladder", data={"ladder": "false"})
    assert missing.status_code == 401 and "enter your API token" in missing.text
    off = web.client.post(f"/agents/{still}/ladder", data={"token": web.admin, "ladder": "false"})
    assert off.status_code == 200  # the agent page again, after the redirect
    assert "still left the ladder" in off.text and "Put it on the ladder" in off.text
    assert "Off the ladder: its owner kept it off." in words(off.text)
    assert "still" not in [r["label"] for r in web.client.get("/api/ladder").json()["rows"]]
    on = web.client.post(f"/agents/{still}/ladder", data={"token": web.admin, "ladder": "true"})
    assert "still joined the ladder" in on.text and "Take it off the ladder" in on.text
    bad = web.client.post(f"/agents/{still}/ladder", data={"token": web.admin, "ladder": "maybe"})
    assert bad.status_code == 422
    assert web.client.post("/agents/999999/ladder", data={"token": web.admin}).status_code == 404
