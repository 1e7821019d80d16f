"""The HTML pages: what a person sees on each page, the forms end to end, and errors as pages.

Tables are read back as the text of their cells, so the assertions are on what is shown.
"""

from __future__ import annotations

import re
from html import unescape
from html.parser import HTMLParser

import pytest
from sqlalchemy import select
from sqlalchemy.orm import selectinload

from analytics.kpis import possession_steps
from league.models import Agent, Match, Tournament
from league.queries import events_frame
from web import charts
from web.presenters import ScheduleForm, sort_leaderboard
from web.services import ServiceError

# --- reading pages ----------------------------------------------------------------------------


class _Tables(HTMLParser):
    """Collects the cell texts of every table with an id, row by row: its first header row,
    then the body rows."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: dict[str, list[list[str]]] = {}
        self._stack: list[str | None] = []
        self._row: list[str] | None = None
        self._cell: list[str] | None = None
        self._head_rows = 0

    def handle_starttag(self, tag, attrs):
        if tag == "table":
            self._stack.append(dict(attrs).get("id"))
            if self._stack[-1]:
                self.tables[self._stack[-1]] = []
        elif tag == "thead":
            self._head_rows = 1
        elif tag == "tbody":
            self._head_rows = 0
        elif tag == "tr" and self._stack and self._stack[-1]:
            self._head_rows += 1 if self._head_rows else 0
            self._row = [] if self._head_rows <= 2 else None
        elif tag in ("td", "th") and self._row is not None:
            self._cell = []

    def handle_endtag(self, tag):
        if tag == "table" and self._stack:
            self._stack.pop()
        elif tag in ("td", "th") and self._cell is not None and self._row is not None:
            self._row.append(" ".join("".join(self._cell).split()))
            self._cell = None
        elif tag == "tr" and self._row is not None and self._stack and self._stack[-1]:
            self.tables[self._stack[-1]].append(self._row)
            self._row = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def table(html: str, table_id: str) -> list[list[str]]:
    """The rows (header row first) of `<table id=table_id>`, each a list of cell texts."""
    parser = _Tables()
    parser.feed(html)
    assert table_id in parser.tables, f"no table #{table_id} on the page"
    return parser.tables[table_id]


def text_of(html: str, pattern: str) -> str:
    """The text inside the first match of `pattern` (a regex with one group), tags removed."""
    found = re.search(pattern, html, flags=re.S)
    assert found, f"{pattern!r} is not on the page"
    return " ".join(unescape(re.sub(r"<[^>]+>", " ", found[1])).split())


def alert(html: str) -> str:
    return text_of(html, r'<p class="error" role="alert">(.*?)</p>')


def figure_svg(html: str, figure_id: str) -> str:
    """The markup inside `<figure id=figure_id>`."""
    found = re.search(rf'<figure id="{figure_id}"[^>]*>(.*?)</figure>', html, flags=re.S)
    assert found, f"no figure #{figure_id} on the page"
    return found[1]


def assert_svg(markup: str) -> None:
    assert "<svg" in markup and "</svg>" in markup
    assert "<?xml" not in markup and "@font-face" not in markup and "<metadata" not in markup
    assert "<text" in markup  # text stays text (svg.fonttype none): no glyph outlines


def match_rows(web, tournament_id: int) -> list[Match]:
    """The tournament's matches with both agents loaded (usable after the session)."""
    with web.db.session() as session:
        query = (
            select(Match)
            .where(Match.tournament_id == tournament_id)
            .order_by(Match.id)
            .options(selectinload(Match.blue), selectinload(Match.yellow))
        )
        return list(session.scalars(query))


def agent_id(web, name: str) -> int:
    with web.db.session() as session:
        return session.query(Agent).filter_by(name=name).one().id


# --- leaderboard ------------------------------------------------------------------------------


def test_an_empty_league_says_no_matches_are_recorded(web):
    for url in ("/leaderboard",):  # (the home page is the ladder's: tests/web/test_ladder_pages.py)
        response = web.client.get(url)
        assert response.status_code == 200
        assert response.headers["content-type"].startswith("text/html")
        assert "<h1>Leaderboard</h1>" in response.text
        assert "no matches recorded yet" in response.text
        assert 'id="leaderboard"' not in response.text


