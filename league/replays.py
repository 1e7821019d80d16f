"""Replays of recorded matches: the stored trajectory as a Rerun recording, and re-simulation
that proves the trajectory is the match that was played.

`verify_match` re-runs a match from what its row stores (seed, arena config) and the actions of
its trajectory file, in a fresh `Match`, and compares the trajectory it produces with the
stored one: first the stored file against its recorded sha256 (tampering or damage), then the
re-simulated file's sha256 against the same checksum (the physics, rules and recorded actions
agree bit for bit). On a mismatch it names the first step where the two differ. A match whose
arena config carries an older dynamics version (`arena.config.DYNAMICS_VERSION`) was played by
physics this arena no longer has: it is not re-simulated, and the result says so (`outdated`)
rather than reporting a mismatch; its stored trajectory still replays.

A trajectory file that is missing, damaged or truncated is a `ReplayError` that says so ("the
trajectory file ... is corrupted"), for the command line and the web route to show as it is.

`ReplayCache` keeps the .rrd files the web service builds on request (anyone may ask for any
match's): one build per replay at a time, a few builds at once in all, and a cap on the
directory with least-recently-used eviction that never removes a file being sent.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import hashlib
import os
import re
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from arena.config import DYNAMICS_VERSION, ArenaConfig
from arena.match import Match as ArenaMatch
from arena.trajectory import Trajectory, TrajectoryError, TrajectoryRecorder
from league.db import Database
from league.models import Match
from league.queries import events_frame


class ReplayError(ValueError):
    """A match that has no replay (unknown, not finished, no trajectory) or a damaged one."""


@dataclasses.dataclass(frozen=True, slots=True)
class StoredMatch:
    match_id: int
    blue: str
    yellow: str
    seed: int
    cfg: ArenaConfig
    trajectory: Trajectory
    sha256: str
    events: list[dict]
    trajectory_file: Path
    # side -> bundle source of a P-HRL team, whose coach a replay can re-run (`coach_track`)
    coach_sources: dict[str, str] = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True, slots=True)
class Verification:
    """What `verify_match` found. `ok`: re-simulated identically. `outdated`: recorded by an
    older arena's dynamics, so not re-simulated (`ok` is False, but it is no mismatch)."""

    ok: bool
    steps: int
    message: str
    outdated: bool = False


def load_stored_match(db: Database, match_id: int, *, data_dir: Path) -> StoredMatch:
    """A finished match's row, events and trajectory (checked against its sha256)."""
    with db.session() as session:
        m = session.get(Match, match_id)
        if m is None:
            raise ReplayError(f"no match with id {match_id}")
        if m.status != "finished" or not m.trajectory_path:
            raise ReplayError(f"match {match_id} has no replay: it is {m.status}")
        events = events_frame(session, match_id)
        blue, yellow = m.blue.label, m.yellow.label
        path, sha256, seed, arena = m.trajectory_path, m.trajectory_sha256, m.seed, m.arena
        coaches = {side: a.source for side, a in (("blue", m.blue), ("yellow", m.yellow))
                   if a.kind == "phrl"}  # fmt: skip
    file = Path(data_dir) / path
    trajectory = _load_trajectory(match_id, file, path, sha256)
    try:
        cfg = ArenaConfig.from_dict(arena)
    except (TypeError, ValueError) as err:
        raise ReplayError(
            f"match {match_id}: its stored arena config does not read: {err}"
        ) from None
    records = [
        {
            **{k: row[k] for k in ("step", "sim_time_s", "kind", "team", "robot", "x", "y")},
            **(row["details"] or {}),
        }  # fmt: skip
        for row in events.to_dict("records")
    ]
    for r in records:  # pandas gives NaN for a missing robot
        if r["robot"] is not None and r["robot"] != r["robot"]:
            r["robot"] = None
    return StoredMatch(match_id, blue, yellow, seed, cfg, trajectory, sha256, records, file,
                       coaches)  # fmt: skip


