"""`vsss serve` as a user runs it: the API answers, its worker plays what is scheduled, several
web processes share its port, bad options are one-line errors."""

from __future__ import annotations

import os
import signal
import socket
import time
from pathlib import Path

import httpx2
import pytest
from serving import create_user, serve, vsss
from typer.testing import CliRunner

from cli import app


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


def stored_board(client: httpx2.Client, path: str, timeout_s: float = 60.0) -> list:
    """The board at `path` once the worker's board keeper has stored it (within a second or
    so of the last match)."""
    deadline = time.monotonic() + timeout_s
    while not (board := client.get(path).json()) and time.monotonic() < deadline:
        time.sleep(0.2)
    return board


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="finds the worker in /proc")
def test_vsss_serve_answers_the_api_and_its_worker_plays_a_scheduled_tournament(tmp_path):
    data = tmp_path / "data"
    with serve(data, "--workers", "1") as served:
        assert f"serving on {served.url}" in served.log_text()
        token = create_user(data, "alice")
        with httpx2.Client(base_url=served.url, timeout=30) as client:
            tournament = play(client, token, ["scripted", "random"], served)
            board = stored_board(client, f"/api/tournaments/{tournament['id']}/leaderboard")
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


def answering_pid(port: int, processes: list) -> int | None:
    """Open a connection to the server on `port`, get one page through it and return the pid
    of whichever of `processes` (psutil) holds the connection's other end."""
    with socket.create_connection(("127.0.0.1", port), timeout=30) as conn:
        conn.sendall(b"GET /openapi.json HTTP/1.1\r\nHost: localhost\r\n\r\n")
        with conn.makefile("rb") as answer:
            assert answer.readline().startswith(b"HTTP/1.1 200")
        client_port = conn.getsockname()[1]
        for process in processes:
            for c in process.net_connections(kind="tcp"):
                if c.raddr and c.raddr.port == client_port and c.laddr.port == port:
                    return process.pid
    return None


def still_running(processes: list) -> list:
    import psutil

    def running(process) -> bool:
        try:
            return process.status() != psutil.STATUS_ZOMBIE  # exited, not yet reaped
        except psutil.NoSuchProcess:
            return False

    deadline = time.monotonic() + 10
    while (left := [p for p in processes if running(p)]) and time.monotonic() < deadline:
        time.sleep(0.1)
    return left


@pytest.mark.slow
def test_vsss_serve_with_two_web_processes_answers_from_both_and_stops_them_all(tmp_path):
    psutil = pytest.importorskip("psutil")
    with serve(tmp_path / "data", "--web-processes", "2", "--no-worker") as served:
        children = psutil.Process(served.process.pid).children(recursive=True)
        # uvicorn's worker processes are multiprocessing's spawned children (beside them:
        # multiprocessing's resource tracker)
        web = [c for c in children if "spawn_main" in " ".join(c.cmdline())]
        assert len(web) == 2, [c.cmdline() for c in children]
        with httpx2.Client(base_url=served.url, timeout=30) as client:
            for page in ("/", "/agents", "/tournaments", "/docs"):
                assert client.get(page).status_code == 200, page
        port = int(served.url.rsplit(":", 1)[1])
        answered: set[int | None] = set()
        for _ in range(40):  # the kernel hands each new connection to one of them
            answered.add(answering_pid(port, web))
            if answered == {p.pid for p in web}:
                break
        assert answered == {p.pid for p in web}
        assert served.stop() == 0
    assert still_running(children) == []
    log = served.log_text()
    assert log.count("Application startup complete.") == 2
    assert "Traceback" not in log


@pytest.mark.parametrize("value", ["0", "-2"])
def test_web_processes_below_one_is_a_clear_error(value):
    result = CliRunner().invoke(app, ["serve", "--no-viewer", "--web-processes", value])
    assert result.exit_code == 2
    assert "web processes must be at least 1" in result.output


def test_the_served_connections_do_not_wait_for_delayed_acks():
    """`vsss serve` binds its own socket: asyncio turns Nagle off on the connections only when
    that socket says it is TCP, else a kept-alive connection's every response waits ~40 ms."""
    import asyncio

    from cli.serve import _listen

    sock = _listen("127.0.0.1", 0)
    seen: list[int] = []

    async def main() -> None:
        async def handle(reader, writer) -> None:
            raw = writer.get_extra_info("socket")
            seen.append(raw.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY))
            writer.close()

        server = await asyncio.start_server(handle, sock=sock)
        port = sock.getsockname()[1]
        _, writer = await asyncio.open_connection("127.0.0.1", port)
        while not seen:
            await asyncio.sleep(0.01)
        writer.close()
        server.close()

    asyncio.run(asyncio.wait_for(main(), 30))
    assert seen == [1]
