"""How the web service holds up under load while its worker plays a tournament.

    .venv/bin/python bench/api_load.py [--clients 50] [--duration 20] [--max-requests 200000]
                                       [--web-processes 1] [--revalidate]

Loopback only. Starts `vsss serve` (a subprocess, no viewer, one worker process, and `--web-
processes N` web server processes, passed on to it) on a free port with a temporary data
directory, schedules a small league through the API and waits for it (six 2000-step matches:
scripted, random and still), then schedules a large one that the worker keeps playing in the
background (the database is being written throughout). `--clients` concurrent clients (one
kept-alive connection each, a lean asyncio HTTP/1.1 client: `Connection`) then request, in
turn, the four pages: the leaderboard `/`, a match page `/matches/{id}`, an agent page
`/agents/{id}` (scripted, which plays in the busy tournament) and the busy tournament's page
`/tournaments/{id}`, for `--duration` seconds or `--max-requests` requests, whichever comes
first. By default every request is a plain GET. With `--revalidate` each client behaves as a
browser with a cache: it remembers each page's `ETag` and sends it back in `If-None-Match`; a
`304 Not Modified` counts as a success (a page with no ETag is fetched in full every time, as
in a plain run). Figures printed: each page's latency one request at a time (what it costs the
server; with `--revalidate` also a revalidation's, where the page has an ETag), then under load
requests per second, how many answers were 304, and p50/p95/p99 latency per page and overall,
and whether p99 meets the 200 ms target."""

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


def succeeded(status: int | None) -> bool:
    return status == 200 or status == 304  # a 304 only ever answers an If-None-Match


def timed_get(client: httpx2.Client, path: str, headers: dict[str, str] | None = None) -> float:
    start = time.perf_counter()
    response = client.get(path, headers=headers)
    if not succeeded(response.status_code):
        response.raise_for_status()
        raise SystemExit(f"GET {path}: {response.status_code}")  # (a 1xx or another 3xx)
    return time.perf_counter() - start


def serial_timing(client: httpx2.Client, path: str, *, revalidate: bool) -> None:
    """A page's latency one request at a time (plain GETs; with `revalidate`, also with the
    page's ETag in If-None-Match, where it has one)."""
    times = [timed_get(client, path) for _ in range(SERIAL_REQUESTS)]
    print(f"{path}: {np.median(times) * 1e3:.0f} ms a request, one at a time "
          f"(median of {SERIAL_REQUESTS})")  # fmt: skip
    if not revalidate:
        return
    etag = client.get(path).headers.get("etag")
    if etag is None:
        print(f"{path}: no ETag, nothing to revalidate")
        return
    conditional = {"If-None-Match": etag}
    status = client.get(path, headers=conditional).status_code
    times = [timed_get(client, path, conditional) for _ in range(SERIAL_REQUESTS)]
    print(f"{path}: {np.median(times) * 1e3:.0f} ms a revalidation ({status}), one at a time "
          f"(median of {SERIAL_REQUESTS})")  # fmt: skip


# one request under load: the path, its latency in seconds, and its status (None: no answer)
Result = tuple[str, float, int | None]


class Connection:
    """One kept-alive HTTP/1.1 connection, as lean as a load generator should be (a general
    client library costs about as much CPU per request as the server does, and the two share
    these cores): GET with optional headers, read the status, headers and the body by its
    Content-Length. Enough for this server's answers (no chunked bodies on these pages)."""

    def __init__(self, host: str, port: int) -> None:
        self.host, self.port = host, port
        self.reader: asyncio.StreamReader | None = None
        self.writer: asyncio.StreamWriter | None = None

    async def get(self, path: str, headers: dict[str, str]) -> tuple[int, dict[str, str]]:
        if self.writer is None:
            self.reader, self.writer = await asyncio.open_connection(self.host, self.port)
        lines = [f"GET {path} HTTP/1.1", f"Host: {self.host}:{self.port}"]
        lines += [f"{k}: {v}" for k, v in headers.items()]
        self.writer.write(("\r\n".join(lines) + "\r\n\r\n").encode())
        head = await self.reader.readuntil(b"\r\n\r\n")
        status_line, *fields = head.decode("latin-1").split("\r\n")
        found = {}
        for field in fields:
            if ":" in field:
                name, value = field.split(":", 1)
                found[name.strip().lower()] = value.strip()
        length = int(found.get("content-length", "0"))
        if length:
            await self.reader.readexactly(length)
        if found.get("connection", "").lower() == "close":
            self.close()
        return int(status_line.split()[1]), found

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
        self.reader = self.writer = None


