"""`vsss serve` as a real subprocess on a free port, with its own temporary data directory."""

from __future__ import annotations

import contextlib
import dataclasses
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx2
import pytest

START_TIMEOUT_S = 120.0  # imports and migrations on a slow, busy machine
STOP_TIMEOUT_S = 90.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def vsss_env(data_dir: Path) -> dict[str, str]:
    env = {**os.environ, "VSSS_DATA_DIR": str(data_dir)}
    env.pop("VSSS_DATABASE_URL", None)
    return env


def vsss(data_dir: Path, *args: str) -> subprocess.CompletedProcess:
    """Run a `vsss` command on the same data directory."""
    return subprocess.run(
        [sys.executable, "-m", "cli", *args],
        env=vsss_env(data_dir),
        capture_output=True,
        text=True,
        timeout=120,
    )


def create_user(data_dir: Path, name: str) -> str:
    """A new user's API token (`vsss users create` prints it on its last line)."""
    done = vsss(data_dir, "users", "create", name)
    assert done.returncode == 0, done.stdout + done.stderr
    return done.stdout.strip().splitlines()[-1]


@dataclasses.dataclass
class Served:
    url: str
    data_dir: Path
    process: subprocess.Popen
    log: Path

    def log_text(self) -> str:
        return self.log.read_text(errors="replace")

    def stop(self) -> int:
        """SIGTERM, as a service manager stops it; its exit code."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
        try:
            return self.process.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            os.killpg(self.process.pid, signal.SIGKILL)
            raise AssertionError(f"vsss serve did not stop:\n{self.log_text()}") from None


@contextlib.contextmanager
def serve(data_dir: Path, *args: str) -> Iterator[Served]:
    """`vsss serve --port <free> --no-viewer ARGS`, answering /openapi.json; stopped after."""
    port = free_port()
    log = data_dir.parent / f"serve-{port}.log"
    data_dir.mkdir(parents=True, exist_ok=True)
    with log.open("wb") as out:
        process = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "cli",
                "serve",
                "--port",
                str(port),
                "--no-viewer",
                *args,
            ],
            env=vsss_env(data_dir),
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,  # so that a failed test can kill it with its worker
        )
    served = Served(f"http://127.0.0.1:{port}", data_dir, process, log)
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            assert process.poll() is None, f"vsss serve exited:\n{served.log_text()}"
            assert time.monotonic() < deadline, f"vsss serve did not answer:\n{served.log_text()}"
            with contextlib.suppress(httpx2.TransportError):
                if httpx2.get(f"{served.url}/openapi.json", timeout=5).status_code == 200:
                    break
            time.sleep(0.25)
        yield served
    finally:
        if process.poll() is None:
            with contextlib.suppress(AssertionError):
                served.stop()
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)  # (its worker child stops with its parent)


# --- Debian's chromium, for the browser tests (Playwright drives it) ----------------------------

CHROMIUM = Path("/usr/bin/chromium")
needs_chromium = pytest.mark.skipif(
    not CHROMIUM.exists(),
    reason="Debian's chromium is not at /usr/bin/chromium (.ci/run installs it: "
    "apt-get install chromium)",
)


def chromium_args(*, webgl: bool = False) -> list[str]:
    """Headless, no sandbox, nothing fetched behind the page's back; `webgl`: WebGL on the
    software rasteriser (the Rerun viewer needs it) instead of no GPU at all."""
    gpu = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader"] if webgl else ["--disable-gpu"]
    return ["--headless", "--no-sandbox", *gpu, "--disable-background-networking",
            "--disable-component-update", "--disable-sync"]  # fmt: skip
