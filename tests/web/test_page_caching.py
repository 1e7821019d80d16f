"""Anonymous reads that cost a lot are cached: each page or result is built once per version
of what it shows, a new result invalidates it, and crafted query strings or Host headers can
neither multiply the cache's keys (evicting the real pages) nor get into a cached page."""

from __future__ import annotations

import threading

import pytest
from sqlalchemy import select

from league.models import Agent
from web import charts, views
from web.routes import pages


@pytest.fixture
def counts(monkeypatch):
    """How often the expensive steps ran: the board page's table, an agent page's match list
    and KPI chart, a match page's reads."""
    seen: dict[str, int] = {}

    def counting(module, name: str) -> None:
        original = getattr(module, name)

        def wrapper(*args, **kwargs):
            seen[name] = seen.get(name, 0) + 1
            return original(*args, **kwargs)

        monkeypatch.setattr(module, name, wrapper)

    counting(pages, "sort_leaderboard")
    counting(views, "list_matches")
    counting(charts, "kpi_trend_chart")
    counting(views, "get_match")
    return seen


def agent_id(web, name: str) -> int:
    with web.db.session() as session:
        return session.scalar(select(Agent.id).where(Agent.name == name))


def test_the_leaderboard_page_is_built_once_per_league_version(web, played, play, counts):
    first = web.client.get("/leaderboard")
    assert first.status_code == 200 and "scripted" in first.text
    for _ in range(3):
        assert web.client.get("/leaderboard").text == first.text
    assert counts["sort_leaderboard"] == 1  # the page cache hits
    play(("scripted", "still"))
    assert "still" in web.client.get("/leaderboard").text  # a new result is a new version
    assert counts["sort_leaderboard"] == 2


def test_crafted_sort_order_and_host_values_do_not_evict_the_board_page(web, played, counts):
    real = web.client.get("/leaderboard").text
    assert counts["sort_leaderboard"] == 1
    for i in range(512):
        response = web.client.get(
            f"/leaderboard?sort=col{i}&order=ord{i}", headers={"Host": f"evil{i}.example"}
        )
        assert response.status_code == 200
        assert f"evil{i}" not in response.text
    # unknown columns and orders are the default table (Elo, best first): the page of "/leaderboard"
    assert counts["sort_leaderboard"] == 1
    assert web.client.get("/leaderboard").text == real
    assert web.client.get("/leaderboard?sort=agent&order=up").status_code == 200  # agent, ascending
    assert counts["sort_leaderboard"] == 2


def test_a_valid_sort_is_cached_under_its_own_key(web, played, counts):
    by_agent = web.client.get("/leaderboard?sort=agent&order=asc").text
    assert (
        web.client.get("/leaderboard?sort=agent&order=asc", headers={"Host": "x.example"}).text
        == by_agent
    )
    assert counts["sort_leaderboard"] == 1
    assert web.client.get("/leaderboard?sort=agent&order=desc").text != by_agent
    assert counts["sort_leaderboard"] == 2


def test_an_agent_page_is_cached_until_the_agent_plays_again(web, played, play, counts):
    scripted = agent_id(web, "scripted")
    first = web.client.get(f"/agents/{scripted}")
    assert first.status_code == 200 and 'id="kpi-trend"' in first.text
    for _ in range(3):
        assert web.client.get(f"/agents/{scripted}").text == first.text
    assert counts["list_matches"] == 1 and counts["kpi_trend_chart"] == 1
    play(("scripted", "still"))
    again = web.client.get(f"/agents/{scripted}").text
    assert again != first.text and "still" in again  # the new matches are listed
    assert counts["list_matches"] == 2 and counts["kpi_trend_chart"] == 2


def test_retiring_an_agent_invalidates_its_cached_page(web, played, counts):
    scripted = agent_id(web, "scripted")
    assert 'id="delete-form"' in web.client.get(f"/agents/{scripted}").text
    retired = web.client.post(f"/agents/{scripted}/delete", data={"token": web.admin})
    assert retired.status_code == 200
    assert 'id="delete-form"' not in web.client.get(f"/agents/{scripted}").text


def test_pages_past_the_last_do_not_fill_the_cache(web, played, counts):
    web.client.app.state.web.caches.pages.size = 16  # what 512 crafted pages would do to 512
    scripted = agent_id(web, "scripted")
    web.client.get(f"/agents/{scripted}")
    for page in range(2, 40):
        assert web.client.get(f"/agents/{scripted}?page={page}").status_code == 200
        assert web.client.get(f"/matches/1?events_page={page}").status_code == 200
    calls = counts["list_matches"], counts["get_match"]
    web.client.get(f"/agents/{scripted}")
    web.client.get("/matches/1")
    assert (counts["list_matches"], counts["get_match"]) == (calls[0], calls[1] + 1)
    web.client.get("/matches/1")  # now cached, and it stays
    assert counts["get_match"] == calls[1] + 1


def test_concurrent_first_views_of_an_agent_page_draw_its_chart_once(web, played, counts):
    scripted = agent_id(web, "scripted")
    barrier = threading.Barrier(4)
    texts: list[str] = []

    def view() -> None:
        barrier.wait()
        texts.append(web.client.get(f"/agents/{scripted}").text)

    threads = [threading.Thread(target=view) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(set(texts)) == 1 and 'id="kpi-trend"' in texts[0]
    assert counts["kpi_trend_chart"] == 1


def test_a_match_page_is_one_cache_entry_whatever_the_host(web, played, counts):
    evil = web.client.get("/matches/1", headers={"Host": "evil.example"})
    assert evil.status_code == 200
    for i in range(40):
        assert web.client.get("/matches/1", headers={"Host": f"h{i}.example"}).status_code == 200
    assert counts["get_match"] == 1
    page = web.client.get("/matches/1").text
    assert "evil.example" not in page and "h39.example" not in page  # nothing of theirs is kept
    assert 'href="/api/matches/1/replay.rrd"' in page  # the download link is relative
