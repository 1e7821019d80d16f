"""`vsss serve` as a user runs it: the API answers, its worker plays what is scheduled, bad
options are one-line errors."""

from __future__ import annotations

import os
import signal
import socket
import time
from pathlib import Path

import httpx2
import pytest
from serving import create_user, serve, vsss


def children(pid: int) -> list[int]:
    """Child process ids (Linux /proc)."""
    tasks = Path(f"/proc/{pid}/task")
    return [int(c) for t in tasks.iterdir() for c in (t / "children").read_text().split()]


def play(client: httpx2.Client, token: str, agents: list[str], served) -> dict:
    """Schedule a 2-match tournament of 100-step matches; its record once it has finished."""
    body = {"agents": agents, "matches_per_pair": 2, "steps": 100}
    created = client.post(
        "/api/tournaments", json=body, headers={"Authorization": f"Bearer {token}"}
    )
    assert created.status_code == 201, created.text
    assert created.json()["status"] == "pending"
    tid = created.json()["id"]
    deadline = time.monotonic() + 180
    while (tournament := client.get(f"/api/tournaments/{tid}").json())["status"] != "finished":
        assert time.monotonic() < deadline, (tournament, served.log_text())
        time.sleep(0.5)
    return tournament


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="finds the worker in /proc")
def test_vsss_serve_answers_the_api_and_its_worker_plays_a_scheduled_tournament(tmp_path):
    data = tmp_path / "data"
    with serve(data, "--workers", "1") as served:
        assert f"serving on {served.url}" in served.log_text()
        token = create_user(data, "alice")
        with httpx2.Client(base_url=served.url, timeout=30) as client:
            tournament = play(client, token, ["scripted", "random"], served)
            board = client.get(f"/api/tournaments/{tournament['id']}/leaderboard").json()
            assert tournament["progress"]["finished"] == 2
            assert tournament["progress"]["failed"] == 0
            assert sorted(row["agent"] for row in board) == ["random", "scripted"]
            # a worker that dies is restarted, and the next tournament is played all the same
            (worker,) = children(served.process.pid)
            os.kill(worker, signal.SIGKILL)
            assert play(client, token, ["scripted", "still"], served)["progress"]["failed"] == 0
        assert served.stop() == 0
    log = served.log_text()
    assert f"the tournament worker exited ({-signal.SIGKILL}); restarting it" in log
    assert log.count("tournament worker started") == 2
    assert log.count("tournament worker stopped") == 1  # the second one, stopped with serve
    assert "Traceback" not in log


def test_a_port_in_use_is_a_one_line_error(tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        done = vsss(tmp_path / "data", "serve", "--port", str(port), "--no-viewer")
    assert done.returncode == 2
    assert done.stdout.strip() == f"cannot listen on 127.0.0.1:{port}: the port is in use"
    assert "Traceback" not in done.stderr