def test_the_leaderboard_ranks_every_agent_with_its_results(web, played):
    matches = match_rows(web, played)
    html = web.client.get("/leaderboard").text
    header, *rows = table(html, "leaderboard")
    assert header[:5] == ["#", "Agent", "Elo (95 % interval) ▼", "Games", "W/D/L"]
    assert [r[0] for r in rows] == ["1", "2"]
    by_agent = {r[1]: r for r in rows}
    assert set(by_agent) == {"scripted", "random"}
    for label in ("scripted", "random"):
        played_as = [(m, "blue") for m in matches if m.blue.label == label] + [
            (m, "yellow") for m in matches if m.yellow.label == label
        ]
        wins = sum(m.winner == side for m, side in played_as)
        draws = sum(m.winner is None for m, _ in played_as)
        goals_for = sum(m.score_blue if s == "blue" else m.score_yellow for m, s in played_as)
        goals_against = sum(m.score_yellow if s == "blue" else m.score_blue for m, s in played_as)
        row = by_agent[label]
        assert row[3] == "2"
        assert row[4] == f"{wins} / {draws} / {2 - wins - draws}"
        assert row[5:7] == [str(goals_for), str(goals_against)]
        assert re.fullmatch(r"-?[\d,]+ \[-?[\d,]+, -?[\d,]+\]", row[2])  # Elo [low, high]
        assert row[7].endswith(" %")
    assert f'href="/agents/{agent_id(web, "scripted")}"' in html
    # the top row has the highest Elo
    elos = [int(r[2].split()[0].replace(",", "")) for r in rows]
    assert elos == sorted(elos, reverse=True)


def test_the_ratings_chart_is_an_inline_svg(web, played):
    html = web.client.get("/leaderboard").text
    svg = figure_svg(html, "ratings-chart")
    assert_svg(svg)
    assert 'aria-label="Elo ratings with 95 % intervals"' in svg
    assert "scripted" in svg and "random" in svg


def test_header_links_sort_the_leaderboard(web, played):
    def agents(query: str) -> list[str]:
        return [r[1] for r in table(web.client.get(f"/leaderboard{query}").text, "leaderboard")[1:]]

    by_elo = agents("?sort=nonsense&order=up")  # an unknown column is ignored: Elo order
    assert by_elo == agents("?sort=elo&order=asc")[::-1]
    assert sorted(by_elo) == ["random", "scripted"]
    html = web.client.get("/leaderboard?sort=agent&order=asc").text
    assert [r[1] for r in table(html, "leaderboard")[1:]] == ["random", "scripted"]
    assert 'href="?sort=agent&amp;order=desc"' in html  # the active column flips
    assert 'href="?sort=elo&amp;order=desc"' in html
    assert 'aria-sort="ascending"' in html


def test_sorting_keeps_missing_values_last():
    rows = [{"agent": "a", "elo": 1.0, "possession": None}, {"agent": "b", "elo": 0.0,
            "possession": 0.4}]  # fmt: skip
    for order in ("asc", "desc"):
        table_ = sort_leaderboard(rows, sort="possession", order=order)
        assert [r["agent"] for r in table_["rows"]] == ["b", "a"]


# --- agents -----------------------------------------------------------------------------------


def test_the_agents_page_lists_agents_and_the_upload_form(web, played):
    html = web.client.get("/agents").text
    header, *rows = table(html, "agents")
    assert header == ["Agent", "Kind", "Owner", "Created", "Retired"]
    assert sorted(r[0].split()[0] for r in rows) == ["chase", "random", "scripted", "still"]
    assert all(r[1] == "builtin" and r[4] == "–" for r in rows)
    assert (
        '<form id="upload-form" method="post" action="/agents/upload" '
        'enctype="multipart/form-data">'
    ) in html
    assert '<input type="password" id="upload-token" name="token"' in html
    assert 'type="file" id="upload-bundle" name="bundle"' in html
    assert '<button type="submit">Upload</button>' in html


