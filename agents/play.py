"""Play one match between two teams so that no team can break it.

Each step, each team's `act` is guarded: an exception, an output that is not (3, 2) finite
real numbers, or a call over the per-step time budget (default 25 ms, one control period)
stops that team's wheels for the step and records an `agent_error` or `timeout` event with the
reason. A team that reaches `max_faults` faults forfeits: the match ends there, with a
`forfeit` event, and the report says so. The match always finishes and says how it ended.

`play_matches` plays several matches in lockstep: each step, every team answers for all the
matches it is in with one `act_batch` call, so a network team runs one forward pass for the
whole batch. A match in a batch is the same match as alone (same seed, same events).

A call that never returns cannot be interrupted inside one process; the league's executors
run matches in worker processes with a wall-clock limit for that case.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from typing import Literal

import numpy as np

from agents.base import Team, TeamObservation, state_in_frame
from arena.batch import MatchBatch
from arena.config import ArenaConfig
from arena.events import AgentError, Event, Forfeit, Timeout
from arena.match import StepResult
from arena.observe import ACTION_SHAPE
from arena.state import ROBOTS_PER_TEAM, TEAMS, Side
from arena.trajectory import Trajectory, TrajectoryBatchRecorder

DEFAULT_STEP_BUDGET_S = 0.025
DEFAULT_MAX_FAULTS = 20

Ending = Literal["full_time", "forfeit"]
StepObserver = Callable[[int, StepResult], None]  # (match index in the batch, its result)


@dataclasses.dataclass(frozen=True, slots=True)
class MatchReport:
    """How a match went: score, how it ended, every event, and each team's faults."""

    seed: int
    cfg: ArenaConfig
    steps: int
    score: tuple[int, int]
    ended: Ending
    forfeited: Side | None
    events: tuple[Event, ...]
    faults: dict[str, int]
    possession_steps: tuple[int, int]
    wall_s: float  # of the whole lockstep batch the match was played in
    trajectory: Trajectory | None = None

    @property
    def winner(self) -> Side | None:
        """The winning side, None for a draw; a forfeit loses whatever the score."""
        return match_winner(self.score, self.forfeited)


def match_winner(score: tuple[int, int], forfeited: str | None) -> Side | None:
    """The winner of a match with this (blue, yellow) score: a forfeit loses whatever the
    score; None for a draw."""
    if forfeited is not None:
        return "yellow" if forfeited == "blue" else "blue"
    blue, yellow = score
    if blue == yellow:
        return None
    return "blue" if blue > yellow else "yellow"


@dataclasses.dataclass(frozen=True, slots=True)
class Fixture:
    """One match of a lockstep batch: indices into the batch's team list, and the seed."""

    blue: int
    yellow: int
    seed: int


def play_match(
    blue: Team,
    yellow: Team,
    *,
    cfg: ArenaConfig | None = None,
    seed: int = 0,
    step_budget_s: float = DEFAULT_STEP_BUDGET_S,
    max_faults: int = DEFAULT_MAX_FAULTS,
    record: bool = False,
    on_step: StepObserver | None = None,
) -> MatchReport:
    """Play a whole match (the mode's length) and return its report."""
    (report,) = play_matches(
        [blue, yellow],
        [Fixture(0, 1, seed)],
        cfg=cfg,
        step_budget_s=step_budget_s,
        max_faults=max_faults,
        record=record,
        on_step=on_step,
    )
    return report


class _Seat:
    """A team's place in one match of the batch."""

    __slots__ = ("match", "side")

    def __init__(self, match: int, side: Side) -> None:
        self.match, self.side = match, side


