"""The ladder over the JSON API: `GET /api/ladder` and `GET /api/agents/{id}/rating-history`
as a client sees them (rows, history, ETags, hostile input), and uploads that keep an agent
off the ladder."""

from __future__ import annotations

import pytest
from ladder_setup import make_ladder, play_ladder_pairs
from sqlalchemy import select

from league.boards import read_board
from league.ladder import ensure_ladder, find_ladder, roster
from league.models import Agent, Match, RatingSnapshot

PAIRS = [("scripted", "random"), ("scripted", "still"), ("random", "still")]
HUGE = 10**30


@pytest.fixture
def ladder(web) -> int:
    """The default ladder with three pairs played among scripted, random and still."""
    return play_ladder_pairs(web.db, web.data_dir, PAIRS)


@pytest.fixture
def empty_ladder(web) -> int:
    """The default ladder, no game played yet."""
    return make_ladder(web.db)


def agent_id(web, name: str) -> int:
    with web.db.session() as session:
        return session.scalars(select(Agent.id).where(Agent.name == name)).one()


def upload(web, path, token, **form):
    with open(path, "rb") as f:
        return web.client.post(
            "/api/agents",
            files={"bundle": (path.name, f, "application/zip")},
            data=form,
            headers=web.auth(token),
        )


# --- GET /api/ladder ------------------------------------------------------------------------


def test_the_ladder_has_one_row_per_agent_from_its_stored_board(web, ladder):
    body = web.client.get("/api/ladder").json()
    assert (body["id"], body["mode"], body["variation"]) == (ladder, "match", "standard")
    assert body["intervals"] == "bootstrap" and body["fitted_at"]
    assert body["matches"] == body["recorded"] == 6
    with web.db.session() as session:
        board = read_board(session, ladder).rows
        matches = session.scalars(select(Match).where(Match.tournament_id == ladder)).all()
        on_roster = {a.id for a in roster(session, find_ladder(session))}
    rated = body["rows"][: len(board)]
    assert [(r["id"], r["label"]) for r in rated] == [(b["agent_id"], b["agent"]) for b in board]
    for row, stored in zip(rated, board, strict=True):
        assert (row["rating"], row["low"], row["high"], row["games"]) == (
            stored["elo"], stored["elo_low"], stored["elo_high"], stored["games"]
        )  # fmt: skip
        assert row["low"] < row["rating"] < row["high"]
        assert row["games"] == 4  # two pairs each
        last = max(m.finished_at for m in matches if row["id"] in (m.blue_id, m.yellow_id))
        assert row["last_game_at"][:19] == last.isoformat()[:19]
    ratings = [r["rating"] for r in rated]
    assert ratings == sorted(ratings, reverse=True)
    # chase is on the roster (a built-in) but has played no game: last, without a rating
    assert body["rows"][len(board) :] == [
        {"id": agent_id(web, "chase"), "label": "chase", "rating": None, "low": None,
         "high": None, "games": 0, "last_game_at": None},
    ]  # fmt: skip
    assert {r["id"] for r in body["rows"]} == on_roster


def test_a_ladder_without_games_lists_its_roster_unrated(web):
    make_ladder(web.db)
    body = web.client.get("/api/ladder").json()
    assert body["intervals"] is None and body["fitted_at"] is None and body["recorded"] == 0
    assert sorted(r["label"] for r in body["rows"]) == ["chase", "random", "scripted", "still"]
    assert all(r["rating"] is None and r["games"] == 0 for r in body["rows"])


def test_no_ladder_is_a_json_404_saying_how_one_is_made(web):
    response = web.client.get("/api/ladder")
    assert response.status_code == 404
    assert "no match/standard ladder" in response.json()["detail"]
    make_ladder(web.db)
    other = web.client.get("/api/ladder?mode=official&variation=noisy")
    assert other.status_code == 404
    assert "vsss ladder run --mode official --variation noisy" in other.json()["detail"]


def test_another_ladder_is_read_by_mode_and_variation(web, ladder):
    with web.db.session() as session:
        other = ensure_ladder(session, mode="official", variation="noisy").id
    body = web.client.get("/api/ladder?mode=official&variation=noisy").json()
    assert (body["id"], body["mode"], body["variation"]) == (other, "official", "noisy")
    assert body["recorded"] == 0 and all(r["rating"] is None for r in body["rows"])
    assert web.client.get("/api/ladder?mode=match&variation=standard").json()["id"] == ladder


def test_the_ladder_answers_a_conditional_get_and_changes_with_its_board(web, ladder):
    first = web.client.get("/api/ladder")
    tag = first.headers["etag"]
    assert first.headers["cache-control"] == "no-cache" and not tag.startswith("W/")
    again = web.client.get("/api/ladder", headers={"If-None-Match": tag})
    assert again.status_code == 304 and again.content == b""
    play_ladder_pairs(web.db, web.data_dir, [("still", "scripted")])
    changed = web.client.get("/api/ladder", headers={"If-None-Match": tag})
    assert changed.status_code == 200 and changed.headers["etag"] != tag
    assert changed.json()["recorded"] == 8