def _upload(web, token: str, path=None, data: bytes | None = None, **kw):
    content = data if data is not None else path.read_bytes()
    files = {"bundle": ("bundle.zip", content, "application/zip")}
    return web.client.post(
        "/agents/upload", data={"token": token}, files=files, follow_redirects=False, **kw
    )


def test_an_upload_registers_the_bundle_and_shows_its_page(web, bundle_zip):
    path = bundle_zip("2.0.0", name="striker")
    response = _upload(web, web.alice, path)
    assert response.status_code == 303
    location = response.headers["location"]
    assert re.search(r"/agents/\d+$", location)
    html = web.client.get(location).text
    assert text_of(html, r"<h1>(.*?)</h1>") == "striker@2.0.0"
    with web.db.session() as session:
        agent = session.query(Agent).filter_by(name="striker").one()
        assert agent.owner == "alice"
        sha = agent.sha256
    assert text_of(html, r'<code class="hash" id="sha256">(.*?)</code>') == sha
    assert "hand-written rules, no training" in html  # the manifest's training metadata
    training = dict(table(html, "training"))
    assert training["method"] == "hand-written rules, no training"
    # the agent is listed, and the same bytes again lead back to it
    assert "striker@2.0.0" in [r[0].split()[0] for r in table(web.client.get("/agents").text,
                                                              "agents")[1:]]  # fmt: skip
    again = _upload(web, web.bob, path)
    assert again.status_code == 303 and again.headers["location"].startswith(location)
    assert "already registered" in web.client.get(again.headers["location"]).text


def test_an_upload_without_a_valid_token_is_refused(web, bundle_zip):
    path = bundle_zip()
    for token, message in [("", "enter your API token"), ("nope", "the API token is not valid")]:
        response = _upload(web, token, path)
        assert response.status_code == 401
        assert message in alert(response.text)
        assert 'id="upload-form"' in response.text  # the form is there to try again
    with web.db.session() as session:
        assert session.query(Agent).filter(Agent.sha256.is_not(None)).count() == 0


def test_an_upload_that_is_not_a_bundle_says_why(web):
    response = _upload(web, web.alice, data=b"this is not a zip archive")
    assert response.status_code == 422
    assert alert(response.text).startswith("the bundle was rejected:")
    assert len(alert(response.text)) > len("the bundle was rejected: ")


def test_an_upload_over_the_limit_or_empty_is_refused(web):
    big = _upload(web, web.alice, data=b"x" * (2 * 1024 * 1024 + 10))
    assert big.status_code == 413
    assert "over the limit" in alert(big.text)
    empty = _upload(web, web.alice, data=b"")
    assert empty.status_code == 400
    assert "empty" in alert(empty.text)
    missing = web.client.post("/agents/upload", data={"token": web.alice})
    assert missing.status_code == 422
    assert "choose a bundle" in alert(missing.text)


def test_the_agent_page_shows_its_matches_and_kpi_trends(web, played):
    scripted = agent_id(web, "scripted")
    html = web.client.get(f"/agents/{scripted}").text
    assert text_of(html, r"<h1>(.*?)</h1>") == "scripted"
    assert "rule-based: keeper, defender, attacker" in html
    assert "built-in team" in html
    header, *rows = table(html, "agent-matches")
    assert header[:5] == ["Match", "Tournament", "Blue", "Score", "Yellow"]
    matches = match_rows(web, played)
    assert sorted(r[0] for r in rows) == sorted(f"#{m.id}" for m in matches)
    for m in matches:
        row = next(r for r in rows if r[0] == f"#{m.id}")
        assert row[3] == f"{m.score_blue} – {m.score_yellow}"
        side = "blue" if m.blue_id == scripted else "yellow"
        assert row[5] == ("D" if m.winner is None else "W" if m.winner == side else "L")
        assert f'href="/matches/{m.id}"' in html
    assert_svg(figure_svg(html, "kpi-trend"))
    assert f'action="/agents/{scripted}/delete"' in html


def test_an_agent_that_never_played_has_no_trends(web, bundle_zip):
    location = _upload(web, web.alice, bundle_zip()).headers["location"]
    html = web.client.get(location).text
    assert 'id="kpi-trend"' not in html
    assert "has not played a match yet" in html


