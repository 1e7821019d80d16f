"""The JSON API as a client sees it: every route, its successes and its refusals."""

from __future__ import annotations

import io
import shutil
import zipfile
from typing import get_args

import pytest

from agents.bundle import pack_bundle
from agents.registry import SHIPPED_DIR
from arena.config import Mode
from web import schemas

HUGE = 2**70  # past SQLite's 64-bit integers: must be refused, not overflow

WRITES = [
    ("post", "/api/agents"),
    ("delete", "/api/agents/1"),
    ("post", "/api/tournaments"),
    ("post", "/api/tournaments/1/cancel"),
]


def upload(web, path, token):
    with open(path, "rb") as f:
        return web.client.post(
            "/api/agents",
            files={"bundle": (path.name, f, "application/zip")},
            headers=web.auth(token),
        )


def upload_bytes(web, data: bytes, token):
    files = {"bundle": ("bundle.zip", io.BytesIO(data), "application/zip")}
    return web.client.post("/api/agents", files=files, headers=web.auth(token))


def schedule(web, token, **body):
    body = {"agents": ["scripted", "random"], "matches_per_pair": 3} | body
    return web.client.post("/api/tournaments", json=body, headers=web.auth(token))


# --- auth -------------------------------------------------------------------------------------


@pytest.mark.parametrize(("method", "path"), WRITES)
@pytest.mark.parametrize("headers", [{}, {"Authorization": "Bearer not-a-token"}])
def test_every_write_needs_a_valid_token(web, method, path, headers):
    response = web.client.request(method, path, headers=headers)
    assert response.status_code == 401
    assert response.headers["www-authenticate"] == "Bearer"
    assert "token" in response.json()["detail"]


def test_reads_need_no_token(web, played):
    for path in ("/api/agents", "/api/tournaments", "/api/leaderboard", "/api/matches"):
        assert web.client.get(path).status_code == 200, path


# --- agents -----------------------------------------------------------------------------------


def test_an_upload_registers_the_agent_and_the_same_bundle_again_returns_it(web, bundle_zip):
    path = bundle_zip()
    first = upload(web, path, web.alice)
    assert first.status_code == 201
    agent = first.json()
    assert agent["label"] == "uploaded@1.0.1"
    assert (agent["name"], agent["version"], agent["kind"]) == ("uploaded", "1.0.1", "scripted")
    assert agent["owner"] == "alice"
    assert len(agent["sha256"]) == 64
    assert agent["description"] == agent["manifest"]["description"]
    assert not agent["retired"]
    assert "source" not in agent  # a path on the server
    again = upload(web, path, web.bob)
    assert again.status_code == 200
    assert again.json() == agent
    detail = web.client.get(f"/api/agents/{agent['id']}").json()
    assert detail == agent | {"matches": 0}
    bundles = [a["label"] for a in web.client.get("/api/agents").json() if a["sha256"]]
    assert bundles == ["uploaded@1.0.1"]


def test_an_upload_over_the_limit_is_413(web):
    response = upload_bytes(web, b"\0" * (2 * 1024 * 1024 + 1), web.alice)
    assert response.status_code == 413
    assert "2,097,152" in response.json()["detail"]


def test_a_body_announced_too_large_is_refused_before_it_is_read_even_without_a_token(web):
    # 413 from the Content-Length alone: no token check, no multipart parsing, no temp file
    response = web.client.post(
        "/api/agents",
        content=b"x" * 10,
        headers={"content-length": str(3 * 1024 * 1024), "content-type": "multipart/form-data"},
    )
    assert response.status_code == 413 and "over the limit" in response.json()["detail"]


def test_a_garbage_zip_is_422_with_the_reason(web):
    response = upload_bytes(web, b"this is not a zip archive", web.alice)
    assert response.status_code == 422
    detail = response.json()["detail"]
    assert detail.startswith("the bundle was rejected: ")
    assert "zip" in detail.lower()


def test_a_zip_without_a_manifest_is_422_naming_it(web):
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        archive.writestr("readme.txt", "no agent here")
    response = upload_bytes(web, buffer.getvalue(), web.alice)
    assert response.status_code == 422
    assert "agent.toml" in response.json()["detail"]