def test_an_agent_kept_off_the_ladder_changes_its_tag_and_leaves_its_rows(web, ladder):
    tag = web.client.get("/api/ladder").headers["etag"]
    with web.db.session() as session:
        session.get(Agent, agent_id(web, "chase")).ladder = False
    response = web.client.get("/api/ladder", headers={"If-None-Match": tag})
    assert response.status_code == 200
    assert "chase" not in [r["label"] for r in response.json()["rows"]]


# --- GET /api/agents/{id}/rating-history -----------------------------------------------------


def test_the_rating_history_is_empty_before_the_first_snapshot(web):
    make_ladder(web.db)
    response = web.client.get(f"/api/agents/{agent_id(web, 'scripted')}/rating-history")
    assert response.status_code == 200 and response.json() == []
    assert response.headers["etag"]


def test_the_rating_history_lists_every_snapshot_oldest_first(web, ladder):
    play_ladder_pairs(web.db, web.data_dir, [("scripted", "random")])
    scripted = agent_id(web, "scripted")
    history = web.client.get(f"/api/agents/{scripted}/rating-history").json()
    with web.db.session() as session:
        snapshots = session.scalars(
            select(RatingSnapshot)
            .where(
                RatingSnapshot.agent_id == scripted,
                RatingSnapshot.tournament_id == ladder,
                RatingSnapshot.method == "davidson",
            )
            .order_by(RatingSnapshot.id)
        ).all()
    assert len(history) == len(snapshots) == 2
    assert [p["matches_seen"] for p in history] == [6, 8]
    assert [p["games"] for p in history] == [4, 6]
    for point, snap in zip(history, snapshots, strict=True):
        assert set(point) == {"at", "matches_seen", "rating", "low", "high", "games"}
        assert (point["rating"], point["low"], point["high"]) == (snap.rating, snap.low, snap.high)
    assert history[0]["at"] <= history[1]["at"]


def test_the_rating_history_answers_a_conditional_get(web, ladder):
    path = f"/api/agents/{agent_id(web, 'random')}/rating-history"
    tag = web.client.get(path).headers["etag"]
    assert web.client.get(path, headers={"If-None-Match": tag}).status_code == 304
    play_ladder_pairs(web.db, web.data_dir, [("random", "chase")])
    changed = web.client.get(path, headers={"If-None-Match": tag})
    assert changed.status_code == 200 and len(changed.json()) == 2


def test_an_unknown_agent_has_a_json_404(web, empty_ladder):
    response = web.client.get("/api/agents/999/rating-history")
    assert response.status_code == 404
    assert response.json() == {"detail": "no agent with id 999"}


@pytest.mark.parametrize(
    "path",
    [
        "/api/agents/-1/rating-history",
        "/api/agents/0/rating-history",
        f"/api/agents/{HUGE}/rating-history",
        f"/api/agents/{2**31}/rating-history",
        "/api/agents/abc/rating-history",
        "/api/agents/1.5/rating-history",
        "/api/agents/1/rating-history?mode=../../",
        "/api/agents/1/rating-history?variation=%00",
        "/api/ladder?mode=../../",
        "/api/ladder?mode=MATCH",
        "/api/ladder?variation=../../etc/passwd",
        "/api/ladder?variation=custom",
        f"/api/ladder?mode={'x' * 5000}",
    ],
)
def test_hostile_input_is_422_never_500(web, empty_ladder, path):
    response = web.client.get(path)
    assert response.status_code == 422, response.text
    assert response.json()["detail"]


@pytest.mark.parametrize(
    "query",
    ["", "?mode=rsoccer", "?mode=official&variation=deterministic", "?mode=match&mode=official",
     "?variation=noisy&unknown=1", "?mode=&variation="],
)  # fmt: skip
def test_any_query_is_answered_without_a_500(web, empty_ladder, query):
    for path in ("/api/ladder", f"/api/agents/{agent_id(web, 'still')}/rating-history"):
        response = web.client.get(path + query)
        assert response.status_code in (200, 404, 422), (path + query, response.text)
        assert response.headers["content-type"] == "application/json"
        assert response.status_code == 200 or response.json()["detail"]


# --- uploads: on the ladder or off it --------------------------------------------------------