async def one_client(
    url: str,
    paths: list[str],
    *,
    deadline: float,
    budget: list[int],
    out: list[Result],
    revalidate: bool,
) -> None:
    """Request the pages in turn until the deadline or the shared request budget runs out;
    with `revalidate`, send back each page's last ETag in If-None-Match (a browser's cache)."""
    target = httpx2.URL(url)
    connection = Connection(target.host, target.port)
    etags: dict[str, str] = {}
    i = 0
    try:
        while time.monotonic() < deadline and budget[0] > 0:
            budget[0] -= 1
            path = paths[i % len(paths)]
            i += 1
            headers = {"If-None-Match": etags[path]} if path in etags else {}
            start = time.perf_counter()
            try:
                status, answer = await asyncio.wait_for(connection.get(path, headers), 60)
            except (TimeoutError, OSError, asyncio.IncompleteReadError, ValueError):
                status, answer = None, {}
                connection.close()
            out.append((path, time.perf_counter() - start, status))
            if revalidate and status in (200, 304) and "etag" in answer:
                etags[path] = answer["etag"]
    finally:
        connection.close()


async def load(
    url: str,
    paths: list[str],
    *,
    clients: int,
    duration_s: float,
    max_requests: int,
    revalidate: bool,
) -> tuple[list[Result], float]:
    out: list[Result] = []
    budget = [max_requests]
    start = time.perf_counter()
    deadline = time.monotonic() + duration_s
    n = len(paths)
    await asyncio.gather(
        *(
            one_client(
                url,
                paths[k % n :] + paths[: k % n],
                deadline=deadline,
                budget=budget,
                out=out,
                revalidate=revalidate,
            )  # fmt: skip
            for k in range(clients)  # each client starts at another page
        )
    )
    return out, time.perf_counter() - start


def cpu_seconds(server_pid: int) -> dict[str, float]:
    """CPU time used so far (user + system): this process (the clients), the web server
    processes and the tournament worker's (`vsss worker` and its match processes)."""
    import psutil

    used = {"clients": sum(os.times()[:2]), "web": 0.0, "worker": 0.0}
    try:
        root = psutil.Process(server_pid)
        tree = [root, *root.children(recursive=True)]
    except psutil.NoSuchProcess:
        return used
    workers = set()
    for proc in tree:
        with contextlib.suppress(psutil.Error):
            if "worker" in proc.cmdline():
                workers |= {proc.pid} | {c.pid for c in proc.children(recursive=True)}
    for proc in tree:
        with contextlib.suppress(psutil.Error):
            times = proc.cpu_times()
            used["worker" if proc.pid in workers else "web"] += times.user + times.system
    return used


