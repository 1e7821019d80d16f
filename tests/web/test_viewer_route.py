"""The Rerun web viewer's files under `/viewer/`, on the app's own origin: only the viewer's
files, its own Content-Security-Policy, and clear errors (the browser test plays a replay)."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from web.app import create_app
from web.deps import get_database
from web.viewer import COMPLETE_MARK, VIEWER_FILES, VIEWER_PATH, rerun_version


@pytest.fixture
def viewer(web, monkeypatch):
    """`web`'s league with an app that serves the viewer, its files already extracted (made-up
    contents: the routes serve what the directory holds)."""
    files = web.data_dir / "viewer" / rerun_version()
    files.mkdir(parents=True)
    for name in VIEWER_FILES:
        (files / name).write_text(f"<!-- {name} -->")
    (files / COMPLETE_MARK).write_text(rerun_version())
    (web.data_dir / "league.db.secret").write_text("not for visitors")
    app = create_app(viewer_url=VIEWER_PATH)
    app.dependency_overrides[get_database] = lambda: web.db
    with TestClient(app, raise_server_exceptions=False) as client:
        yield client


def test_the_viewer_page_and_its_files_are_served_with_the_viewers_policy(viewer):
    assert viewer.get("/viewer", follow_redirects=False).headers["location"] == "/viewer/"
    page = viewer.get("/viewer/")
    assert page.status_code == 200 and page.text == "<!-- index.html -->"
    policy = page.headers["content-security-policy"]
    assert "'wasm-unsafe-eval'" in policy and "connect-src 'self'" in policy
    assert "frame-ancestors 'self'" in policy and page.headers["x-frame-options"] == "SAMEORIGIN"
    wasm = viewer.get("/viewer/re_viewer_bg.wasm")
    assert wasm.status_code == 200 and wasm.headers["content-type"] == "application/wasm"
    # the rest of the site keeps its no-script policy
    assert "script-src 'none'" in viewer.get("/").headers["content-security-policy"]


@pytest.mark.parametrize(
    "name", ["nope.js", ".complete", "..%2f..%2fleague.db.secret", "%2e%2e/league.db.secret"]
)
def test_nothing_but_the_viewers_files_is_served(viewer, name):
    response = viewer.get(f"/viewer/{name}")
    assert response.status_code == 404
    assert "not for visitors" not in response.text


def test_the_match_page_frames_the_viewer_from_its_own_origin(viewer, played):
    from league.models import Match

    with viewer.app.dependency_overrides[get_database]().session() as session:
        match_id = session.query(Match).first().id
    page = viewer.get(f"/matches/{match_id}")
    assert page.status_code == 200
    assert f'src="/viewer/?url=http%3A//testserver/api/matches/{match_id}/replay.rrd' in page.text
    assert "frame-src 'self'" in page.headers["content-security-policy"]
