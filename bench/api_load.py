"""How the web service holds up under load while its worker plays a tournament.

    .venv/bin/python bench/api_load.py [--clients 50] [--duration 20] [--max-requests 20000]

Loopback only. Starts `vsss serve` (a subprocess, no viewer, one worker process) on a free
port with a temporary data directory, schedules a small league through the API and waits
for it (six 2000-step matches: scripted, random and still), then schedules a large one that
the worker keeps playing in the background (the database is being written throughout).
`--clients` concurrent clients (httpx2.AsyncClient, one connection each) then request the
leaderboard page `/` and a match page `/matches/{id}` in turn, for `--duration` seconds or
`--max-requests` requests, whichever comes first. Figures printed: each page's latency one
request at a time (what it costs the server), then under load requests per second and
p50/p95/p99 latency per page and overall, and whether p99 meets the 200 ms target.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx2
import numpy as np

TARGET_P99_MS = 200.0
START_TIMEOUT_S = 120.0
LEAGUE_TIMEOUT_S = 300.0
SERIAL_REQUESTS = 10


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def vsss(env: dict[str, str], *args: str) -> str:
    done = subprocess.run(
        [sys.executable, "-m", "cli", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    return done.stdout


def wait_until_up(url: str, server: subprocess.Popen) -> None:
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        if server.poll() is not None:
            raise SystemExit(f"vsss serve exited with code {server.returncode}")
        with contextlib.suppress(httpx2.TransportError):
            if httpx2.get(f"{url}/openapi.json", timeout=5).status_code == 200:
                return
        time.sleep(0.25)
    raise SystemExit(f"vsss serve did not answer within {START_TIMEOUT_S:.0f} s")


def schedule(client: httpx2.Client, token: str, **body) -> int:
    r = client.post("/api/tournaments", json=body, headers={"Authorization": f"Bearer {token}"})
    r.raise_for_status()
    return r.json()["id"]


def wait_finished(client: httpx2.Client, tid: int) -> None:
    deadline = time.monotonic() + LEAGUE_TIMEOUT_S
    while client.get(f"/api/tournaments/{tid}").json()["status"] != "finished":
        if time.monotonic() > deadline:
            raise SystemExit(f"tournament {tid} did not finish within {LEAGUE_TIMEOUT_S:.0f} s")
        time.sleep(0.5)


def timed_get(client: httpx2.Client, path: str) -> float:
    start = time.perf_counter()
    client.get(path).raise_for_status()
    return time.perf_counter() - start


async def one_client(
    url: str, paths: list[str], *, deadline: float, budget: list[int], out: list
) -> None:
    """Request the pages in turn until the deadline or the shared request budget runs out."""
    limits = httpx2.Limits(max_connections=1)
    async with httpx2.AsyncClient(base_url=url, timeout=60, limits=limits) as client:
        i = 0
        while time.monotonic() < deadline and budget[0] > 0:
            budget[0] -= 1
            path = paths[i % len(paths)]
            i += 1
            start = time.perf_counter()
            try:
                ok = (await client.get(path)).status_code == 200
            except httpx2.HTTPError:
                ok = False
            out.append((path, time.perf_counter() - start, ok))


async def load(url: str, paths: list[str], *, clients: int, duration_s: float, max_requests: int):
    out: list[tuple[str, float, bool]] = []
    budget = [max_requests]
    start = time.perf_counter()
    deadline = time.monotonic() + duration_s
    await asyncio.gather(
        *(
            one_client(
                url, paths[k % 2 :] + paths[: k % 2], deadline=deadline, budget=budget, out=out
            )  # fmt: skip
            for k in range(clients)
        )
    )
    return out, time.perf_counter() - start


def report(results: list[tuple[str, float, bool]], wall_s: float, names: dict[str, str]) -> None:
    print(f"{'page':<12} {'requests':>8} {'errors':>6} {'req/s':>7} "
          f"{'p50 ms':>7} {'p95 ms':>7} {'p99 ms':>7}")  # fmt: skip
    rows = [(names[p], [r for r in results if r[0] == p]) for p in names]
    rows.append(("overall", results))
    for name, rs in rows:
        ms = np.array([r[1] for r in rs]) * 1e3
        errors = sum(not r[2] for r in rs)
        p50, p95, p99 = np.percentile(ms, [50, 95, 99]) if len(ms) else (np.nan,) * 3
        print(f"{name:<12} {len(rs):>8} {errors:>6} {len(rs) / wall_s:>7.1f} "
              f"{p50:>7.1f} {p95:>7.1f} {p99:>7.1f}")  # fmt: skip
    p99 = float(np.percentile([r[1] for r in results], 99)) * 1e3
    verdict = "met" if p99 < TARGET_P99_MS else "NOT met"
    print(f"target p99 < {TARGET_P99_MS:.0f} ms: {verdict} (p99 {p99:.0f} ms)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--clients", type=int, default=50)
    parser.add_argument("--duration", type=float, default=20.0, help="seconds of load")
    parser.add_argument("--max-requests", type=int, default=20_000)
    args = parser.parse_args()
    if args.clients < 1 or args.duration <= 0 or args.max_requests < 1:
        parser.error("clients, duration and max-requests must be positive")
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "VSSS_DATA_DIR": str(Path(tmp) / "data")}
        env.pop("VSSS_DATABASE_URL", None)
        port = free_port()
        url = f"http://127.0.0.1:{port}"
        command = ["serve", "--port", str(port), "--no-viewer", "--workers", "1"]
        with (Path(tmp) / "serve.log").open("wb") as log:
            server = subprocess.Popen(
                [sys.executable, "-m", "cli", *command],
                env=env,
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        try:
            wait_until_up(url, server)
            token = vsss(env, "users", "create", "bench").strip().splitlines()[-1]
            with httpx2.Client(base_url=url, timeout=60) as client:
                agents = ["scripted", "random", "still"]
                league = schedule(client, token, agents=agents, matches_per_pair=2)
                wait_finished(client, league)
                matches = client.get("/api/matches", params={"tournament": league}).json()
                match_id = matches["items"][0]["id"]
                busy = schedule(client, token, agents=agents, matches_per_pair=200, seed=2)
                print(f"league of {matches['total']} matches recorded; tournament {busy} "
                      f"playing in the background; {args.clients} clients for "
                      f"{args.duration:.0f} s (at most {args.max_requests} requests)")  # fmt: skip
                paths = ["/", f"/matches/{match_id}"]
                for path in paths:  # one request at a time: what a page costs the server
                    times = [timed_get(client, path) for _ in range(SERIAL_REQUESTS)]
                    print(f"{path}: {np.median(times) * 1e3:.0f} ms a request, one at a time "
                          f"(median of {SERIAL_REQUESTS})")  # fmt: skip
                results, wall_s = asyncio.run(
                    load(url, paths, clients=args.clients, duration_s=args.duration,
                         max_requests=args.max_requests)
                )  # fmt: skip
                played = client.get(f"/api/tournaments/{busy}").json()["progress"]["finished"]
                client.post(
                    f"/api/tournaments/{busy}/cancel", headers={"Authorization": f"Bearer {token}"}
                )
            print(f"the worker recorded {played} matches of tournament {busy} meanwhile")
            report(results, wall_s, {paths[0]: "leaderboard", paths[1]: "match"})
        finally:
            if server.poll() is None:
                server.send_signal(signal.SIGTERM)
            try:
                server.wait(90)
            except subprocess.TimeoutExpired:
                os.killpg(server.pid, signal.SIGKILL)


if __name__ == "__main__":
    main()
