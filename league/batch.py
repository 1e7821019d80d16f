"""Play a batch of match jobs: the work function an executor's workers run by default.

`play_batch` runs in an executor's worker process (or a Ray task), not in the daemon that runs
tournaments. It builds each agent's team once per process, but checks a bundle's files against
the sha256 the league stored before every batch, so a bundle deleted, moved or changed on disk
is refused by every worker alike (the result of a match never depends on which worker played
it), plays the batch's matches in lockstep, and packs each match's events, KPI rows and
trajectory into an outcome. It never raises: a match that cannot be played becomes a failed
outcome with the reason, and the others still play.
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
import traceback
from collections import defaultdict
from typing import Any

from agents.base import Team
from agents.play import Fixture, MatchReport, play_matches
from analytics.kpis import events_frame, match_kpis
from arena.config import ArenaConfig
from league.executors.common import STALLED_EXIT_CODE
from league.jobs import AgentSpec, MatchJob, MatchOutcome, failed_outcome

log = logging.getLogger(__name__)

_TEAMS: dict[tuple[str, str | None], Team] = {}  # per process: built once, reused
STALL_SLACK_S = 30.0  # team resets and the first forward pass, before the first step


class Watchdog:
    """Ends the worker process when a batch makes no step for `limit_s` seconds.

    A team's `act` that never returns cannot be interrupted from inside the process; this
    turns it into a worker exit the executor sees at once (and records as failed matches),
    instead of waiting for the whole batch's wall-clock limit.
    """

    def __init__(self, limit_s: float) -> None:
        self.limit_s = limit_s
        self._last = time.monotonic()
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="vsss-watchdog", daemon=True)

    def __enter__(self) -> Watchdog:
        self._thread.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self._done.set()

    def beat(self, *_: object) -> None:
        self._last = time.monotonic()

    def _watch(self) -> None:
        while not self._done.wait(min(1.0, self.limit_s / 4)):
            stalled = time.monotonic() - self._last
            if stalled > self.limit_s:
                log.error("no match step for %.0f s: a team stopped responding", stalled)
                os._exit(STALLED_EXIT_CODE)


class AgentLoadError(RuntimeError):
    """An agent's team cannot be built (missing or changed bundle, bad built-in)."""


def build_agent(spec: AgentSpec) -> Team:
    """The team of `spec`, cached per process; a bundle's files are checked on every call."""
    if spec.sha256 is not None:
        _check_bundle(spec)
    key = (spec.source, spec.sha256)
    team = _TEAMS.get(key)
    if team is None:
        team = _build(spec)
        _TEAMS[key] = team
    return team


def _check_bundle(spec: AgentSpec) -> None:
    """The bundle at `spec.source` still holds the registered content (it is read and hashed
    once per batch: 0.3 ms for the shipped MLP bundles)."""
    from agents.bundle import content_hash, read_bundle_files

    try:
        sha256 = content_hash(read_bundle_files(spec.source))
    except (OSError, ValueError) as err:  # ArchiveError is a ValueError
        raise AgentLoadError(f"agent {spec.name!r}: cannot load {spec.source}: {err}") from None
    if sha256 != spec.sha256:
        raise AgentLoadError(_changed(spec, sha256))


def _changed(spec: AgentSpec, sha256: str) -> str:
    return (
        f"agent {spec.name!r}: the bundle at {spec.source} changed since it was registered "
        f"(sha256 {sha256[:12]}, registered {spec.sha256[:12]})"
    )


def _build(spec: AgentSpec) -> Team:
    from agents.registry import BUILTINS, make_builtin

    if spec.sha256 is None:
        if spec.source not in BUILTINS:
            raise AgentLoadError(f"agent {spec.name!r}: unknown built-in team {spec.source!r}")
        return make_builtin(spec.source)
    from agents.bundle import build_team, load_bundle

    try:
        bundle = load_bundle(spec.source)
    except (OSError, ValueError) as err:  # BundleError is a ValueError
        raise AgentLoadError(f"agent {spec.name!r}: cannot load {spec.source}: {err}") from None
    if bundle.sha256 != spec.sha256:
        raise AgentLoadError(_changed(spec, bundle.sha256))
    try:
        return build_team(bundle)
    except ValueError as err:
        raise AgentLoadError(f"agent {spec.name!r}: {err}") from None