def coach_track(stored: StoredMatch) -> list[dict | None] | None:
    """What the P-HRL coaches of a stored match decided, re-run from its observations.

    The match is re-simulated from its seed and stored actions; each P-HRL side's team (from
    its bundle, seeded as in play: blue on the match seed, yellow on seed + 1) sees every
    observation, and its coach's decision is kept. Returns one entry per trajectory row (the
    decision made from that row's observation; None for the last), or None when the match has
    no P-HRL side, its bundle no longer loads, or an older arena recorded it.
    """
    from agents.base import observe_team
    from agents.manifest import BundleError
    from agents.registry import make_team

    if not stored.coach_sources or stored.cfg.dynamics_version != DYNAMICS_VERSION:
        return None  # an older arena's game cannot be re-simulated by this one
    try:
        teams = {side: make_team(src) for side, src in stored.coach_sources.items()}
    except (BundleError, ValueError, OSError):
        return None
    for side, team in teams.items():
        team.reset(stored.seed + (0 if side == "blue" else 1))
    match = ArenaMatch(stored.cfg)
    result = match.reset(seed=stored.seed)
    track: list[dict | None] = []
    for step_actions in stored.trajectory.actions:
        row = {}
        for side, team in teams.items():
            team.act(observe_team(result, side, privileged=False))
            decision = team.coach_state
            row[side] = {"subtasks": decision.subtasks, "zones": decision.zone_probs}
        track.append(row)
        result = match.step(step_actions[:3], step_actions[3:])
    track.append(None)
    return track


def _load_trajectory(match_id: int, file: Path, name: str, sha256: str | None) -> Trajectory:
    """The trajectory in `file`, checked against the sha256 recorded with the match; errors
    name the file as stored (relative to the data directory), not where the server keeps it."""
    try:
        data = file.read_bytes()
    except FileNotFoundError:
        raise ReplayError(f"match {match_id}: the trajectory file {name} is missing") from None
    except OSError as err:
        raise ReplayError(f"match {match_id}: cannot read {name}: {err.strerror}") from None
    if sha256 is not None and hashlib.sha256(data).hexdigest() != sha256:
        raise ReplayError(
            f"match {match_id}: the trajectory file {name} is corrupted: it does not match its "
            f"recorded sha256 ({len(data)} bytes)"
        )
    try:
        return Trajectory.from_bytes(data)
    except TrajectoryError as err:
        raise ReplayError(
            f"match {match_id}: the trajectory file {name} is corrupted: {err}"
        ) from None


def resimulate(cfg: ArenaConfig, seed: int, actions: np.ndarray) -> Trajectory:
    """Play `actions` ((T, 6, 2) float32, blue rows then yellow) from `Match.reset(seed)`."""
    match = ArenaMatch(cfg)
    recorder = TrajectoryRecorder(max(len(actions), cfg.steps_per_match))
    result = match.reset(seed=seed)
    recorder.record_state(result.state)
    for step_actions in actions:
        if result.done:
            break
        recorder.record_actions(step_actions[:3], step_actions[3:])
        result = match.step(step_actions[:3], step_actions[3:])
        recorder.record_state(result.state)
    return recorder.finish()


def verify_match(db: Database, match_id: int, *, data_dir: Path) -> Verification:
    """Re-simulate a stored match and compare it with its trajectory (see the module doc)."""
    try:
        stored = load_stored_match(db, match_id, data_dir=data_dir)
    except ReplayError as err:
        return Verification(False, 0, str(err))
    stored_traj = stored.trajectory
    version = stored.cfg.dynamics_version
    if version < DYNAMICS_VERSION:
        checked = "matches its checksum and " if stored.sha256 is not None else ""
        return Verification(
            False,
            0,
            f"match {match_id}: recorded by an older arena (dynamics version {version}; this "
            f"arena is version {DYNAMICS_VERSION}): it cannot be re-simulated. Its stored "
            f"trajectory ({stored_traj.steps} steps) {checked}still replays.",
            outdated=True,
        )
    again = resimulate(stored.cfg, stored.seed, stored_traj.actions)
    if again.sha256 == stored.sha256:
        return Verification(
            True, again.steps, f"match {match_id}: {again.steps} steps re-simulated, identical"
        )
    return Verification(
        False, again.steps, f"match {match_id}: {_first_difference(stored_traj, again)}"
    )


