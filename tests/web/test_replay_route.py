"""The replay route and the match page's viewer fragment (mounted by the web app)."""

from __future__ import annotations

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from rerun.chunk import RrdReader

from league.batch import play_batch
from league.db import open_database
from league.registration import resolve_participants
from league.schedule import TournamentConfig
from league.settings import get_settings
from league.store import claim_batch, create_tournament, job_for, record_outcome
from web.deps import AppState, get_database
from web.routes.replays import router, viewer_fragment


@pytest.fixture
def client(tmp_path, monkeypatch):
    monkeypatch.setenv("VSSS_DATA_DIR", str(tmp_path))
    monkeypatch.delenv("VSSS_DATABASE_URL", raising=False)
    get_settings.cache_clear()
    db = open_database(get_settings().database)
    with db.session() as session:
        a, b = resolve_participants(session, ["scripted", "random"])
        config = TournamentConfig(format="round-robin", agents=(a.id, b.id), matches_per_pair=1,
                                  match_steps=100)  # fmt: skip
        tid = create_tournament(session, config).id
        jobs = [job_for(m) for m in claim_batch(session, tid, "r", size=1)]
    (outcome,) = play_batch(jobs)
    assert record_outcome(db, outcome, runner_id="r", data_dir=tmp_path)
    app = FastAPI()
    app.state.web = AppState()
    app.include_router(router)
    app.dependency_overrides[get_database] = lambda: db

    @app.get("/matches/{match_id}/replay-fragment")
    def fragment(match_id: int, request: Request) -> str:  # noqa: F821
        return viewer_fragment(request, match_id, viewer_url="http://127.0.0.1:9090")

    yield TestClient(app), tmp_path
    db.dispose()
    get_settings.cache_clear()


def test_the_replay_is_served_as_a_rerun_recording(client):
    http, data_dir = client
    response = http.get("/api/matches/1/replay.rrd")
    assert response.status_code == 200
    assert response.headers["content-type"] == "application/x-rerun"
    assert response.content[:4] == b"RRF2"
    cached = data_dir / "replays" / "m1.rrd"
    assert cached.read_bytes() == response.content
    paths = {c.entity_path for c in RrdReader(cached).stream().to_chunks()}
    assert {"/ball", "/robots/blue/0", "/events"} <= paths
    assert http.get("/api/matches/1/replay.rrd").content == response.content  # from the cache


def test_a_missing_replay_is_a_json_404(client):
    http, _ = client
    response = http.get("/api/matches/5/replay.rrd")
    assert response.status_code == 404
    assert response.json() == {"detail": "no match with id 5"}
    assert http.get("/api/matches/abc/replay.rrd").status_code == 422


def test_the_viewer_fragment_embeds_the_local_viewer_with_a_fallback():
    from starlette.requests import Request

    app = FastAPI()
    app.include_router(router)
    scope = {
        "type": "http", "app": app, "router": app.router, "method": "GET", "path": "/",
        "headers": [], "query_string": b"", "server": ("testserver", 80), "scheme": "http",
    }  # fmt: skip
    html = viewer_fragment(Request(scope), 3, viewer_url="http://127.0.0.1:9090")
    assert 'src="http://127.0.0.1:9090?url=http%3A//testserver/api/matches/3/replay.rrd"' in html
    assert 'href="/api/matches/3/replay.rrd"' in html  # the download link is relative
    assert "rerun match-3.rrd" in html and "vsss replay 3 --verify" in html
    assert "cdn" not in html.lower()
    assert "not running" in viewer_fragment(Request(scope), 3, viewer_url=None)


def test_concurrent_first_requests_share_one_build(client, monkeypatch):
    import threading
    import time

    import arena.replay

    http, data_dir = client
    writes = []
    original = arena.replay.write_rrd

    def slow_write(path, *args, **kwargs):  # a long match: the build takes a while
        writes.append(path)
        time.sleep(0.3)
        return original(path, *args, **kwargs)

    monkeypatch.setattr(arena.replay, "write_rrd", slow_write)
    barrier = threading.Barrier(5)
    responses = []

    def ask() -> None:
        barrier.wait()
        responses.append(http.get("/api/matches/1/replay.rrd"))

    threads = [threading.Thread(target=ask) for _ in range(5)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert [r.status_code for r in responses] == [200] * 5
    assert len({r.content for r in responses}) == 1 and len(writes) == 1
    assert http.app.state.web.caches.replays.leased() == {}  # every lease given back
    assert [p.name for p in (data_dir / "replays").iterdir()] == ["m1.rrd"]


def test_a_replay_range_request_still_works(client):
    http, _ = client
    whole = http.get("/api/matches/1/replay.rrd").content
    part = http.get("/api/matches/1/replay.rrd", headers={"Range": "bytes=0-3"})
    assert part.status_code == 206 and part.content == whole[:4] == b"RRF2"
    assert http.app.state.web.caches.replays.leased() == {}