def test_deleting_an_agent_from_its_page(web, bundle_zip, played):
    location = _upload(web, web.alice, bundle_zip()).headers["location"]
    new_id = int(location.rsplit("/", 1)[1])
    refused = web.client.post(f"/agents/{new_id}/delete", data={"token": web.bob})
    assert refused.status_code == 403
    assert "belongs to someone else" in alert(refused.text)
    assert web.client.post(f"/agents/{new_id}/delete", data={}).status_code == 401
    deleted = web.client.post(
        f"/agents/{new_id}/delete", data={"token": web.alice}, follow_redirects=False
    )
    assert deleted.status_code == 303
    page = web.client.get(deleted.headers["location"])
    assert text_of(page.text, r'<p class="notice" role="status">(.*?)</p>') == (
        "uploaded@1.0.1 was deleted"
    )
    assert web.client.get(location).status_code == 404
    # an agent with results is retired instead, and stays listed as retired
    scripted = agent_id(web, "scripted")
    retired = web.client.post(f"/agents/{scripted}/delete", data={"token": web.admin})
    assert "scripted was retired" in retired.text
    row = next(r for r in table(retired.text, "agents")[1:] if r[0].startswith("scripted"))
    assert row[4].endswith("UTC")
    assert 'id="delete-form"' not in web.client.get(f"/agents/{scripted}").text


ERROR_PAGES = [
    ("/agents/999", 404, "no agent with id 999"),
    ("/tournaments/999", 404, "no tournament with id 999"),
    ("/matches/999", 404, "no match with id 999"),
    ("/no/such/page", 404, "Not Found"),
    ("/agents/0", 422, "agent_id"),
    ("/agents/abc", 422, "agent_id"),
    ("/matches/99999999999999999999999999", 422, "match_id"),
    ("/tournaments/-1", 422, "tournament_id"),
]


def test_unknown_or_bad_ids_are_html_error_pages(web):
    for url, status, message in ERROR_PAGES:
        response = web.client.get(url)
        assert response.status_code == status, url
        assert response.headers["content-type"].startswith("text/html")
        assert message in alert(response.text), url
        assert f'<p class="error-code">{status}</p>' in response.text
        assert 'href="/static/style.css"' in response.text


def test_posting_to_an_unknown_agent_is_a_404_page(web):
    response = web.client.post("/agents/999/delete", data={"token": web.admin})
    assert response.status_code == 404
    assert "no agent with id 999" in alert(response.text)


# --- tournaments ------------------------------------------------------------------------------


def test_the_tournaments_page_lists_tournaments_and_the_schedule_form(web, played):
    html = web.client.get("/tournaments").text
    header, *rows = table(html, "tournaments")
    assert header == ["Name", "Format", "Status", "Progress", "Created by", "Created"]
    assert rows[0][0].startswith("small") and rows[0][1:5] == [
        "round-robin", "finished", "2 / 2", "alice",
    ]  # fmt: skip
    assert f'href="/tournaments/{played}"' in html
    for name in ("scripted", "random"):
        value = agent_id(web, name)
        assert f'<input type="checkbox" id="agent-{value}" name="agents" value="{value}"' in html
        assert f'<label for="agent-{value}">{name}</label>' in html
    still = agent_id(web, "still")  # registered with the league, like every built-in
    assert f'<input type="checkbox" id="agent-{still}" name="agents" value="{still}"' in html
    for snippet in (
        '<form id="schedule-form" method="post" action="/tournaments/new">',
        'type="number" id="schedule-mpp" name="matches_per_pair" value="10"',
        'type="number" id="schedule-seed" name="seed" value="1"',
        'type="number" id="schedule-steps" name="steps" value=""',
        '<option value="match" selected>',
        '<option value="round-robin" selected>',
        '<option value="sprt">',
        '<option value="official">',
        'id="schedule-name" name="name"',
        '<button type="submit">Schedule</button>',
    ):
        assert snippet in html


def _schedule(web, **fields):
    data = {"token": web.alice, "matches_per_pair": "2", "seed": "7", "mode": "match",
            "format": "round-robin", "steps": "", "name": ""} | fields  # fmt: skip
    return web.client.post("/tournaments/new", data=data, follow_redirects=False)


