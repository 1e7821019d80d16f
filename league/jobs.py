"""What the coordinator hands to a worker, and what comes back.

Jobs and outcomes are plain frozen records of builtins, numpy-free, so they cross process and
machine boundaries (multiprocessing, Ray) unchanged. Outcomes carry everything the coordinator
writes in one transaction: the result, the events, the KPI rows and the trajectory file's bytes.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Literal

MatchEnding = Literal["full_time", "forfeit", "failed"]


@dataclasses.dataclass(frozen=True, slots=True)
class AgentSpec:
    """How a worker builds an agent's team: a built-in name, or a bundle path whose content
    must hash to `sha256` (so a bundle changed on disk is refused, not silently played)."""

    agent_id: int
    name: str
    source: str
    sha256: str | None = None


@dataclasses.dataclass(frozen=True, slots=True)
class MatchJob:
    match_id: int
    blue: AgentSpec
    yellow: AgentSpec
    seed: int
    arena: dict[str, Any]  # ArenaConfig.to_dict()
    step_budget_s: float = 0.025
    max_faults: int = 20


@dataclasses.dataclass(frozen=True, slots=True)
class MatchOutcome:
    """A played (or failed) match. For a failed match only `error` and the timings matter."""

    match_id: int
    ended: MatchEnding
    error: str | None = None
    score: tuple[int, int] = (0, 0)
    forfeited: str | None = None
    steps: int = 0
    faults: dict[str, int] = dataclasses.field(default_factory=dict)
    events: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    team_kpis: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    robot_kpis: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    trajectory: bytes | None = None
    wall_s: float = 0.0
    cpu_s: float = 0.0

    @property
    def failed(self) -> bool:
        return self.ended == "failed"

    @property
    def winner(self) -> str | None:
        """'blue', 'yellow' or None (a draw or a failed match); a forfeit loses."""
        from agents.play import match_winner  # the one rule; agents is heavy, import on use

        return None if self.failed else match_winner(self.score, self.forfeited)


def failed_outcome(job: MatchJob, error: str, *, wall_s: float = 0.0) -> MatchOutcome:
    return MatchOutcome(match_id=job.match_id, ended="failed", error=error, wall_s=wall_s)
