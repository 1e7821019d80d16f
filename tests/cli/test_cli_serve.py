"""`vsss worker --executor ray`: a pending tournament played on a Ray cluster (a local head
started with `ray start`, token authentication on, joined by address as the compose runner
does), and the options' errors."""

from __future__ import annotations

import contextlib
import logging
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from sqlalchemy import select
from typer.testing import CliRunner

from cli import app
from league.db import open_database
from league.models import Match, Tournament

RAY = Path(sys.executable).with_name("ray")
RAY_START_S = 90.0


def vsss(*args: str, **env: str):
    return CliRunner().invoke(app, list(args), env=env or None)


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.fixture
def ray_head(tmp_path):
    """A one-node Ray cluster with 2 CPUs, as `ray start --head --block`; yields its address
    and the environment (the cluster's token) that its clients need."""
    if not RAY.is_file():
        pytest.skip("Ray is not installed (pip install 'vsss-league[ray]')")
    env = {**os.environ, "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(32)}
    port = free_port()
    temp_dir = tempfile.mkdtemp(prefix="vsss-ray-", dir="/tmp")  # short: Unix socket paths
    log_path = tmp_path / "ray-head.log"
    with log_path.open("w") as log:
        head = subprocess.Popen(
            [str(RAY), "start", "--head", "--block", "--num-cpus=2", "--disable-usage-stats",
             f"--port={port}", f"--ray-client-server-port={free_port()}",
             f"--dashboard-port={free_port()}", f"--dashboard-agent-listen-port={free_port()}",
             f"--temp-dir={temp_dir}"],
            stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True,
        )  # fmt: skip
    try:
        deadline = time.monotonic() + RAY_START_S
        while "Ray runtime started" not in log_path.read_text():
            if head.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"ray start failed:\n{log_path.read_text()[-3000:]}")
            time.sleep(0.5)
        yield f"127.0.0.1:{port}", env
    finally:
        head.terminate()  # `ray start --block` stops the processes it started
        try:
            head.wait(30)
        except subprocess.TimeoutExpired:
            head.kill()
            head.wait()
        with contextlib.suppress(ProcessLookupError):
            os.killpg(head.pid, signal.SIGKILL)  # any straggler of its session
        shutil.rmtree(temp_dir, ignore_errors=True)


@pytest.mark.slow
def test_worker_plays_a_pending_tournament_on_a_ray_cluster(league_env, ray_head):
    address, env = ray_head
    created = vsss(
        "tournament", "create", "--agents", "scripted-v1,random", "--matches-per-pair", "2",
        "--steps", "80", "--seed", "3",
    )  # fmt: skip
    assert created.exit_code == 0, created.output
    env = {**env, "VSSS_DATA_DIR": str(league_env), "VSSS_RAY_ADDRESS": address}
    env.pop("VSSS_DATABASE_URL", None)
    worker = subprocess.run(
        [sys.executable, "-m", "cli", "worker", "--executor", "ray", "--once", "--no-ladder"],
        env=env, capture_output=True, text=True, timeout=240,
    )  # fmt: skip
    assert worker.returncode == 0, worker.stderr[-3000:]
    assert "tournament worker started (RayExecutor," in worker.stderr
    assert "tournament 1: finished, 2/2 matches (0 failed)" in worker.stderr
    db = open_database(f"sqlite:///{league_env / 'league.db'}")
    try:
        with db.session() as session:
            assert session.get(Tournament, 1).status == "finished"
            matches = session.execute(select(Match.status, Match.error)).all()
            # the shipped bundle was loaded in the Ray workers by its stored path and sha256
            assert [tuple(m) for m in matches] == [("finished", None)] * 2
    finally:
        db.dispose()


def test_address_with_the_local_executor_is_a_one_line_error(league_env):
    result = vsss("worker", "--address", "ray-head:6379", "--once")
    assert result.exit_code == 2
    assert result.output == "--address applies to --executor ray only\n"
    assert not (league_env / "league.db").exists()  # refused before the database is opened


def test_an_address_from_the_environment_is_ignored_by_the_local_executor(league_env, caplog):
    with caplog.at_level(logging.WARNING, logger="league.daemon"):
        result = vsss("worker", "--once", VSSS_RAY_ADDRESS="ray-head:6379")
    assert result.exit_code == 0, result.output
    assert "VSSS_RAY_ADDRESS is set but the executor is local: ignored" in caplog.messages