def _first_difference(stored: Trajectory, again: Trajectory) -> str:
    if stored.steps != again.steps:
        return f"re-simulation ran {again.steps} steps, the trajectory has {stored.steps}"
    for name in ("ball", "robots", "score", "swapped"):
        a, b = getattr(stored, name), getattr(again, name)
        rows = np.nonzero((a != b).reshape(len(a), -1).any(axis=1))[0]
        if len(rows):
            return f"re-simulation differs from the trajectory at step {int(rows[0])} ({name})"
    return "re-simulation differs from the trajectory (same arrays, different file)"


# --- the .rrd files the web service builds on request ------------------------------------------

REPLAY_DIR = "replays"  # under the data directory
MAX_BUILDS = 2  # replays built at once, whichever matches: each costs seconds of CPU
BUILD_WAIT_S = 30.0  # how long a request waits for a build slot or another's build
STALE_TMP_S = 3600.0  # a temporary file this old was left by a build that died
_RRD_NAME = re.compile(r"m\d+\.rrd")


class ReplayBusy(RuntimeError):
    """No build slot came free in time (the web service answers 503, to be tried again)."""


@dataclasses.dataclass(eq=False)
class ReplayLease:
    """A cached replay file, kept from eviction until `release` (which may be called twice)."""

    path: Path
    cache: ReplayCache
    released: bool = False

    def release(self) -> None:
        self.cache.release(self)


