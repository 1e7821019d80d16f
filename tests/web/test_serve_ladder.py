"""The ladder's promise, end to end: a bundle uploaded over HTTP to a running `vsss serve`,
with nothing else scheduled, reaches the home page's board with an interval by itself.

The matches are short (the ladder made with `STEPS` a match before the service starts), so
the test waits for tens of seconds, not minutes; bench/ladder_first_rating.py measures the
same with the mode's full matches (the README's figure)."""

from __future__ import annotations

import shutil
import time

import httpx2
import pytest
from serving import create_user, serve

from agents.bundle import pack_bundle
from agents.registry import SHIPPED_DIR
from league.db import open_database
from league.ladder import ensure_ladder
from league.settings import Settings

STEPS = 150
WAIT_S = 600.0  # a bound for a slow, busy machine, not a target


@pytest.mark.slow
def test_an_upload_is_rated_on_the_home_board_with_nothing_scheduled(tmp_path):
    data = tmp_path / "data"
    token = create_user(data, "alice")
    db = open_database(Settings(data_dir=data).database)
    with db.session() as session:
        ensure_ladder(session, match_steps=STEPS)
    db.dispose()
    src = tmp_path / "newcomer"
    shutil.copytree(SHIPPED_DIR / "scripted-v1", src)
    toml = (src / "agent.toml").read_text().replace('name = "scripted-v1"', 'name = "newcomer"')
    (src / "agent.toml").write_text(toml)
    pack_bundle(src, tmp_path / "newcomer.zip")

    with serve(data) as served, httpx2.Client(base_url=served.url, timeout=30) as client:
        with (tmp_path / "newcomer.zip").open("rb") as f:
            answer = client.post(
                "/api/agents",
                files={"bundle": ("newcomer.zip", f, "application/zip")},
                headers={"Authorization": f"Bearer {token}"},
            )
        assert answer.status_code == 201, answer.text
        deadline = time.monotonic() + WAIT_S
        row = None
        while time.monotonic() < deadline:
            board = client.get("/api/ladder").json()
            row = next((r for r in board["rows"] if r["label"] == "newcomer@1.0.0"), None)
            if row is not None and row["low"] is not None:
                break
            time.sleep(1.0)
        assert row is not None and row["low"] is not None, served.log_text()[-4000:]
        assert row["low"] <= row["rating"] <= row["high"]
        assert row["games"] >= 2  # a colour-swapped pair at least
        home = client.get("/").text
        assert "newcomer@1.0.0" in home
        # every game of the ladder is on its board, none twice
        assert board["matches"] <= board["recorded"]
        assert served.stop() == 0
    assert "Traceback" not in served.log_text()
