"""The replay on a match page plays in a real browser: Debian's chromium (WebGL on the software
rasteriser), driven by Playwright, against `vsss serve` with its viewer, on a league with one
recorded match. The viewer, framed by the match page, must fetch the recording itself (status
200) and report no load error. Screenshots of each page go to a temporary folder (printed)."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import httpx2
import pytest
from serving import CHROMIUM, chromium_args, create_user, needs_chromium, serve

CHROMIUM_ARGS = chromium_args(webgl=True)
# what the viewer says when it cannot open the recording or start ("Failed to load HTTP url:
# ...: Failed to fetch" is today's CORS failure); the "Failed to fetch" of its telemetry and
# update check, refused by the page's policy, are not load errors
LOAD_ERRORS = (
    "failed to load",
    "data source failed",
    "failed to start",
    "has crashed",
    "error occurred during loading",
)

pytestmark = [
    pytest.mark.browser,
    pytest.mark.slow,
    needs_chromium,
]


def one_recorded_match(url: str, token: str) -> int:
    auth = {"Authorization": f"Bearer {token}"}
    request = {"agents": ["scripted", "random"], "matches_per_pair": 1, "steps": 200}
    tid = httpx2.post(f"{url}/api/tournaments", json=request, headers=auth).json()["id"]
    deadline = time.monotonic() + 120
    while httpx2.get(f"{url}/api/tournaments/{tid}").json()["status"] != "finished":
        assert time.monotonic() < deadline, "the tournament did not finish"
        time.sleep(0.5)
    # (the tournament's: the ladder plays in the gaps too)
    matches = httpx2.get(f"{url}/api/matches", params={"tournament": tid}).json()["items"]
    return matches[0]["id"]


def test_the_match_page_plays_its_replay_in_the_viewer(tmp_path):
    from playwright.sync_api import expect, sync_playwright

    shots = Path(tempfile.mkdtemp(prefix="vsss-screenshots-"))
    print(f"screenshots in {shots}")
    data = tmp_path / "data"
    with serve(data, "--workers", "1", "--viewer") as served:
        match_id = one_recorded_match(served.url, create_user(data, "ada"))
        rrd = f"/api/matches/{match_id}/replay.rrd"
        fetched: list[tuple[str, int]] = []  # (path, status) of every response, frames included
        console: list[str] = []
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1280, "height": 1600})
            page.on("response", lambda r: fetched.append((httpx2.URL(r.url).path, r.status)))
            page.on(
                "console",
                lambda m: (
                    console.append(f"{m.type}: {m.text}")
                    if m.type in ("error", "warning")
                    else None
                ),
            )

            page.goto(f"{served.url}/")
            expect(page.locator("h1")).to_have_text("Ladder")
            page.screenshot(path=shots / "ladder.png", full_page=True)
            page.goto(f"{served.url}/leaderboard")
            expect(page.locator("h1")).to_have_text("Leaderboard")
            page.screenshot(path=shots / "leaderboard.png", full_page=True)

            page.goto(f"{served.url}/matches/{match_id}")
            frame_element = page.locator("iframe.replay-viewer")
            frame_element.scroll_into_view_if_needed()  # (the frame loads lazily)
            viewer = frame_element.content_frame
            # the viewer draws into its canvas once its wasm has started
            expect(viewer.locator("canvas#the_canvas_id")).to_be_visible(timeout=120_000)
            deadline = time.monotonic() + 60
            while (rrd, 200) not in fetched and time.monotonic() < deadline:
                page.wait_for_timeout(500)
            page.wait_for_timeout(3000)  # let it read and draw the recording
            page.screenshot(path=shots / "match.png", full_page=True)
            frame_element.screenshot(path=shots / "viewer.png")
            browser.close()
    print("\n".join(console))
    statuses = [status for path, status in fetched if path == rrd]
    assert 200 in statuses, (statuses, fetched)
    load_errors = [m for m in console if any(e in m.lower() for e in LOAD_ERRORS)]
    assert load_errors == [], load_errors
    # the viewer is the app's own, on its origin: every file it loaded came from there
    assert any(path.startswith("/viewer/") for path, _ in fetched), fetched