def play_batch(jobs: list[MatchJob]) -> list[MatchOutcome]:
    """Play `jobs` (lockstep where they share settings) and return one outcome per job."""
    outcomes: dict[int, MatchOutcome] = {}
    groups: dict[str, list[MatchJob]] = defaultdict(list)
    for job in jobs:
        key = json.dumps([job.arena, job.step_budget_s, job.max_faults], sort_keys=True)
        groups[key].append(job)
    for group in groups.values():
        for outcome in _play_group(group):
            outcomes[outcome.match_id] = outcome
    return [outcomes[job.match_id] for job in jobs]


def _play_group(jobs: list[MatchJob]) -> list[MatchOutcome]:
    teams: list[Team] = []
    index: dict[int, int] = {}  # agent id -> position in `teams`
    playable: list[MatchJob] = []
    failed: list[MatchOutcome] = []
    for job in jobs:
        try:
            for spec in (job.blue, job.yellow):
                if spec.agent_id not in index:
                    team = build_agent(spec)
                    index[spec.agent_id] = len(teams)
                    teams.append(team)
        except AgentLoadError as err:
            failed.append(failed_outcome(job, str(err)))
            continue
        except Exception as err:  # a broken built-in or handler: that match fails, others play
            failed.append(failed_outcome(job, f"cannot build a team: {_describe(err)}"))
            continue
        playable.append(job)
    if not playable:
        return failed
    try:
        cfg = ArenaConfig.from_dict(playable[0].arena)
    except (TypeError, ValueError) as err:
        return failed + [failed_outcome(j, f"bad arena config: {err}") for j in playable]
    fixtures = [Fixture(index[j.blue.agent_id], index[j.yellow.agent_id], j.seed) for j in playable]
    wall0, cpu0 = time.perf_counter(), time.process_time()
    budget_s = playable[0].step_budget_s
    # a lockstep step lets every team spend its budget on every match: allow 4 times that
    stall_s = STALL_SLACK_S + 4 * budget_s * 2 * len(playable)
    try:
        with Watchdog(stall_s) as watchdog:
            reports = play_matches(
                teams,
                fixtures,
                cfg=cfg,
                step_budget_s=budget_s,
                max_faults=playable[0].max_faults,
                record=True,
                on_batch_step=watchdog.beat,
            )
        wall_s = (time.perf_counter() - wall0) / len(playable)
        cpu_s = (time.process_time() - cpu0) / len(playable)
        return failed + [
            _outcome(j, r, cfg, wall_s=wall_s, cpu_s=cpu_s)
            for j, r in zip(playable, reports, strict=True)
        ]
    except Exception as err:  # an internal error: recorded with its reason, the league goes on
        log.exception("batch of %d matches failed", len(playable))
        where = traceback.extract_tb(err.__traceback__)[-1]
        reason = f"internal error: {_describe(err)} at {where.filename}:{where.lineno}"
        return failed + [failed_outcome(j, reason) for j in playable]


def _outcome(
    job: MatchJob, report: MatchReport, cfg: ArenaConfig, *, wall_s: float, cpu_s: float
) -> MatchOutcome:
    assert report.trajectory is not None
    frame = events_frame(report.events)
    team_rows, robot_rows = match_kpis(frame, report.trajectory, cfg)
    return MatchOutcome(
        match_id=job.match_id,
        ended=report.ended,
        score=report.score,
        forfeited=report.forfeited,
        steps=report.steps,
        faults=dict(report.faults),
        events=[_plain(e.to_dict()) for e in report.events],
        team_kpis=[_plain(r) for r in team_rows.to_dict("records")],
        robot_kpis=[_plain(r) for r in robot_rows.to_dict("records")],
        trajectory=report.trajectory.to_bytes(),
        wall_s=wall_s,
        cpu_s=cpu_s,
    )


def _plain(record: dict[str, Any]) -> dict[str, Any]:
    """numpy scalars and arrays to builtins, so outcomes pickle small and store as JSON."""
    out = {}
    for k, v in record.items():
        if hasattr(v, "tolist"):
            v = v.tolist()
        elif isinstance(v, list):
            v = [x.item() if hasattr(x, "item") else x for x in v]
        out[k] = v
    return out


def _describe(err: BaseException) -> str:
    text = str(err)
    return f"{type(err).__name__}: {text[:300]}" if text else type(err).__name__