def test_an_empty_upload_is_400_and_a_missing_field_422(web):
    assert upload_bytes(web, b"", web.alice).status_code == 400
    response = web.client.post("/api/agents", headers=web.auth(web.alice))
    assert response.status_code == 422
    assert "bundle" in response.json()["detail"]


def test_a_bundle_sent_as_a_text_field_is_422(web):
    response = web.client.post(
        "/api/agents", data={"bundle": "not a file"}, headers=web.auth(web.alice)
    )
    assert response.status_code == 422
    assert "bundle" in response.json()["detail"]


def test_other_contents_under_a_taken_name_and_version_are_409(web, bundle_zip, tmp_path):
    assert upload(web, bundle_zip(), web.alice).status_code == 201
    src = tmp_path / "changed"
    shutil.copytree(SHIPPED_DIR / "scripted-v1", src)
    toml = (src / "agent.toml").read_text().replace('"scripted-v1"', '"uploaded"')
    toml = toml.replace('"1.0.0"', '"1.0.1"').replace("a reference opponent", "changed")
    (src / "agent.toml").write_text(toml)
    pack_bundle(src, tmp_path / "changed.zip")
    response = upload(web, tmp_path / "changed.zip", web.alice)
    assert response.status_code == 409
    assert "uploaded@1.0.1 is already registered" in response.json()["detail"]
    kept = sorted(p.name for p in (web.data_dir / "bundles").iterdir())
    assert len(kept) == 1  # the refused upload left no file behind, only the first bundle


def test_only_the_owner_or_an_admin_deletes_an_agent(web, bundle_zip):
    mine = upload(web, bundle_zip("1.0.1"), web.alice).json()
    other = upload(web, bundle_zip("1.0.2"), web.alice).json()
    refused = web.client.delete(f"/api/agents/{mine['id']}", headers=web.auth(web.bob))
    assert refused.status_code == 403
    assert "someone else" in refused.json()["detail"]
    deleted = web.client.delete(f"/api/agents/{mine['id']}", headers=web.auth(web.alice))
    assert deleted.json() == {"id": mine["id"], "status": "deleted"}
    assert not (web.data_dir / "bundles" / f"{mine['sha256']}.zip").exists()
    assert web.client.get(f"/api/agents/{mine['id']}").status_code == 404
    again = web.client.delete(f"/api/agents/{mine['id']}", headers=web.auth(web.alice))
    assert again.status_code == 404
    by_admin = web.client.delete(f"/api/agents/{other['id']}", headers=web.auth(web.admin))
    assert by_admin.json() == {"id": other["id"], "status": "deleted"}


def test_an_agent_with_results_is_retired_and_its_matches_stay_listed(web, played):
    (scripted,) = [a for a in web.client.get("/api/agents").json() if a["label"] == "scripted"]
    assert web.client.get(f"/api/agents/{scripted['id']}").json()["matches"] == 2
    response = web.client.delete(f"/api/agents/{scripted['id']}", headers=web.auth(web.admin))
    assert response.json() == {"id": scripted["id"], "status": "retired"}
    assert [a["label"] for a in web.client.get("/api/agents").json()] == [
        "chase", "random", "still",
    ]  # fmt: skip
    everyone = web.client.get("/api/agents", params={"include_retired": True}).json()
    (retired,) = [a for a in everyone if a["id"] == scripted["id"]]
    assert retired["retired"] and retired["retired_at"] is not None
    matches = web.client.get("/api/matches", params={"agent": scripted["id"]}).json()
    assert matches["total"] == 2
    assert web.client.get("/api/leaderboard").json()[0]["agent"] in ("scripted", "random")
    refused = schedule(web, web.alice)  # a retired agent cannot enter
    assert refused.status_code == 422
    assert "retired" in refused.json()["detail"]


# --- tournaments ------------------------------------------------------------------------------