def test_scheduling_from_the_form_creates_a_pending_tournament(web, played):
    ids = [str(agent_id(web, n)) for n in ("scripted", "random")]
    response = _schedule(web, agents=ids, steps="50", name="evening cup")
    assert response.status_code == 303
    location = response.headers["location"]
    html = web.client.get(location).text
    assert text_of(html, r"<h1>(.*?)</h1>") == "evening cup"
    assert text_of(html, r'<span id="status">(.*?)</span>') == "pending"
    assert '<meta http-equiv="refresh" content="3">' in html
    assert re.search(r'<progress id="progress" value="0" max="\d+">', html)
    path = location.removeprefix("http://testserver")
    assert f'action="{path}/cancel"' in html
    with web.db.session() as session:
        tournament = session.get(Tournament, int(location.rsplit("/", 1)[1]))
        assert tournament.status == "pending" and tournament.created_by == "alice"
        assert tournament.config["match_steps"] == 50 and tournament.config["seed"] == 7
        assert tournament.config["matches_per_pair"] == 2


def test_built_in_teams_can_be_scheduled_before_they_are_registered(web):
    response = _schedule(web, agents=["scripted", "still"])
    assert response.status_code == 303
    html = web.client.get(response.headers["location"]).text
    assert "scripted" in html and "still" in html
    assert text_of(html, r'<span id="status">(.*?)</span>') == "pending"


BAD_SCHEDULES = [
    ({"matches_per_pair": "ten"}, 422, "matches per pair must be a whole number, not 'ten'"),
    ({"matches_per_pair": "0"}, 422, "matches per pair must be between 1 and 10,000"),
    ({"seed": "-5"}, 422, "seed must be between 0 and"),
    ({"seed": "1.5"}, 422, "seed must be a whole number"),
    ({"steps": "9" * 40}, 422, "steps must be between 1 and"),
    ({"steps": "99999999999"}, 422, "steps must be between 1 and"),
    ({"mode": "arcade"}, 422, "unknown mode 'arcade'"),
    ({"format": "swiss"}, 422, "unknown format 'swiss'"),
    ({"agents": ["1"]}, 422, "needs at least 2 agents"),
    ({"agents": ["1", "99999999999999999999999"]}, 422, "no agent with id"),
    ({"agents": ["1", "424242"]}, 422, "no agent with id 424242"),
    ({"agents": ["1", "nobody"]}, 422, "unknown agent 'nobody'"),
    ({"token": "wrong"}, 401, "the API token is not valid"),
]


def test_a_bad_schedule_form_says_what_to_fix(web, played):
    ids = [str(agent_id(web, n)) for n in ("scripted", "random")]
    for fields, status, message in BAD_SCHEDULES:
        response = _schedule(web, **({"agents": ids} | fields))
        assert response.status_code == status, fields
        assert message in alert(response.text), fields
        assert 'id="schedule-form"' in response.text  # shown again, to correct
    with web.db.session() as session:
        assert session.query(Tournament).count() == 1  # only the played one


def test_a_refused_form_keeps_what_was_typed(web, played):
    response = _schedule(web, agents=[str(agent_id(web, "scripted"))], seed="abc", name="x<y")
    flat = " ".join(response.text.split())
    assert f'value="{agent_id(web, "scripted")}" checked' in flat
    assert 'name="seed" value="abc"' in flat
    assert 'name="name" value="x&lt;y"' in flat  # escaped


def test_a_finished_tournament_page(web, played):
    html = web.client.get(f"/tournaments/{played}").text
    assert text_of(html, r"<h1>(.*?)</h1>") == "small"
    assert text_of(html, r'<span id="status">(.*?)</span>') == "finished"
    assert '<progress id="progress" value="2" max="2">' in html
    assert "2 / 2 matches" in html
    assert 'http-equiv="refresh"' not in html
    assert 'id="cancel-form"' not in html
    board = table(html, "tournament-leaderboard")[1:]
    assert sorted(r[1] for r in board) == ["random", "scripted"]
    # head to head: each agent's share of the points against the other, adding up to 100 %
    h2h = text_of(html, r'<figure id="h2h"[^>]*>(.*?)</figure>')
    shares = [int(s) for s in re.findall(r"(\d+) %", h2h)]
    assert len(shares) == 2 and sum(shares) == 100
    results = table(html, "results")[1:]
    matches = match_rows(web, played)
    assert sorted(r[2] for r in results) == sorted(
        f"{m.score_blue} – {m.score_yellow}" for m in matches
    )
    for m in matches:
        assert f'<a class="score" href="/matches/{m.id}">' in html