def report(results: list[Result], wall_s: float, names: dict[str, str]) -> None:
    print(f"{'page':<12} {'requests':>8} {'errors':>6} {'304s':>6} {'req/s':>7} "
          f"{'p50 ms':>7} {'p95 ms':>7} {'p99 ms':>7}")  # fmt: skip
    rows = [(names[p], [r for r in results if r[0] == p]) for p in names]
    rows.append(("overall", results))
    for name, rs in rows:
        ms = np.array([r[1] for r in rs]) * 1e3
        errors = sum(not succeeded(r[2]) for r in rs)
        not_modified = sum(r[2] == 304 for r in rs)
        p50, p95, p99 = np.percentile(ms, [50, 95, 99]) if len(ms) else (np.nan,) * 3
        print(f"{name:<12} {len(rs):>8} {errors:>6} {not_modified:>6} {len(rs) / wall_s:>7.1f} "
              f"{p50:>7.1f} {p95:>7.1f} {p99:>7.1f}")  # fmt: skip
    p99 = float(np.percentile([r[1] for r in results], 99)) * 1e3
    verdict = "met" if p99 < TARGET_P99_MS else "NOT met"
    print(f"target p99 < {TARGET_P99_MS:.0f} ms: {verdict} (p99 {p99:.0f} ms)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--clients", type=int, default=50)
    parser.add_argument("--duration", type=float, default=20.0, help="seconds of load")
    parser.add_argument("--max-requests", type=int, default=200_000)
    parser.add_argument(
        "--web-processes", type=int, default=1, help="web server processes (vsss serve's option)"
    )
    parser.add_argument(
        "--revalidate",
        action="store_true",
        help="send each page's last ETag in If-None-Match, as a browser does (304s count)",
    )
    args = parser.parse_args()
    if args.clients < 1 or args.duration <= 0 or args.max_requests < 1 or args.web_processes < 1:
        parser.error("clients, duration, max-requests and web-processes must be positive")
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "VSSS_DATA_DIR": str(Path(tmp) / "data")}
        env.pop("VSSS_DATABASE_URL", None)
        port = free_port()
        url = f"http://127.0.0.1:{port}"
        command = ["serve", "--port", str(port), "--no-viewer", "--workers", "1",
                   "--web-processes", str(args.web_processes)]  # fmt: skip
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
                agent_id = next(
                    a["id"] for a in client.get("/api/agents").json() if a["name"] == agents[0]
                )
                busy = schedule(client, token, agents=agents, matches_per_pair=200, seed=2)
                how = "revalidating (If-None-Match)" if args.revalidate else "plain GETs"
                print(f"league of {matches['total']} matches recorded; tournament {busy} "
                      f"playing in the background; {args.web_processes} web process(es); "
                      f"{args.clients} clients, {how}, for {args.duration:.0f} s "
                      f"(at most {args.max_requests} requests)")  # fmt: skip
                pages = {
                    "/": "ladder",  # the home page
                    "/leaderboard": "leaderboard",
                    f"/matches/{match_id}": "match",
                    f"/agents/{agent_id}": "agent",
                    f"/tournaments/{busy}": "tournament",
                }
                paths = list(pages)
                for path in paths:  # one request at a time: what a page costs the server
                    serial_timing(client, path, revalidate=args.revalidate)
                before = cpu_seconds(server.pid)
                results, wall_s = asyncio.run(
                    load(url, paths, clients=args.clients, duration_s=args.duration,
                         max_requests=args.max_requests, revalidate=args.revalidate)
                )  # fmt: skip
                used = {k: v - before.get(k, 0.0) for k, v in cpu_seconds(server.pid).items()}
                played = client.get(f"/api/tournaments/{busy}").json()["progress"]["finished"]
                client.post(
                    f"/api/tournaments/{busy}/cancel", headers={"Authorization": f"Bearer {token}"}
                )
            print(f"the worker recorded {played} matches of tournament {busy} meanwhile")
            report(results, wall_s, pages)
            print(f"CPU seconds over the {wall_s:.1f} s of load ({os.cpu_count()} cores): "
                  + ", ".join(f"{k} {v:.1f}" for k, v in used.items()))  # fmt: skip
        finally:
            if server.poll() is None:
                server.send_signal(signal.SIGTERM)
            try:
                server.wait(90)
            except subprocess.TimeoutExpired:
                os.killpg(server.pid, signal.SIGKILL)


if __name__ == "__main__":
    main()
