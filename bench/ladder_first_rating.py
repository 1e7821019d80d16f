"""How long a new upload waits for its rating: `vsss serve` on a fresh league, one bundle
uploaded over HTTP, and the seconds until the home page's board (the ladder's) shows it with
an interval.

    .venv/bin/python bench/ladder_first_rating.py                    # the ladder as shipped
    .venv/bin/python bench/ladder_first_rating.py --match-steps 300  # shorter matches

A fresh data directory, a user made with `vsss users create`, then `vsss serve --no-viewer`
(its worker on every core, the ladder on, as a user starts it). Once it answers, the shipped
scripted bundle is uploaded as `newcomer@1.0.0` (`POST /api/agents`), and `GET /api/ladder`
is asked every second until the newcomer's row has an interval; the home page is then read
to check that it shows the row. Printed: the seconds from the upload's answer to the row
(and to the home page), the newcomer's games and interval then, and the ladder matches
recorded by then (the built-in teams' placement pairs, played from the worker's start on,
come before the upload's own). `--match-steps` makes the ladder with shorter matches before
the service starts (the default: the mode's 2000 steps).

Measured (issue 21, 2026-12-17, this 2-core machine, other jobs running): see the README's
"The standing ladder".
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx2
from api_load import free_port, vsss  # bench/ is on the path of its scripts

from agents.bundle import pack_bundle
from agents.registry import SHIPPED_DIR

START_TIMEOUT_S = 120.0
LABEL = "newcomer@1.0.0"


def newcomer_zip(work: Path) -> Path:
    """The shipped scripted bundle, renamed: a distinct agent for the league."""
    src = work / "newcomer"
    shutil.copytree(SHIPPED_DIR / "scripted-v1", src)
    toml = (src / "agent.toml").read_text().replace('name = "scripted-v1"', 'name = "newcomer"')
    (src / "agent.toml").write_text(toml)
    out = work / "newcomer.zip"
    pack_bundle(src, out)
    return out


def make_ladder(env: dict[str, str], match_steps: int) -> None:
    """The default ladder, made before the worker starts, with `match_steps` a match."""
    code = (
        "from league.db import open_database\n"
        "from league.ladder import ensure_ladder\n"
        "db = open_database()\n"
        "with db.session() as s:\n"
        f"    ensure_ladder(s, match_steps={int(match_steps)})\n"
        "db.dispose()\n"
    )
    subprocess.run([sys.executable, "-c", code], env=env, check=True, timeout=120)


def row_of(board: dict) -> dict | None:
    return next((r for r in board["rows"] if r["label"] == LABEL), None)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--match-steps", type=int, default=None, help="default: the mode's")
    parser.add_argument("--workers", type=int, default=None, help="default: every core")
    parser.add_argument("--timeout", type=float, default=900.0, help="give up after (s)")
    args = parser.parse_args()

    work = Path(tempfile.mkdtemp(prefix="ladder-bench-"))
    env = {**os.environ, "VSSS_DATA_DIR": str(work / "data")}
    env.pop("VSSS_DATABASE_URL", None)
    token = vsss(env, "users", "create", "alice").strip().splitlines()[-1]
    if args.match_steps is not None:
        make_ladder(env, args.match_steps)
    bundle = newcomer_zip(work)
    port = free_port()
    command = [sys.executable, "-m", "cli", "serve", "--port", str(port), "--no-viewer"]
    if args.workers is not None:
        command += ["--workers", str(args.workers)]
    log = (work / "serve.log").open("wb")
    process = subprocess.Popen(
        command, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
    )
    url = f"http://127.0.0.1:{port}"
    try:
        with httpx2.Client(base_url=url, timeout=30) as client:
            deadline = time.monotonic() + START_TIMEOUT_S
            while True:
                if process.poll() is not None or time.monotonic() > deadline:
                    raise SystemExit(f"vsss serve did not start: see {work / 'serve.log'}")
                with contextlib.suppress(httpx2.TransportError):
                    if client.get("/openapi.json").status_code == 200:
                        break
                time.sleep(0.25)
            started = time.monotonic()
            with bundle.open("rb") as f:
                answer = client.post(
                    "/api/agents",
                    files={"bundle": (bundle.name, f, "application/zip")},
                    headers={"Authorization": f"Bearer {token}"},
                )
            if answer.status_code != 201:
                raise SystemExit(f"the upload was refused: {answer.status_code} {answer.text}")
            uploaded = time.monotonic()
            row, board = None, None
            while time.monotonic() - uploaded < args.timeout:
                reply = client.get("/api/ladder")
                if reply.status_code == 200:
                    board = reply.json()
                    row = row_of(board)
                    if row is not None and row["low"] is not None and row["high"] is not None:
                        break
                time.sleep(1.0)
            else:
                raise SystemExit(f"no interval for {LABEL} after {args.timeout:.0f} s")
            rated = time.monotonic()
            while LABEL not in client.get("/").text:
                time.sleep(0.5)
            shown = time.monotonic()
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGTERM)
            try:
                process.wait(90)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
        log.close()
    steps = "the mode's" if args.match_steps is None else str(args.match_steps)
    print(f"ladder matches of {steps} steps; the upload took {uploaded - started:.1f} s")
    print(f"upload -> rated on GET /api/ladder: {rated - uploaded:6.1f} s")
    print(f"upload -> on the home page:         {shown - uploaded:6.1f} s")
    print(
        f"{LABEL}: {row['rating']:+.0f} Elo [{row['low']:+.0f}, {row['high']:+.0f}] over "
        f"{row['games']} games; board of {board['matches']} ladder matches "
        f"({board['intervals']} intervals)"
    )
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
