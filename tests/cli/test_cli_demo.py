"""`vsss demo --serve` (what `make demo` runs): the web service answers at once on a fresh
data directory while its worker plays the demo league in the background; the board is
printed when the league ends, and a second start shows the stored league again."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx2
import pytest

from agents.registry import BUILTINS, shipped_bundles

FIRST_PAGE_S = 30.0  # the bound: a page within 30 s of `make demo` starting
LEAGUE_S = 300.0  # 55 short matches on a busy 2-core machine
# the demo's round robin: every built-in team and every shipped bundle, one match a pair
ENTRIES = len(BUILTINS) + len(shipped_bundles())
PAIRS = ENTRIES * (ENTRIES - 1) // 2
ARGS = ("--matches-per-pair", "1", "--steps", "40", "--no-viewer", "--workers", "1")


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def start(data_dir: Path, port: int, log: Path) -> subprocess.Popen:
    env = {**os.environ, "VSSS_DATA_DIR": str(data_dir), "COLUMNS": "80"}
    env.pop("VSSS_DATABASE_URL", None)
    command = [sys.executable, "-m", "cli", "demo", "--serve", "--port", str(port), *ARGS]
    with log.open("wb") as out:
        return subprocess.Popen(
            command, env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
        )


def wait_for(predicate, timeout_s: float, what: str, log: Path):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"no {what} within {timeout_s:.0f} s:\n{log.read_text(errors='replace')}")


def first_200(url: str):
    try:
        return httpx2.get(url, timeout=5.0).status_code == 200
    except httpx2.HTTPError:
        return False


def stop(process: subprocess.Popen) -> int:
    process.send_signal(signal.SIGINT)  # Ctrl-C, as in the terminal
    try:
        return process.wait(90)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        raise


@pytest.mark.slow
def test_demo_serve_answers_at_once_and_prints_the_board_when_the_league_ends(tmp_path):
    data_dir, port = tmp_path / "data", free_port()
    url, log = f"http://127.0.0.1:{port}", tmp_path / "demo.log"
    began = time.monotonic()
    process = start(data_dir, port, log)
    try:
        wait_for(lambda: first_200(f"{url}/"), FIRST_PAGE_S, "page", log)
        first_page_s = time.monotonic() - began
        assert f"serving on {url}" in log.read_text()
        # the league is scheduled in the service, not played before it
        wait_for(lambda: "demo league: tournament 1" in log.read_text(), 60, "league", log)
        page = httpx2.get(f"{url}/tournaments/1", timeout=10.0)
        assert page.status_code == 200 and "demo league" in page.text
        status = httpx2.get(f"{url}/api/tournaments/1", timeout=10.0).json()
        assert status["progress"]["planned"] == PAIRS and len(status["entries"]) == ENTRIES
        assert "demo league: finished" not in log.read_text()  # the page came first
        wait_for(lambda: "demo league: finished" in log.read_text(), LEAGUE_S, "board", log)
        text = wait_for(lambda: "Ctrl-C stops the service" in (t := log.read_text()) and t,
                        30, "board", log)  # fmt: skip
        board = text[text.index("demo league: finished") :]
        assert f"{PAIRS}/{PAIRS} matches" in board and "W/D/L" in board and "points" in board
        assert all(len(line) <= 80 for line in board.splitlines()), board
        assert "\u2026" not in board
    finally:
        assert stop(process) == 0, log.read_text()
    print(f"vsss demo --serve: GET / answered 200 after {first_page_s:.1f} s")
    # a second start shows the stored league again instead of playing it anew
    log2 = tmp_path / "again.log"
    process = start(data_dir, port, log2)
    try:
        wait_for(lambda: "Ctrl-C stops the service" in log2.read_text(), 60, "board", log2)
        text = log2.read_text()
        assert "demo league: tournament 1," in text and "tournament 2" not in text
        assert f"{PAIRS}/{PAIRS} matches" in text
    finally:
        assert stop(process) == 0, log2.read_text()


def test_demo_serve_refuses_a_taken_port_clearly(tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        log = tmp_path / "demo.log"
        process = start(tmp_path / "data", port, log)
        assert process.wait(120) == 2
    assert f"cannot listen on 127.0.0.1:{port}: the port is in use" in log.read_text()