def play_matches(
    teams: Sequence[Team],
    fixtures: Sequence[Fixture],
    *,
    cfg: ArenaConfig | None = None,
    step_budget_s: float = DEFAULT_STEP_BUDGET_S,
    max_faults: int = DEFAULT_MAX_FAULTS,
    record: bool = False,
    on_step: StepObserver | None = None,
    on_batch_step: Callable[[], None] | None = None,
) -> list[MatchReport]:
    """Play several matches in lockstep: each step, every team acts for all the matches it
    plays in with one `act_batch` call (one forward pass for a network team).

    A team may play in any number of the fixtures, on either side (even both sides of one
    match: stateful teams keep one copy per seat). Matches that end early (a forfeit, an
    rSoccer goal) stop stepping while the others go on. `record` keeps each match's
    trajectory (positions and actions) in its report. `on_step(i, result)` is called after the
    reset and after every step of match i (a live viewer hooks in here; it costs a StepResult
    per match and step, which the loop otherwise reads off the batch's arrays), and
    `on_batch_step()` after every lockstep step (a heartbeat).
    """
    if step_budget_s <= 0 or max_faults < 1:
        raise ValueError("step_budget_s must be positive and max_faults at least 1")
    for f in fixtures:
        if not (0 <= f.blue < len(teams) and 0 <= f.yellow < len(teams)):
            raise ValueError(f"fixture {f} names a team outside the {len(teams)} given")
    cfg = cfg or ArenaConfig()
    if not fixtures:
        return []
    started = time.perf_counter()
    n = len(fixtures)
    matches = MatchBatch(cfg, n)  # the physics stepped for all matches at once
    recorder = TrajectoryBatchRecorder(n, cfg.steps_per_match) if record else None
    events: list[list[Event]] = [[] for _ in fixtures]
    faults = [{"blue": 0, "yellow": 0} for _ in fixtures]
    forfeited: list[Side | None] = [None] * n
    every = np.arange(n)
    matches.reset(every.tolist(), [f.seed for f in fixtures])
    last = matches.last
    for i in range(n):
        events[i].extend(last.events[i])
        if on_step is not None:
            on_step(i, matches.result(i))
    if recorder is not None:
        recorder.record_states(every, last.ball, last.robots, matches.score, matches.swapped)
    seats: list[list[_Seat]] = [[] for _ in teams]
    for i, f in enumerate(fixtures):
        seats[f.blue].append(_Seat(i, "blue"))
        seats[f.yellow].append(_Seat(i, "yellow"))
    for team, team_seats in zip(teams, seats, strict=True):
        if team_seats:
            _guarded_reset(team, team_seats, fixtures, matches, faults)
    live = ~(last.terminated | last.truncated)
    actions = np.zeros((n, 2, *ACTION_SHAPE), dtype=np.float32)
    # the matches with a new fault (a reset's, then each step's acts'): may they go on?
    faulted = {i for i in range(n) if any(faults[i].values())}
    while live.any():
        for team, team_seats in zip(teams, seats, strict=True):
            if team_seats:
                faulted |= _act(team, team_seats, actions, step_budget_s, live, matches, faults)
        for i in sorted(faulted):
            if not live[i] or forfeited[i] is not None:
                continue
            for side in TEAMS:
                if faults[i][side] >= max_faults and forfeited[i] is None:
                    forfeited[i] = side
            if forfeited[i] is not None:
                matches.report_fault(i, Forfeit, forfeited[i], f"{faults[i][forfeited[i]]} faults")
                events[i].extend(matches.pending_events(i))
                live[i] = False
        faulted = set()
        if not live.any():
            break
        stepping = live.copy()
        rows = np.flatnonzero(stepping)
        if recorder is not None:
            recorder.record_actions(rows, actions)
        matches.step(actions[:, 0], actions[:, 1], stepping)
        last = matches.last
        for i in rows.tolist():
            if last.events[i]:
                events[i].extend(last.events[i])
            if on_step is not None:
                on_step(i, matches.result(i))
        if recorder is not None:
            recorder.record_states(rows, last.ball, last.robots, matches.score, matches.swapped)
        if on_batch_step is not None:
            on_batch_step()
        live = stepping & ~(last.terminated | last.truncated)
    wall_s = time.perf_counter() - started
    results = [matches.result(i) for i in range(n)]
    return [
        MatchReport(
            seed=f.seed,
            cfg=cfg,
            steps=results[i].state.step,
            score=results[i].state.score,
            ended="forfeit" if forfeited[i] is not None else "full_time",
            forfeited=forfeited[i],
            events=tuple(events[i]),
            faults=faults[i],
            possession_steps=matches.possession_steps(i),
            wall_s=wall_s,
            trajectory=recorder.finish(i) if recorder is not None else None,
        )
        for i, f in enumerate(fixtures)
    ]


def _guarded_reset(
    team: Team,
    seats: list[_Seat],
    fixtures: Sequence[Fixture],
    matches: MatchBatch,
    faults: list[dict[str, int]],
) -> None:
    # blue plays on the match seed, yellow on seed + 1, so two copies of a random team differ
    seeds = [fixtures[s.match].seed + (0 if s.side == "blue" else 1) for s in seats]
    try:
        team.reset_batch(seeds)
    except Exception as err:  # a team's own code must not end the match
        for s in seats:
            faults[s.match][s.side] += 1
            matches.report_fault(s.match, AgentError, s.side, f"reset raised {_describe(err)}")