def test_cancelling_a_tournament_from_its_page(web, played):
    ids = [str(agent_id(web, n)) for n in ("scripted", "random")]
    location = _schedule(web, agents=ids).headers["location"]
    tid = int(location.rsplit("/", 1)[1])
    refused = web.client.post(f"/tournaments/{tid}/cancel", data={"token": web.bob})
    assert refused.status_code == 403
    assert "created by someone else" in alert(refused.text)
    assert text_of(refused.text, r'<span id="status">(.*?)</span>') == "pending"
    assert web.client.post(f"/tournaments/{tid}/cancel", data={"token": ""}).status_code == 401
    done = web.client.post(f"/tournaments/{tid}/cancel", data={"token": web.alice})
    assert done.status_code == 200 and done.url.path == f"/tournaments/{tid}"
    assert text_of(done.text, r'<span id="status">(.*?)</span>') == "cancelled"
    assert 'http-equiv="refresh"' not in done.text and 'id="cancel-form"' not in done.text
    again = web.client.post(f"/tournaments/{tid}/cancel", data={"token": web.alice})
    assert again.status_code == 409
    assert "already cancelled" in alert(again.text)
    finished = web.client.post(f"/tournaments/{played}/cancel", data={"token": web.admin})
    assert finished.status_code == 409


def test_a_running_tournament_shows_its_eta(web, played):
    ids = [str(agent_id(web, n)) for n in ("scripted", "random")]
    tid = int(_schedule(web, agents=ids).headers["location"].rsplit("/", 1)[1])
    with web.db.session() as session:
        tournament = session.get(Tournament, tid)
        tournament.status, tournament.planned, tournament.finished = "running", 10, 4
        tournament.matches_per_s = 0.05  # 6 left at 0.05 per second: 120 s
        tournament.result = {"decision": "H1", "llr": 2.9512, "pentanomial": [0, 1, 2, 1, 0],
                             "elo_low": None}  # fmt: skip
    html = web.client.get(f"/tournaments/{tid}").text
    result = text_of(html, r'<dl class="facts inline" id="result">(.*?)</dl>')
    assert result == "decision H1 llr 2.95 pentanomial 0, 1, 2, 1, 0 elo low –"
    assert text_of(html, r'<span id="status">(.*?)</span>') == "running"
    assert '<progress id="progress" value="4" max="10">' in html
    assert "4 / 10 matches" in html
    assert "about 2 min left" in html
    assert '<meta http-equiv="refresh" content="3">' in html


# --- matches ----------------------------------------------------------------------------------


def test_the_match_page_shows_the_score_kpis_charts_and_events(web, played):
    m = match_rows(web, played)[0]
    html = web.client.get(f"/matches/{m.id}").text
    blue, yellow = m.blue.label, m.yellow.label
    assert text_of(html, r"<h1[^>]*>(.*?)</h1>") == (
        f"{blue} {m.score_blue} – {m.score_yellow} {yellow}"
    )
    assert text_of(html, r'<p id="score"[^>]*>(.*?)</p>') == f"{m.score_blue} – {m.score_yellow}"
    header, *teams = table(html, "team-kpis")
    assert header[:5] == ["Team", "Goals", "Possession", "Passes", "Interceptions"]
    assert [t[0] for t in teams] == [f"{blue} (blue)", f"{yellow} (yellow)"]
    assert [int(t[1]) for t in teams] == [m.score_blue, m.score_yellow]
    shares = [float(t[2].removesuffix(" %")) for t in teams]
    assert 0 <= sum(shares) <= 100.1
    robots = table(html, "robot-kpis")[1:]
    assert [r[0].split()[0] for r in robots] == [
        "blue_0", "blue_1", "blue_2", "yellow_0", "yellow_1", "yellow_2",
    ]  # fmt: skip
    assert_svg(figure_svg(html, "possession-timeline"))
    zones = figure_svg(html, "zones")
    assert zones.count("<svg") == 2
    assert_svg(zones)
    with web.db.session() as session:
        kinds = list(events_frame(session, m.id)["kind"])
    events = table(html, "events")[1:]
    assert [e[3] for e in events] == [k.replace("_", " ") for k in kinds[:100]]
    # the replay: a download link that works without JavaScript
    assert f'href="/api/matches/{m.id}/replay.rrd"' in html
    assert 'download="match-' in html