def test_a_tournament_is_stored_pending_and_not_played_in_the_request(web):
    response = schedule(web, web.alice, name="nightly", seed=7, steps=200)
    assert response.status_code == 201
    tournament = response.json()
    assert tournament["status"] == "pending"
    assert tournament["name"] == "nightly"
    assert tournament["created_by"] == "alice"
    assert tournament["progress"] == {
        "planned": 3, "finished": 0, "failed": 0, "fraction": 0.0, "eta_s": None,
        "playing": 0,
    }  # fmt: skip
    assert [e["label"] for e in tournament["entries"]] == ["scripted", "random"]
    assert tournament["config"]["match_steps"] == 200
    assert tournament["config"]["seed"] == tournament["seed"] == 7
    matches = web.client.get("/api/matches", params={"tournament": tournament["id"]}).json()
    assert matches["total"] == 3
    assert {m["status"] for m in matches["items"]} == {"pending"}
    assert all(m["score"] == [None, None] for m in matches["items"])
    assert web.client.get(f"/api/tournaments/{tournament['id']}").json() == tournament


def test_a_tournament_plays_the_variation_profile_asked_for(web):
    default = schedule(web, web.alice).json()
    assert default["config"]["variation"] == "standard"  # the default for match mode
    rsoccer = schedule(web, web.alice, mode="rsoccer").json()
    assert rsoccer["config"]["variation"] == "deterministic"
    noisy = schedule(web, web.alice, variation="noisy").json()
    assert noisy["config"]["variation"] == "noisy"
    matches = web.client.get("/api/matches", params={"tournament": noisy["id"]}).json()
    detail = web.client.get(f"/api/matches/{matches['items'][0]['id']}").json()
    assert detail["arena"]["variation"]["wheel_noise_mps"] > 0
    refused = schedule(web, web.alice, variation="wild")
    assert refused.status_code == 422 and "variation" in refused.json()["detail"]


def test_a_tournament_counts_the_distinct_games_of_each_pairing(web, played):
    tournament = web.client.get(f"/api/tournaments/{played}").json()
    # scripted vs random, 2 matches: random moves at random, so the two games differ
    assert tournament["pairings"] == [
        {"agent_a": "random", "agent_b": "scripted", "games": 2, "distinct": 2, "repeated": 0}
    ]


def test_participants_may_be_given_by_id(web, played):
    played = {"scripted", "random"}
    ids = [a["id"] for a in web.client.get("/api/agents").json() if a["label"] in played]
    response = schedule(web, web.bob, agents=ids, format="gauntlet", matches_per_pair=2)
    assert response.status_code == 201
    assert [e["id"] for e in response.json()["entries"]] == ids
    assert response.json()["progress"]["planned"] == 2


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ({"agents": ["scripted"]}, "agents"),
        ({"agents": ["scripted", "nobody"]}, "unknown agent 'nobody'"),
        ({"agents": [999, "scripted"]}, "no agent with id 999"),
        ({"agents": [HUGE, "scripted"]}, "agent id must be between"),
        ({"agents": ["²", "scripted"]}, "agent id must be between"),
        ({"agents": ["random", "random"]}, "appears twice"),
        ({"agents": [True, "scripted"]}, "agents"),
        ({"format": "swiss"}, "format"),
        ({"mode": "arcade"}, "mode"),
        ({"matches_per_pair": 0}, "matches_per_pair"),
        ({"matches_per_pair": 1001}, "matches_per_pair"),
        ({"seed": -1}, "seed"),
        ({"seed": 2**31}, "seed"),
        ({"steps": 0}, "steps"),
        ({"name": "x" * 201}, "name"),
        ({"rounds": 3}, "rounds"),
        ({"format": "sprt", "agents": ["scripted", "random", "still"]}, "exactly two"),
    ],
)
def test_a_bad_tournament_request_is_422_saying_why(web, body, message):
    response = schedule(web, web.alice, **body)
    assert response.status_code == 422
    assert message in response.json()["detail"]


def test_a_request_over_the_services_match_cap_is_422(web, monkeypatch):
    from web import services

    monkeypatch.setattr(services, "MAX_WEB_MATCHES", 100)
    response = schedule(web, web.alice, agents=["scripted", "random", "still"],
                        matches_per_pair=40)  # fmt: skip
    assert response.status_code == 422
    assert "120 matches is over the web service's limit of 100" in response.json()["detail"]
    assert web.client.get("/api/tournaments").json()["total"] == 0