class ReplayCache:
    """The .rrd files built from stored trajectories on request, in `<data dir>/replays/`.

    Anyone may ask for any finished match's replay, and a long match costs seconds of CPU to
    write, so: concurrent requests for one replay wait for a single build; at most
    `max_builds` builds run at once (a request that cannot get a slot within `wait_s` gets
    `ReplayBusy`); and past `cap_bytes` the files are evicted, least recently used first
    (the last use is each file's atime, set on every lease, so the order survives restarts),
    never one leased out to a request that is sending it. Files are written to a temporary
    name beside the target and renamed (`arena.replay.write_rrd`), so another process
    building the same replay wastes work but never exposes half a file. One per app: its
    locks are per process.
    """

    def __init__(self, *, max_builds: int = MAX_BUILDS, wait_s: float = BUILD_WAIT_S) -> None:
        self.wait_s = wait_s
        self.builds = 0  # replays written by this cache (a figure for tests and logs)
        self._lock = threading.Lock()
        self._slots = threading.BoundedSemaphore(max_builds)
        self._file_locks: dict[Path, list] = {}  # path -> [lock, requests using it]
        self._leases: collections.Counter[Path] = collections.Counter()

    def lease(self, db: Database, match_id: int, *, data_dir: Path, cap_bytes: int) -> ReplayLease:
        """The match's .rrd, built if it is not cached or older than its trajectory, leased
        to the caller (call `release` once it is sent). `ReplayError` for a match with no
        replay, `ReplayBusy` when the builds in flight leave no room in time."""
        target = Path(data_dir) / REPLAY_DIR / f"m{match_id}.rrd"
        built = False
        with self._file_lock(target):
            lease = self._take(target)  # leased first: from here on, not evicted
            try:
                if not _up_to_date(db, match_id, data_dir=Path(data_dir), target=target):
                    stored = load_stored_match(db, match_id, data_dir=Path(data_dir))
                    self._build(stored, target)
                    built = True
                _touch(target)
            except BaseException:
                lease.release()
                raise
        if built:
            self.evict(target.parent, cap_bytes=cap_bytes)
        return lease

    def leased(self) -> dict[Path, int]:
        """The files leased out now, and to how many requests."""
        with self._lock:
            return dict(self._leases)

    def release(self, lease: ReplayLease) -> None:
        with self._lock:
            if lease.released:
                return
            lease.released = True
            self._leases[lease.path] -= 1
            if self._leases[lease.path] <= 0:
                del self._leases[lease.path]

    def evict(self, directory: Path, *, cap_bytes: int) -> list[Path]:
        """Remove replay files, least recently used first, until the rest fit in
        `cap_bytes` (files leased out stay, even past it); and temporary files left by
        builds that died. The files removed."""
        removed: list[Path] = []
        entries: list[tuple[int, str, Path, int]] = []
        now = time.time()
        try:
            children = list(Path(directory).iterdir())
        except FileNotFoundError:
            return removed
        for path in children:
            try:
                st = path.stat()
            except FileNotFoundError:
                continue  # another request removed or renamed it
            if path.name.endswith(".tmp") and now - st.st_mtime > STALE_TMP_S:
                path.unlink(missing_ok=True)
            elif _RRD_NAME.fullmatch(path.name):
                entries.append((st.st_atime_ns, path.name, path, st.st_size))
        total = sum(size for *_, size in entries)
        with self._lock:  # a lease is taken under this lock: none can start mid-decision
            for _, _, path, size in sorted(entries):
                if total <= cap_bytes:
                    break
                if self._leases[path] > 0:
                    continue
                path.unlink(missing_ok=True)
                removed.append(path)
                total -= size
        return removed

    def _take(self, path: Path) -> ReplayLease:
        with self._lock:
            self._leases[path] += 1
        return ReplayLease(path, self)

    def _build(self, stored: StoredMatch, target: Path) -> None:
        from arena.replay import write_rrd

        if not self._slots.acquire(timeout=self.wait_s):
            raise ReplayBusy(
                "the server is building other replays right now: try again in a few seconds"
            )
        try:
            write_rrd(
                target,
                stored.trajectory,
                stored.events,
                stored.cfg,
                recording_id=f"match-{stored.match_id}",
                coach=coach_track(stored),
            )  # fmt: skip (written to a temporary file beside target, then renamed)
            with self._lock:
                self.builds += 1
        finally:
            self._slots.release()

    @contextlib.contextmanager
    def _file_lock(self, path: Path) -> Iterator[None]:
        """One build at a time per file: later requests wait for the first one's file."""
        with self._lock:
            entry = self._file_locks.setdefault(path, [threading.Lock(), 0])
            entry[1] += 1
        try:
            if not entry[0].acquire(timeout=self.wait_s):
                raise ReplayBusy(
                    "this replay is still being built for another request: try again in a "
                    "few seconds"
                )
            try:
                yield
            finally:
                entry[0].release()
        finally:
            with self._lock:
                entry[1] -= 1
                if entry[1] == 0:
                    del self._file_locks[path]


def _up_to_date(db: Database, match_id: int, *, data_dir: Path, target: Path) -> bool:
    """Whether `target` holds the finished match's replay, at least as new as its
    trajectory (a cache hit costs one row and two stats, not reading the trajectory)."""
    with db.session() as session:
        m = session.get(Match, match_id)
        if m is None or m.status != "finished" or not m.trajectory_path:
            return False  # load_stored_match says why
        trajectory = data_dir / m.trajectory_path
    try:
        return target.stat().st_mtime >= trajectory.stat().st_mtime
    except OSError:
        return False


def _touch(path: Path) -> None:
    """Mark the file used now (its atime; its mtime stays the time it was built)."""
    st = path.stat()
    os.utime(path, ns=(time.time_ns(), st.st_mtime_ns))