def test_the_event_list_is_paged(web, played):
    m = match_rows(web, played)[0]
    beyond = web.client.get(f"/matches/{m.id}?events_page=2")
    assert beyond.status_code == 200
    assert "No events on page 2" in beyond.text
    assert 'href="?events_page=1#events"' in beyond.text
    bad = web.client.get(f"/matches/{m.id}?events_page=0")
    assert bad.status_code == 422 and "events_page" in alert(bad.text)


def test_possession_segments_add_up_to_the_kpi(web, played):
    for m in match_rows(web, played):
        with web.db.session() as session:
            events = events_frame(session, m.id)
        segments = charts.possession_segments(events, steps=m.steps)
        held = {"blue": 0, "yellow": 0}
        for team, first, last in segments:
            assert 1 <= first <= last <= m.steps
            held[team] += last - first + 1
        assert (held["blue"], held["yellow"]) == possession_steps(events, steps=m.steps)


def test_charts_are_small_self_contained_svg():
    svg = charts.ratings_chart(["a", "b"], [10.0, -10.0], low=[0.0, None], high=[20.0, None])
    assert_svg(svg)
    assert len(svg) < 40_000
    assert all(i.startswith("ratings-") for i in re.findall(r'\sid="([^"]+)"', svg))
    trend = charts.kpi_trend_chart([3] * 200, [1] * 200, possession=[0.5] * 200)  # the page's most
    assert_svg(trend)
    assert len(trend) < 40_000
    assert all(i.startswith("kpi-trend-") for i in re.findall(r'\sid="([^"]+)"', trend))
    assert charts.score_colour(None) == "transparent"
    assert charts.score_colour(1.0) != charts.score_colour(0.0)


def test_the_schedule_form_parses_numbers_strictly():
    form = ScheduleForm(agents=("1", "scripted"), matches_per_pair=" 3 ", steps="", seed="0")
    assert form.arguments(max_id=2**62) == {
        "agents": [1, "scripted"], "format": "round-robin", "matches_per_pair": 3,
        "mode": "match", "steps": None, "seed": 0, "name": None, "variation": None,
    }  # fmt: skip
    chosen = ScheduleForm(agents=("1", "2"), variation="noisy").arguments(max_id=2**62)
    assert chosen["variation"] == "noisy"
    with pytest.raises(ServiceError, match="unknown variation 'wild'"):
        ScheduleForm(agents=("1", "2"), variation="wild").arguments(max_id=2**62)
    with pytest.raises(ServiceError, match="steps must be a whole number"):
        ScheduleForm(agents=("1", "2"), steps="1e3").arguments(max_id=2**62)
    with pytest.raises(ServiceError, match="seed is required"):
        ScheduleForm(agents=("1", "2"), seed=" ").arguments(max_id=2**62)


def test_the_stylesheet_is_served(web):
    response = web.client.get("/static/style.css")
    assert response.status_code == 200
    assert response.headers["content-type"].startswith("text/css")
    assert "#leaderboard" in response.text