def test_a_users_quotas_refuse_with_422_or_429_naming_the_quota(web, monkeypatch):
    from league.settings import get_settings

    monkeypatch.setenv("VSSS_QUOTA_MATCHES_PER_REQUEST", "50")
    monkeypatch.setenv("VSSS_QUOTA_PENDING_TOURNAMENTS", "2")
    get_settings.cache_clear()
    too_big = schedule(web, web.alice, matches_per_pair=60)
    assert too_big.status_code == 422  # the request itself must change
    assert too_big.json()["detail"] == (
        "quota exceeded: at most 50 matches per request (quota_matches_per_request); this one "
        "plans 60: fewer agents or matches per pair"
    )
    assert [schedule(web, web.alice).status_code for _ in range(3)] == [201, 201, 429]
    busy = schedule(web, web.alice).json()["detail"]
    assert "at most 2 tournaments pending or running per user" in busy
    assert schedule(web, web.bob).status_code == 201  # bob's quota is his own
    # admins are exempt
    assert [schedule(web, web.admin, matches_per_pair=60).status_code for _ in range(3)] == [
        201, 201, 201,
    ]  # fmt: skip


def test_the_upload_quota_is_429_and_deleting_an_agent_does_not_give_an_upload_back(
    web, monkeypatch, bundle_zip
):
    from league.settings import get_settings

    monkeypatch.setenv("VSSS_QUOTA_UPLOADS_PER_DAY", "2")
    get_settings.cache_clear()

    def upload(token: str, version: str):
        who = {web.alice: "alice", web.bob: "bob", web.admin: "admin"}[token]
        data = bundle_zip(version=version, name=f"quota-{who}").read_bytes()
        files = {"bundle": ("b.zip", data, "application/zip")}
        return web.client.post("/api/agents", files=files, headers=web.auth(token))

    first = upload(web.alice, "1.0.1")
    assert first.status_code == 201
    # deleted (it has no history): its upload still counts for the day
    deleted = web.client.delete(f"/api/agents/{first.json()['id']}", headers=web.auth(web.alice))
    assert deleted.json()["status"] == "deleted"
    assert upload(web.alice, "1.0.2").status_code == 201
    refused = upload(web.alice, "1.0.3")
    assert refused.status_code == 429
    assert refused.json()["detail"].startswith(
        "quota exceeded: at most 2 uploads per day (quota_uploads_per_day); you uploaded 2 in "
        "the last 24 hours: the next one is possible at "
    )
    assert upload(web.bob, "1.0.1").status_code == 201  # bob's quota is his own
    assert all(upload(web.admin, f"2.0.{i}").status_code == 201 for i in range(3))  # exempt


def test_a_body_that_is_not_json_is_422(web):
    response = web.client.post(
        "/api/tournaments", content=b"{not json", headers=web.auth(web.alice) | {
            "Content-Type": "application/json"}
    )  # fmt: skip
    assert response.status_code == 422


def test_tournaments_are_listed_newest_first_by_page_and_status(web, played):
    later = [schedule(web, web.alice, seed=s).json()["id"] for s in (1, 2)]
    page = web.client.get("/api/tournaments", params={"per_page": 2}).json()
    assert [t["id"] for t in page["items"]] == later[::-1]
    assert (page["total"], page["page"], page["per_page"]) == (3, 1, 2)
    rest = web.client.get("/api/tournaments", params={"per_page": 2, "page": 2}).json()
    assert [t["id"] for t in rest["items"]] == [played]
    finished = web.client.get("/api/tournaments", params={"status": "finished"}).json()
    assert [t["id"] for t in finished["items"]] == [played]
    beyond = web.client.get("/api/tournaments", params={"page": 9}).json()
    assert beyond["items"] == [] and beyond["total"] == 3