def _act(
    team: Team,
    seats: list[_Seat],
    actions: np.ndarray,
    budget_s: float,
    live: np.ndarray,
    matches: MatchBatch,
    faults: list[dict[str, int]],
) -> set[int]:
    """One guarded `act_batch` for all of a team's seats; writes `actions`, reports faults and
    returns the matches that had one."""
    privileged = bool(getattr(team, "privileged", False))
    observations = _observations(matches, seats, privileged)
    raw, fault = _guarded_act_batch(team, observations, budget_s)
    # every seat's actions finite? (one call for the batch; the seats one by one only if not)
    finite = fault is None and np.isfinite(raw.sum())
    faulted: set[int] = set()
    for k, s in enumerate(seats):
        if not live[s.match]:
            continue
        row = 0 if s.side == "blue" else 1
        seat_fault = fault
        if seat_fault is None and not finite and not np.isfinite(raw[k]).all():
            seat_fault = (AgentError, "act returned NaN or infinite values")
        if seat_fault is None:
            actions[s.match, row] = raw[k]
        else:
            actions[s.match, row] = 0.0
            faults[s.match][s.side] += 1
            matches.report_fault(s.match, seat_fault[0], s.side, seat_fault[1])
            faulted.add(s.match)
    return faulted


def _observations(
    matches: MatchBatch, seats: list[_Seat], privileged: bool
) -> list[TeamObservation]:
    """Each seat's observation of its match's last step, read off the batch's arrays (what
    `observe_team` makes of the match's StepResult, without building one per match)."""
    last = matches.last
    out = []
    for s in seats:
        i, side = s.match, s.side
        rows = slice(0, ROBOTS_PER_TEAM) if side == "blue" else slice(ROBOTS_PER_TEAM, None)
        state = state_in_frame(matches.view(i, side), side) if privileged else None
        step = int(matches.step_no[i])
        out.append(TeamObservation(side=side, step=step, obs=last.obs[i, rows], state=state))
    return out


def _guarded_act_batch(
    team: Team, observations: list[TeamObservation], budget_s: float
) -> tuple[np.ndarray, tuple | None]:
    """The team's (n, 3, 2) actions, or the fault (event type, message) for all n seats.

    The budget is per match: a batch of n observations may take n times the step budget.
    """
    n = len(observations)
    started = time.perf_counter()
    try:
        raw = team.act_batch(observations)
    except Exception as err:  # a team's own code must not end the match
        return np.zeros(0), (AgentError, f"act raised {_describe(err)}")
    elapsed_s = time.perf_counter() - started
    if elapsed_s > budget_s * n:
        per_match = elapsed_s / n * 1e3
        message = f"act took {per_match:.1f} ms, over the {budget_s * 1e3:.0f} ms budget"
        return np.zeros(0), (Timeout, message)
    try:
        # float32 is the action contract; the trajectory stores exactly what was stepped
        out = np.asarray(raw, dtype=np.float32)
    except (TypeError, ValueError) as err:
        return np.zeros(0), (AgentError, f"act returned a non-numeric value: {err}")
    if out.shape != (n, *ACTION_SHAPE):
        shape = out.shape[1:] if out.ndim >= 1 and out.shape[0] == n else out.shape
        return np.zeros(0), (AgentError, f"act returned shape {shape}, not (3, 2)")
    return out, None


def _describe(err: BaseException) -> str:
    text = str(err)
    return f"{type(err).__name__}: {text[:200]}" if text else type(err).__name__


def team_summary(report: MatchReport) -> dict[str, dict[str, float]]:
    """Per side: goals, possession share (clock time), passes, interceptions, shots, touches
    and faults, counted from the report's event stream."""
    steps = max(report.steps, 1)
    out: dict[str, dict[str, float]] = {}
    for i, side in enumerate(TEAMS):
        counts = {"pass": 0, "interception": 0, "shot": 0, "touch": 0}
        for event in report.events:
            if event.team == side and event.kind in counts:
                counts[event.kind] += 1
        out[side] = {
            "goals": report.score[i],
            "possession": report.possession_steps[i] / steps,
            "passes": counts["pass"],
            "interceptions": counts["interception"],
            "shots": counts["shot"],
            "touches": counts["touch"],
            "faults": report.faults[side],
        }
    return out
