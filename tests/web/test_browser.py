"""The pages in a real browser, as a person uses them: upload an agent, schedule a tournament,
watch it finish, open one of its matches. Debian's chromium, driven by Playwright, against
`vsss serve` in a subprocess (its worker plays the tournament)."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest
from serving import CHROMIUM, chromium_args, create_user, needs_chromium, serve

from agents.bundle import pack_bundle
from agents.registry import SHIPPED_DIR

CHROMIUM_ARGS = chromium_args()

pytestmark = [
    pytest.mark.browser,
    pytest.mark.slow,
    needs_chromium,
]


def bundle_zip(tmp_path: Path, version: str) -> Path:
    """The shipped scripted bundle as a new agent: another name (the shipped bundles' names
    are the operator's) and version, packed as a .zip."""
    src = tmp_path / "bundle"
    shutil.copytree(SHIPPED_DIR / "scripted-v1", src)
    toml = (src / "agent.toml").read_text().replace('name = "scripted-v1"', 'name = "ada-v1"')
    (src / "agent.toml").write_text(toml.replace('version = "1.0.0"', f'version = "{version}"'))
    out = tmp_path / f"ada-v1-{version}.zip"
    pack_bundle(src, out)
    return out


def test_upload_schedule_watch_and_read_a_match(tmp_path):
    from playwright.sync_api import expect, sync_playwright

    upload = bundle_zip(tmp_path, "1.0.7")
    label = "ada-v1@1.0.7"
    data = tmp_path / "data"
    with serve(data, "--workers", "1") as served, sync_playwright() as pw:
        token = create_user(data, "ada")
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        page = browser.new_page()
        page.set_default_timeout(30_000)
        expect.set_options(timeout=30_000)

        page.goto(f"{served.url}/")
        expect(page.locator("h1")).to_have_text("Ladder")
        page.get_by_role("link", name="Leaderboard", exact=True).click()
        expect(page).to_have_url(f"{served.url}/leaderboard")
        expect(page.locator("h1")).to_have_text("Leaderboard")

        page.get_by_role("link", name="Agents", exact=True).click()
        expect(page).to_have_url(f"{served.url}/agents")
        form = page.locator("form#upload-form")
        form.locator("input[name=token]").fill(token)
        form.locator("input[name=bundle]").set_input_files(upload)
        form.get_by_role("button", name="Upload").click()
        expect(page).to_have_url(re.compile(r"/agents/\d+$"))
        expect(page.locator("h1")).to_have_text(label)

        page.get_by_role("link", name="Tournaments", exact=True).click()
        form = page.locator("form#schedule-form")
        form.locator("input[name=token]").fill(token)
        form.get_by_label(label, exact=True).check()
        form.get_by_label(re.compile(r"^random( \(built-in\))?$")).check()
        form.locator("input[name=matches_per_pair]").fill("2")
        form.locator("input[name=steps]").fill("100")
        form.get_by_role("button", name="Schedule").click()
        expect(page).to_have_url(re.compile(r"/tournaments/\d+$"))

        # the page refreshes itself every 3 s while the worker plays the two matches
        expect(page.locator("#status")).to_have_text("finished", timeout=90_000)
        page.locator("table#results a[href^='/matches/']").first.click()
        expect(page).to_have_url(re.compile(r"/matches/\d+$"))
        expect(page.locator("#score")).to_have_text(re.compile(r"\d+\s*[-–]\s*\d+"))
        expect(page.locator("table#team-kpis")).to_contain_text(label)
        expect(page.locator("table#events")).to_be_visible()
        browser.close()