def test_a_pending_match_has_a_page_before_it_is_played(web):
    location = _schedule(web, agents=["scripted", "random"]).headers["location"]
    html = web.client.get(location).text
    results = table(html, "results")[1:]
    assert results and all(r[2] == "pending" for r in results)
    first = re.search(r'<a class="score pending" href="(/matches/\d+)">', html)[1]
    page = web.client.get(first)
    assert page.status_code == 200
    assert text_of(page.text, r"<h1[^>]*>(.*?)</h1>") in ("scripted – random", "random – scripted")
    assert text_of(page.text, r'<p id="score"[^>]*>(.*?)</p>') == "pending"
    assert "No replay was recorded" in page.text
    assert 'id="team-kpis"' not in page.text


def test_text_typed_by_users_is_escaped(web):
    name = '<script>alert("x")</script> cup'
    html = web.client.get(_schedule(web, agents=["scripted", "random"], name=name).headers[
        "location"
    ]).text  # fmt: skip
    assert "<script>" not in html
    assert text_of(html, r"<h1>(.*?)</h1>") == name
    flash = web.client.get("/agents", params={"msg": "<b>hi</b>"}).text
    assert "&lt;b&gt;hi&lt;/b&gt;" in flash and "<b>hi</b>" not in flash


def test_a_browser_upload_with_no_file_chosen_says_so(web):
    # a form submitted with the file input left empty sends a part with an empty filename
    files = {"bundle": ("", b"", "application/octet-stream")}
    response = web.client.post("/agents/upload", data={"token": web.alice}, files=files)
    assert response.status_code == 422
    assert "choose a bundle" in alert(response.text)


def test_a_crash_is_an_html_500_page_that_names_no_internals(web):
    def boom() -> None:
        raise RuntimeError("secret internals")

    web.client.app.add_api_route("/boom", boom)
    response = web.client.get("/boom")
    assert response.status_code == 500
    assert response.headers["content-type"].startswith("text/html")
    assert "internal error" in alert(response.text)
    assert "secret" not in response.text
    assert 'href="/static/style.css"' in response.text


def test_the_cached_leaderboard_page_follows_new_results(web, played, play):
    before = web.client.get("/leaderboard").text
    assert web.client.get("/leaderboard").text == before  # the second view: the page cache
    assert "still" not in before
    play(("scripted", "still"))
    assert "still" in web.client.get("/leaderboard").text


def test_a_recorded_match_page_is_the_same_from_the_cache(web, played):
    first = web.client.get("/matches/1")
    again = web.client.get("/matches/1")
    assert first.status_code == again.status_code == 200 and first.text == again.text
    assert 'id="score"' in again.text


def test_the_tournament_page_shows_its_variation_and_warns_of_repeated_games(web):
    from league.batch import play_batch
    from league.boards import refresh_boards
    from league.registration import resolve_participants
    from league.schedule import TournamentConfig
    from league.store import claim_batch, create_tournament, job_for, record_outcome

    with web.db.session() as session:  # two deterministic teams from the nominal kickoffs
        agents = resolve_participants(session, ["scripted", "still"])
        config = TournamentConfig(
            format="round-robin", agents=tuple(a.id for a in agents), matches_per_pair=6,
            match_steps=60, variation="deterministic",
        )  # fmt: skip
        tid = create_tournament(session, config, name="repeats").id
        jobs = [job_for(m) for m in claim_batch(session, tid, "test", size=10)]
    for outcome in play_batch(jobs):
        assert record_outcome(web.db, outcome, runner_id="test", data_dir=web.data_dir)
    refresh_boards(web.db)  # the worker's board keeper
    html = web.client.get(f"/tournaments/{tid}").text
    assert "deterministic" in text_of(html, r"<dt>Variation</dt>\s*<dd>(.*?)</dd>")
    rows = table(html, "distinct")
    assert rows[0] == ["Pairing", "Games", "Distinct", "Repeats"]
    (pairing,) = rows[1:]
    games, distinct = int(pairing[1]), int(pairing[2])
    assert games == 6 and distinct <= 4 and int(pairing[3]) == games - distinct
    assert "replayed earlier games" in text_of(html, r'<p class="warning"[^>]*>(.*?)</p>')
    with web.db.session() as session:
        first = session.scalars(select(Match.id).where(Match.tournament_id == tid)).first()
    page = web.client.get(f"/matches/{first}").text
    assert text_of(page, r"<dt>Variation</dt>\s*<dd>(.*?)</dd>") == "deterministic"