def test_the_creator_or_an_admin_cancels_once(web):
    tid = schedule(web, web.alice).json()["id"]
    cancel = f"/api/tournaments/{tid}/cancel"
    refused = web.client.post(cancel, headers=web.auth(web.bob))
    assert refused.status_code == 403
    assert "someone else" in refused.json()["detail"]
    response = web.client.post(cancel, headers=web.auth(web.alice))
    assert response.status_code == 200
    assert response.json()["status"] == "cancelled"
    again = web.client.post(cancel, headers=web.auth(web.alice))
    assert again.status_code == 409
    assert again.json()["detail"] == f"tournament {tid} is already cancelled"
    other = schedule(web, web.bob).json()["id"]
    by_admin = web.client.post(f"/api/tournaments/{other}/cancel", headers=web.auth(web.admin))
    assert by_admin.json()["status"] == "cancelled"


def test_a_finished_tournament_cannot_be_cancelled(web, played):
    response = web.client.post(f"/api/tournaments/{played}/cancel", headers=web.auth(web.alice))
    assert response.status_code == 409


# --- leaderboard and matches ------------------------------------------------------------------


def test_the_leaderboard_agrees_with_the_matches(web, played):
    matches = web.client.get("/api/matches").json()["items"]
    board = web.client.get("/api/leaderboard").json()
    assert board == web.client.get(f"/api/tournaments/{played}/leaderboard").json()
    ids = {a["label"]: a["id"] for a in web.client.get("/api/agents").json()}
    assert [row["agent_id"] for row in board] == [ids[row["agent"]] for row in board]
    assert board[0]["elo"] >= board[1]["elo"]
    for row in board:
        points = goals = 0.0
        for m in matches:
            side = "blue" if m["blue"]["label"] == row["agent"] else "yellow"
            points += 0.5 if m["winner"] is None else float(m["winner"] == side)
            goals += m["score"][0 if side == "blue" else 1]
        assert row["games"] == 2
        assert row["wins"] + row["draws"] + row["losses"] == 2
        assert row["score"] == pytest.approx(points / 2)
        assert row["goals_for"] == goals
        assert row["elo_low"] is None or row["elo_low"] <= row["elo"] <= row["elo_high"]


def test_head_to_head_is_in_leaderboard_order(web, played):
    board = [row["agent"] for row in web.client.get("/api/leaderboard").json()]
    h2h = web.client.get("/api/head-to-head", params={"tournament": played}).json()
    assert h2h["agents"] == board
    assert h2h["games"] == [[0, 2], [2, 0]]
    assert h2h["points"][0][0] is None and h2h["points"][1][1] is None
    assert h2h["points"][0][1] + h2h["points"][1][0] == 2.0
    assert h2h["score"][0][1] == h2h["points"][0][1] / 2
    assert h2h["goal_diff"][0][1] == -h2h["goal_diff"][1][0]


def test_an_empty_league_has_an_empty_board(web):
    assert web.client.get("/api/leaderboard").json() == []
    assert web.client.get("/api/head-to-head").json()["agents"] == []
    assert web.client.get("/api/matches").json() == {
        "items": [], "total": 0, "page": 1, "per_page": 50,
    }  # fmt: skip


def test_matches_are_paged_newest_first(web, played):
    first = web.client.get("/api/matches", params={"per_page": 1}).json()
    second = web.client.get("/api/matches", params={"per_page": 1, "page": 2}).json()
    assert (first["total"], second["total"]) == (2, 2)
    assert first["items"][0]["id"] > second["items"][0]["id"]
    (m,) = second["items"]
    assert m["tournament_id"] == played and m["ordinal"] == 0 and m["status"] == "finished"
    assert m["blue"]["label"] == "scripted" and m["yellow"]["label"] == "random"
    assert m["ended"] == "full_time" and m["steps"] == 100
    finished = web.client.get("/api/matches", params={"status": "finished"}).json()
    assert finished["total"] == 2
    assert web.client.get("/api/matches", params={"status": "failed"}).json()["total"] == 0


