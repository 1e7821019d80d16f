"""A tournament on a real Ray cluster that loses its worker node mid-run.

The cluster runs on this machine as separate processes started with the venv's `ray` command:
a head node with no CPUs (so every task runs on a worker node) and a worker node with two, each
with a temporary folder, ports and an authentication token of its own, so the test never meets
another Ray instance on the machine. The runner joins it as a driver. Once some matches are
recorded and others are in flight, every process of the worker node is killed with SIGKILL;
a new worker node joins, and the tournament must finish with every planned match recorded
exactly once, as a clean local run plays them. Twice: with `vsss tournament run --executor
ray` and the new node at once, then with a runner whose batches have a short time limit and a
node that comes back only after that limit (the batches wait for it: none fails).

Ray's own `ray stop --force` would also end every other Ray instance of this user on the
machine; teardown instead kills exactly the sessions this test started, and checks that none
of their processes is left.
"""

from __future__ import annotations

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

from league.db import Database, open_database
from league.executors import LocalExecutor
from league.models import Event, Match, Tournament
from league.registration import resolve_participants
from league.runner import TournamentRunner
from league.schedule import TournamentConfig
from league.store import count_matches, create_tournament

pytestmark = pytest.mark.slow

RAY = Path(sys.executable).with_name("ray")
SETTINGS = {"format": "round-robin", "matches_per_pair": 4, "match_steps": 300}
SETTINGS["step_budget_s"] = 1.0  # no load-induced timeouts: matches must equal a clean run
PLANNED = 12
START_S = 120.0  # a node's processes up and registered, on a slow machine


def free_port() -> int:
    return free_ports(1)[0]


def free_ports(count: int, *, besides: tuple[int, ...] = ()) -> list[int]:
    """`count` distinct free ports, none of them in `besides`: the sockets are held open
    together while the ports are read (ports asked for one after another can repeat, and Ray
    refuses to start when two of its components are given the same one)."""
    sockets = []
    try:
        ports: list[int] = []
        while len(ports) < count:
            s = socket.socket()
            sockets.append(s)
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
            if port not in besides and port not in ports:
                ports.append(port)
        return ports
    finally:
        for s in sockets:
            s.close()


def session_pids(sid: int) -> list[int]:
    """Every live process of session `sid` (a node's `ray start` and all it started: Ray
    puts its workers in process groups of their own, but they stay in the session). Zombies,
    dead and waiting for their new parent to reap them, are not counted."""
    pids = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            if os.getsid(int(entry)) != sid:
                continue
            state = Path(f"/proc/{entry}/stat").read_text().rpartition(")")[2].split()[0]
        except (OSError, IndexError):  # gone meanwhile
            continue
        if state != "Z":
            pids.append(int(entry))
    return pids


class LocalCluster:
    """Ray nodes as `ray start --block` processes, each the leader of its own session."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.port = free_port()
        self.address = f"127.0.0.1:{self.port}"
        # a token of our own: the default one in ~/.ray is rewritten by every new head
        self.env = {
            **os.environ,
            "RAY_AUTH_MODE": "token",
            "RAY_AUTH_TOKEN": secrets.token_hex(16),
            "RAY_USAGE_STATS_ENABLED": "0",
            # notice a dead node within seconds, not Ray's default half minute
            "RAY_health_check_period_ms": "1000",
            "RAY_health_check_timeout_ms": "1000",
            "RAY_health_check_failure_threshold": "3",
        }
        self.nodes: dict[str, subprocess.Popen] = {}

    def start(self, name: str, *, head: bool = False, cpus: int = 2) -> subprocess.Popen:
        # every port a node listens on given, distinct (left to Ray, its own picks can meet
        # these: "trying to use a port number ... that is used by other components")
        picked = free_ports(8, besides=(self.port,))
        ports = [
            f"--dashboard-agent-listen-port={picked[0]}",
            f"--dashboard-agent-grpc-port={picked[1]}",
            f"--runtime-env-agent-port={picked[2]}",
            f"--metrics-export-port={picked[3]}",
            f"--node-manager-port={picked[6]}",
            f"--object-manager-port={picked[7]}",
        ]
        if head:
            role = ["--head", f"--port={self.port}", "--include-dashboard=false"]
            role += [f"--dashboard-port={picked[4]}", f"--ray-client-server-port={picked[5]}"]
        else:
            role = [f"--address={self.address}"]
        log = self.root / f"{name}.log"
        with log.open("wb") as out:
            node = subprocess.Popen(
                [str(RAY), "start", "--block", *role, f"--num-cpus={cpus}", *ports]
                + [f"--temp-dir={self.root / name}", "--object-store-memory=200000000"]
                + ["--disable-usage-stats"],
                env=self.env,
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        self.nodes[name] = node
        deadline = time.monotonic() + START_S
        while "Ray runtime started" not in log.read_text(errors="replace"):
            assert node.poll() is None, f"ray node {name} exited: {log.read_text()[-3000:]}"
            assert time.monotonic() < deadline, f"ray node {name} did not start"
            time.sleep(0.5)
        return node

    def kill(self, name: str) -> int:
        """SIGKILL every process of a node at once; returns how many there were."""
        node = self.nodes[name]
        pids = session_pids(node.pid)
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                continue
        node.wait(timeout=30)
        return len(pids)

    def stop(self) -> list[int]:
        """Kill every node; returns the processes still alive after that (none expected)."""
        for name in self.nodes:
            self.kill(name)
        time.sleep(1.0)
        return [pid for node in self.nodes.values() for pid in session_pids(node.pid)]


@pytest.fixture
def cluster():
    pytest.importorskip("ray")
    # a short root: Ray's socket paths (root/node/session_.../sockets/...) must fit 107 bytes
    root = Path(tempfile.mkdtemp(prefix="vsss-ray-"))
    cluster = LocalCluster(root)
    try:
        yield cluster
    finally:
        left = cluster.stop()
        shutil.rmtree(root, ignore_errors=True)
    assert left == [], f"ray processes left running: {left}"


def create(db: Database) -> int:
    with db.session() as session:
        agents = resolve_participants(session, ["random", "still", "scripted"])
        config = TournamentConfig(agents=tuple(a.id for a in agents), **SETTINGS)
        return create_tournament(session, config).id


def played(db: Database, tid: int) -> dict[int, tuple]:
    """ordinal -> (status, score, trajectory sha256, events as (seq, kind, step))."""
    with db.session() as session:
        out = {}
        for m in session.scalars(select(Match).where(Match.tournament_id == tid)):
            events = session.execute(
                select(Event.seq, Event.kind, Event.step)
                .where(Event.match_id == m.id)
                .order_by(Event.seq)
            ).all()
            out[m.ordinal] = (
                m.status,
                (m.score_blue, m.score_yellow),
                m.trajectory_sha256,
                tuple(tuple(e) for e in events),
            )
        return out


# a runner as `vsss tournament run --executor ray` builds it, with a short batch time limit
SHORT_LIMIT_DRIVER = """
import sys
from pathlib import Path
from league.db import open_database
from league.executors import make_executor
from league.runner import TournamentRunner
url, data_dir, address, tid, limit_s = sys.argv[1:]
db = open_database(url)
with make_executor("ray", address=address, time_limit=lambda jobs: float(limit_s)) as ex:
    TournamentRunner(db, ex, data_dir=Path(data_dir), batch_size=1).run(int(tid))