def test_an_upload_joins_the_ladder_unless_ladder_is_false(web, bundle_zip):
    joined = upload(web, bundle_zip("1.0.0", "joiner"), web.alice)
    kept_off = upload(web, bundle_zip("1.0.0", "loner"), web.alice, ladder="false")
    assert joined.status_code == kept_off.status_code == 201
    make_ladder(web.db)
    with web.db.session() as session:
        names = {a.name for a in roster(session, find_ladder(session))}
        assert session.get(Agent, kept_off.json()["id"]).ladder is False
    assert "joiner" in names and "loner" not in names
    labels = [r["label"] for r in web.client.get("/api/ladder").json()["rows"]]
    assert "joiner@1.0.0" in labels and "loner@1.0.0" not in labels


@pytest.mark.parametrize("value", ["maybe", "2", "yes please"])
def test_a_ladder_field_that_is_no_boolean_is_422(web, bundle_zip, value):
    response = upload(web, bundle_zip("1.0.0", "unsure"), web.alice, ladder=value)
    assert response.status_code == 422
    assert "ladder" in response.json()["detail"]


# --- PATCH /api/agents/{id}: an owner takes an agent off the ladder, or back on -------------


def test_an_owner_takes_an_agent_off_the_ladder_and_back_its_games_kept(web, bundle_zip, ladder):
    created = upload(web, bundle_zip("1.0.0", "switcher"), web.alice).json()
    assert created["ladder"] is True
    off = web.client.patch(
        f"/api/agents/{created['id']}", json={"ladder": False}, headers=web.auth(web.alice)
    )
    assert off.status_code == 200 and off.json()["ladder"] is False
    labels = [r["label"] for r in web.client.get("/api/ladder").json()["rows"]]
    assert "switcher@1.0.0" not in labels
    assert web.client.get(f"/api/agents/{created['id']}").json()["ladder"] is False
    # a built-in's games stay on the board when an admin takes it off
    scripted = agent_id(web, "scripted")
    by_admin = web.client.patch(
        f"/api/agents/{scripted}", json={"ladder": False}, headers=web.auth(web.admin)
    )
    assert by_admin.status_code == 200
    with web.db.session() as session:
        board = read_board(session, ladder)
        assert "scripted" in {row["agent"] for row in board.rows}
        assert "scripted" not in {a.name for a in roster(session, find_ladder(session))}
    back = web.client.patch(
        f"/api/agents/{created['id']}", json={"ladder": True}, headers=web.auth(web.alice)
    )
    assert back.status_code == 200 and back.json()["ladder"] is True
    labels = [r["label"] for r in web.client.get("/api/ladder").json()["rows"]]
    assert "switcher@1.0.0" in labels


def test_only_the_owner_or_an_admin_may_change_an_agent(web, bundle_zip, empty_ladder):
    created = upload(web, bundle_zip("1.0.0", "guarded"), web.alice).json()
    path = f"/api/agents/{created['id']}"
    body = {"ladder": False}
    assert web.client.patch(path, json=body).status_code == 401
    by_bob = web.client.patch(path, json=body, headers=web.auth(web.bob))
    assert by_bob.status_code == 403 and "belongs to someone else" in by_bob.json()["detail"]
    builtin = web.client.patch(
        f"/api/agents/{agent_id(web, 'random')}", json=body, headers=web.auth(web.alice)
    )
    assert builtin.status_code == 403
    with web.db.session() as session:
        assert session.get(Agent, created["id"]).ladder is True
        assert session.get(Agent, agent_id(web, "random")).ladder is True


def test_a_retired_agent_cannot_join_the_ladder_again(web, ladder):
    still = agent_id(web, "still")  # it has games: deleting it retires it
    deleted = web.client.delete(f"/api/agents/{still}", headers=web.auth(web.admin))
    assert deleted.json()["status"] == "retired"
    again = web.client.patch(
        f"/api/agents/{still}", json={"ladder": True}, headers=web.auth(web.admin)
    )
    assert again.status_code == 409 and "retired" in again.json()["detail"]
    off = web.client.patch(
        f"/api/agents/{still}", json={"ladder": False}, headers=web.auth(web.admin)
    )
    assert off.status_code == 200 and off.json()["ladder"] is False


@pytest.mark.parametrize(
    "body",
    [
        {},
        {"ladder": "maybe"},
        {"ladder": 1},
        {"ladder": None},
        {"ladder": False, "name": "x"},
        [],
        "false",
    ],  # fmt: skip
)
def test_a_change_that_is_no_boolean_ladder_is_422(web, empty_ladder, body):
    path = f"/api/agents/{agent_id(web, 'random')}"
    response = web.client.patch(path, json=body, headers=web.auth(web.admin))
    assert response.status_code == 422
    assert response.json()["detail"]


@pytest.mark.parametrize("path", ["/api/agents/0", "/api/agents/999999", f"/api/agents/{HUGE}"])
def test_changing_an_unknown_agent_is_404_or_422(web, empty_ladder, path):
    response = web.client.patch(path, json={"ladder": False}, headers=web.auth(web.admin))
    assert response.status_code in (404, 422)
    assert response.json()["detail"]