def test_a_match_has_its_kpis_and_a_page_of_events(web, played):
    match_id = web.client.get("/api/matches").json()["items"][-1]["id"]
    match = web.client.get(f"/api/matches/{match_id}").json()
    assert match["has_replay"] and match["error"] is None
    assert match["arena"]["match_steps"] == 100
    assert [k["side"] for k in match["team_kpis"]] == ["blue", "yellow"]
    assert [k["goals"] for k in match["team_kpis"]] == match["score"]
    assert all(len(k["zones"]) == 36 for k in match["team_kpis"])
    assert [(k["side"], k["robot"]) for k in match["robot_kpis"]] == [
        (side, robot) for side in ("blue", "yellow") for robot in range(3)
    ]
    events = match["events"]
    assert events["total"] == len(events["items"]) > 2
    assert [e["seq"] for e in events["items"]] == sorted(e["seq"] for e in events["items"])
    paged = web.client.get(
        f"/api/matches/{match_id}", params={"events_page": 2, "events_per_page": 2}
    ).json()["events"]
    assert paged["items"] == events["items"][2:4]
    assert (paged["page"], paged["per_page"], paged["total"]) == (2, 2, events["total"])


# --- refusals of reads ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("path", "message"),
    [
        ("/api/agents/999", "no agent with id 999"),
        ("/api/tournaments/999", "no tournament with id 999"),
        ("/api/tournaments/999/leaderboard", "no tournament with id 999"),
        ("/api/matches/999", "no match with id 999"),
    ],
)
def test_a_missing_record_is_a_json_404(web, path, message):
    response = web.client.get(path)
    assert response.status_code == 404
    assert response.json() == {"detail": message}


def test_writes_to_missing_records_are_404(web):
    auth = web.auth(web.admin)
    assert web.client.delete("/api/agents/999", headers=auth).status_code == 404
    assert web.client.post("/api/tournaments/999/cancel", headers=auth).status_code == 404


@pytest.mark.parametrize(
    "path",
    [
        f"/api/agents/{HUGE}",
        "/api/agents/0",
        "/api/agents/abc",
        f"/api/tournaments/{HUGE}",
        f"/api/matches/{HUGE}",
        f"/api/matches/{2**62 + 1}",
        f"/api/matches/{HUGE}/replay.rrd",
        f"/api/matches?agent={HUGE}",
        "/api/matches?page=0",
        "/api/matches?per_page=201",
        "/api/matches?status=lost",
        "/api/matches/1?events_per_page=1001",
        "/api/tournaments?status=done",
        f"/api/tournaments?page={HUGE}",
        "/api/agents?include_retired=maybe",
    ],
)
def test_out_of_range_parameters_are_422_not_500(web, path):
    response = web.client.get(path)
    assert response.status_code == 422
    assert response.json()["detail"]


def test_huge_ids_in_writes_are_422(web):
    auth = web.auth(web.admin)
    assert web.client.delete(f"/api/agents/{HUGE}", headers=auth).status_code == 422
    assert web.client.post(f"/api/tournaments/{HUGE}/cancel", headers=auth).status_code == 422


def test_every_route_documents_its_response_and_errors(web):
    schema = web.client.get("/openapi.json").json()
    for path, operations in schema["paths"].items():
        for method, operation in operations.items():
            success = [c for c in operation["responses"] if c.startswith("2")]
            assert success, (method, path)
            for code in success:
                assert operation["responses"][code].get("content"), (method, path, code)
            if method in ("post", "delete"):
                assert "401" in operation["responses"], (method, path)
                assert operation["security"] == [{"HTTPBearer": []}], (method, path)


def test_the_documented_modes_are_the_arenas():
    assert set(get_args(schemas.Mode)) == {m.value for m in Mode}


def test_the_leaderboard_follows_new_results_through_its_cache(web, played, play):
    first = {r["agent"]: r["games"] for r in web.client.get("/api/leaderboard").json()}
    assert first == {"scripted": 2, "random": 2}
    assert web.client.get("/api/leaderboard").json()[0]["games"] == 2  # served from the cache
    play(("scripted", "still"))
    after = {r["agent"]: r["games"] for r in web.client.get("/api/leaderboard").json()}
    assert after == {"scripted": 4, "random": 2, "still": 2}


def test_the_api_docs_load_their_assets_from_this_server(web):
    page = web.client.get("/docs")
    assert page.status_code == 200 and "cdn" not in page.text.lower()
    assert "/static-offline-docs/swagger-ui-bundle.js" in page.text
    assert web.client.get("/static-offline-docs/swagger-ui-bundle.js").status_code == 200