"""
SHORT_LIMIT_S = 12.0  # x2 for the batches queued behind the two CPUs: 24 s


def test_a_worker_node_killed_mid_tournament_loses_no_match(cluster, tmp_path):
    cluster.start("head", head=True, cpus=0)
    cluster.start("node-1")
    phases = [
        ("vsss tournament run", ["-m", "cli", "tournament", "run"], 0.0),
        ("a short time limit", ["-c", SHORT_LIMIT_DRIVER], 2 * SHORT_LIMIT_S + 15),
    ]
    figures = []
    for n, (name, command, outage_s) in enumerate(phases):
        folder = tmp_path / f"phase-{n}"
        nodes = {"killed": f"node-{n + 1}", "replacement": f"node-{n + 2}"}
        figures.append(f"{name}: " + _play_and_kill(cluster, folder, command, outage_s, **nodes))
    print("".join(f"\nray node killed, {line}" for line in figures))


def _play_and_kill(
    cluster: LocalCluster,
    folder: Path,
    command: list[str],
    outage_s: float,
    *,
    killed: str,
    replacement: str,
) -> str:
    folder.mkdir()
    url = f"sqlite:///{folder / 'league.db'}"
    db = open_database(url)
    tid = create(db)
    env = {**cluster.env, "VSSS_DATA_DIR": str(folder), "VSSS_DATABASE_URL": url}
    if command[0] == "-c":
        args = [url, str(folder), cluster.address, str(tid), str(SHORT_LIMIT_S)]
    else:
        args = [str(tid), "--executor", "ray", "--address", cluster.address, "--batch-size", "1"]
    log = folder / "runner.log"
    with log.open("wb") as out:
        runner = subprocess.Popen(
            [sys.executable, *command, *args],
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    try:
        deadline = time.monotonic() + 300
        while True:  # until some matches are recorded and others are in flight
            assert runner.poll() is None, log.read_text()[-3000:]
            assert time.monotonic() < deadline, "no progress on the cluster"
            with db.session() as session:
                counts = count_matches(session, tid)
            if counts["finished"] >= 3 and counts["running"] >= 1:
                break
            time.sleep(0.05)
        processes = cluster.kill(killed)
        with db.session() as session:
            at_kill = count_matches(session, tid)
        assert at_kill["finished"] < PLANNED  # mid-run
        time.sleep(outage_s)
        cluster.start(replacement)
        assert runner.wait(timeout=600) == 0, log.read_text()[-3000:]
    finally:
        if runner.poll() is None:
            os.killpg(runner.pid, signal.SIGKILL)
            runner.wait()

    with db.session() as session:
        t = session.get(Tournament, tid)
        assert (t.status, t.planned, t.finished, t.failed) == ("finished", PLANNED, PLANNED, 0)
        counts = count_matches(session, tid)
    assert counts == {"pending": 0, "running": 0, "finished": PLANNED, "failed": 0}
    recorded = played(db, tid)
    assert sorted(recorded) == list(range(PLANNED))  # ordinals unique, none missing
    for _, _, _, events in recorded.values():
        assert [e[0] for e in events] == list(range(len(events)))  # no event twice

    clean = open_database(f"sqlite:///{folder / 'clean.db'}")
    clean_tid = create(clean)
    with LocalExecutor(1) as executor:
        TournamentRunner(clean, executor, data_dir=folder / "clean").run(clean_tid)
    reference = played(clean, clean_tid)
    clean.dispose()
    lost = sum(recorded[o] != reference[o] for o in reference)
    db.dispose()
    assert lost == 0
    return (
        f"{processes} processes of the worker node killed with {at_kill['finished']} of "
        f"{PLANNED} matches recorded and {at_kill['running']} in flight, a new node after "
        f"{outage_s:.0f} s; {PLANNED} recorded, {lost} lost or different from a clean run, "
        "0 duplicates, 0 failed"
    )
