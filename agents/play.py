"""Play one match between two teams so that no team can break it.

Each step, each team's `act` is guarded: an exception, an output that is not (3, 2) finite
real numbers, or a call over the per-step time budget (default 25 ms, one control period)
stops that team's wheels for the step and records an `agent_error` or `timeout` event with the
reason. A team that reaches `max_faults` faults forfeits: the match ends there, with a
`forfeit` event, and the report says so. The match always finishes and says how it ended.

A call that never returns cannot be interrupted inside one process; the league's executors
run matches in worker processes with a wall-clock limit for that case.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Literal

import numpy as np

from agents.base import Team, observe_team
from arena.config import ArenaConfig
from arena.events import AgentError, Event, Forfeit, Timeout
from arena.match import Match, StepResult
from arena.observe import ACTION_SHAPE
from arena.state import TEAMS
from arena.state import Team as Side

DEFAULT_STEP_BUDGET_S = 0.025
DEFAULT_MAX_FAULTS = 20

Ending = Literal["full_time", "forfeit"]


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
    wall_s: float

    @property
    def winner(self) -> Side | None:
        """The winning side, None for a draw; a forfeit loses whatever the score."""
        if self.forfeited is not None:
            return "yellow" if self.forfeited == "blue" else "blue"
        blue, yellow = self.score
        if blue == yellow:
            return None
        return "blue" if blue > yellow else "yellow"


def play_match(
    blue: Team,
    yellow: Team,
    *,
    cfg: ArenaConfig | None = None,
    seed: int = 0,
    step_budget_s: float = DEFAULT_STEP_BUDGET_S,
    max_faults: int = DEFAULT_MAX_FAULTS,
) -> MatchReport:
    """Play a whole match (the mode's length) and return its report."""
    if step_budget_s <= 0 or max_faults < 1:
        raise ValueError("step_budget_s must be positive and max_faults at least 1")
    cfg = cfg or ArenaConfig()
    match = Match(cfg)
    teams = {"blue": blue, "yellow": yellow}
    faults = {"blue": 0, "yellow": 0}
    events: list[Event] = []
    started = time.perf_counter()
    result = match.reset(seed=seed)
    events.extend(result.events)
    for i, side in enumerate(TEAMS):
        try:
            teams[side].reset(seed + i)
        except Exception as err:  # a team's own code must not end the match
            faults[side] += 1
            match.report_fault(AgentError, side, f"reset raised {_describe(err)}")
    forfeited: Side | None = None
    while not result.done:
        actions = {}
        for side in TEAMS:
            actions[side], fault = _guarded_act(teams[side], result, side, step_budget_s)
            if fault is not None:
                faults[side] += 1
                match.report_fault(*fault)
        for side in TEAMS:
            if faults[side] >= max_faults and forfeited is None:
                forfeited = side
        if forfeited is not None:
            match.report_fault(Forfeit, forfeited, f"{faults[forfeited]} faults")
            events.extend(match.pending_events())
            break
        result = match.step(actions["blue"], actions["yellow"])
        events.extend(result.events)
    return MatchReport(
        seed=seed,
        cfg=cfg,
        steps=result.state.step,
        score=result.state.score,
        ended="forfeit" if forfeited is not None else "full_time",
        forfeited=forfeited,
        events=tuple(events),
        faults=faults,
        possession_steps=match.possession_steps,
        wall_s=time.perf_counter() - started,
    )


def _guarded_act(
    team: Team, result: StepResult, side: Side, budget_s: float
) -> tuple[np.ndarray, tuple | None]:
    """The team's actions, or zeros and the fault to report (event type, side, message)."""
    stopped = np.zeros(ACTION_SHAPE)
    observation = observe_team(result, side, privileged=bool(getattr(team, "privileged", False)))
    started = time.perf_counter()
    try:
        raw = team.act(observation)
    except Exception as err:  # a team's own code must not end the match
        return stopped, (AgentError, side, f"act raised {_describe(err)}")
    elapsed_s = time.perf_counter() - started
    if elapsed_s > budget_s:
        message = f"act took {elapsed_s * 1e3:.1f} ms, over the {budget_s * 1e3:.0f} ms budget"
        return stopped, (Timeout, side, message)
    try:
        actions = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError) as err:
        return stopped, (AgentError, side, f"act returned a non-numeric value: {err}")
    if actions.shape != ACTION_SHAPE:
        return stopped, (AgentError, side, f"act returned shape {actions.shape}, not (3, 2)")
    if not np.isfinite(actions).all():
        return stopped, (AgentError, side, "act returned NaN or infinite values")
    return actions, None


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
