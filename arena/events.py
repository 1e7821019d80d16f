"""Typed match events and the detector that turns physics into them.

Every event carries the step index, the sim time, the team and robot where they apply, and the
ball's world position at that step. KPIs (possession by the clock-time method, passes,
interceptions, shots, goals) are all computed from this stream, so the definitions here are the
platform's definitions:

- `touch`: a robot's body starts touching the ball (a contact begins in one of the substeps).
- `possession`: the robot in control of the ball changes. A robot controls the ball when its
  centre is within `possession_radius_m` (0.1 m, the paper's f_bp epsilon) of the ball's centre.
  The robot in control keeps control while it stays within the radius, even if another robot is
  nearer (so a contested ball does not flicker between robots); when it leaves the radius, the
  nearest robot within the radius takes over, and if there is none the last controller is kept.
- `pass`: control moves from one robot to a teammate; `interception`: to an opponent.
- `shot`: after a touch, the ball first heads for the opponent's goal mouth fast enough to roll
  over the goal line (v^2 / 2a exceeds the distance); at most one shot per touch.
- `goal`, `kickoff`, `free_ball`, `penalty`, `goal_kick`, `half_time`: rules (arena/match.py).
- `invalid_action`: a NaN or infinite action value, replaced by 0.
- `agent_error`, `timeout`, `forfeit`: reported by whoever runs the teams (an exception or a bad
  output, a step over the time budget, too many faults) through `Match.report_fault`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np

from arena.config import ArenaConfig
from arena.state import ROBOTS_PER_TEAM, TEAMS, Side, WorldState


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Event:
    """Base of all events. `x`, `y` are the ball's world position at the step."""

    kind: ClassVar[str] = "event"
    step: int
    sim_time_s: float
    team: Side | None = None
    robot: int | None = None
    x: float = 0.0
    y: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """A flat JSON-ready record with the event's kind."""
        return {"kind": self.kind, **dataclasses.asdict(self)}

    @property
    def details(self) -> dict[str, Any]:
        """The fields beyond the common ones."""
        common = {"step", "sim_time_s", "team", "robot", "x", "y"}
        return {k: v for k, v in dataclasses.asdict(self).items() if k not in common}


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Touch(Event):
    kind: ClassVar[str] = "touch"


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Possession(Event):
    """`team`/`robot` gained control; `from_team`/`from_robot` had it (None at the start)."""

    kind: ClassVar[str] = "possession"
    from_team: Side | None = None
    from_robot: int | None = None


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Pass(Event):
    """`robot` passed to its teammate `to_robot`; `distance_m` between the two control points."""

    kind: ClassVar[str] = "pass"
    to_robot: int
    distance_m: float


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Interception(Event):
    """`team`/`robot` took control from the opponent's `from_robot`."""

    kind: ClassVar[str] = "interception"
    from_robot: int


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Shot(Event):
    """A shot by `team`/`robot`: ball speed and where its path meets the goal line."""

    kind: ClassVar[str] = "shot"
    speed_mps: float
    target_y: float


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Goal(Event):
    """`team` scored; `robot` is the last toucher when it is of the scoring team."""

    kind: ClassVar[str] = "goal"
    own_goal: bool = False
    score_blue: int = 0
    score_yellow: int = 0


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Kickoff(Event):
    """`team` kicks off."""

    kind: ClassVar[str] = "kickoff"


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class FreeBall(Event):
    """A stalemate: the ball is put on the free-ball mark of `quadrant` (1 = +x +y, then CCW)."""

    kind: ClassVar[str] = "free_ball"
    quadrant: int


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Penalty(Event):
    """`team` is awarded a penalty; `reason` says which foul."""

    kind: ClassVar[str] = "penalty"
    reason: str


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class GoalKick(Event):
    """`team` (the defenders) is awarded a goal kick."""

    kind: ClassVar[str] = "goal_kick"


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class HalfTime(Event):
    """The first half ended; sides are swapped and the second half starts."""

    kind: ClassVar[str] = "half_time"


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class InvalidAction(Event):
    """A NaN or infinite action value for `robot`; it was replaced by 0."""

    kind: ClassVar[str] = "invalid_action"


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class AgentError(Event):
    """The team's agent failed (exception, timeout, bad output); `message` says how."""

    kind: ClassVar[str] = "agent_error"
    message: str


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Timeout(Event):
    """The team's agent took longer than its per-step budget; its wheels were stopped."""

    kind: ClassVar[str] = "timeout"
    message: str


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Forfeit(Event):
    """`team` forfeited the match (too many faults); the match ended at this step."""

    kind: ClassVar[str] = "forfeit"
    message: str


EVENT_TYPES: dict[str, type[Event]] = {
    cls.kind: cls
    for cls in (
        Touch,
        Possession,
        Pass,
        Interception,
        Shot,
        Goal,
        Kickoff,
        FreeBall,
        Penalty,
        GoalKick,
        HalfTime,
        InvalidAction,
        AgentError,
        Timeout,
        Forfeit,
    )
}


# the events whose restart re-placed the bodies during their step
RESTARTS: tuple[type[Event], ...] = (FreeBall, Penalty, GoalKick, HalfTime, Kickoff)


def restarted(events: Sequence[Event]) -> bool:
    """Whether a step with these events re-placed the bodies (a kickoff after a goal, a free
    ball, a penalty, a goal kick, half time): its state does not follow from the one before."""
    return any(isinstance(e, RESTARTS) for e in events)


def robot_label(index: int) -> tuple[Side, int]:
    """World robot row (0..5) to (team, robot id)."""
    return TEAMS[index // ROBOTS_PER_TEAM], index % ROBOTS_PER_TEAM


class EventDetector:
    """Derives touch, possession, pass, interception and shot events from consecutive states."""

    def __init__(self, cfg: ArenaConfig) -> None:
        self.cfg = cfg
        self.radius_m = cfg.possession_radius_m
        self.holder: int | None = None  # world robot row in control of the ball
        self.last_toucher: int | None = None
        self._shot_armed = False
        # steps each team has been in control (the clock-time possession method)
        self.possession_steps = [0, 0]

    def restart(self) -> None:
        """Forget who controls the ball (kickoff, free ball, penalty, goal kick)."""
        self.holder = None
        self.last_toucher = None
        self._shot_armed = False

    def update(self, state: WorldState, touches: list[int]) -> list[Event]:
        """Events of the step that produced `state`; `touches` are robot rows, in order."""
        events: list[Event] = []
        step, t = state.step, state.sim_time_s
        bx, by = float(state.ball[0]), float(state.ball[1])
        for row in dict.fromkeys(touches):  # one touch per robot per step, in contact order
            team, rid = robot_label(row)
            events.append(Touch(step=step, sim_time_s=t, team=team, robot=rid, x=bx, y=by))
            self.last_toucher = row
            self._shot_armed = True
        self._update_possession(state, events)
        if self._shot_armed:
            self._check_shot(state, events)
        if self.holder is not None:
            self.possession_steps[self.holder // ROBOTS_PER_TEAM] += 1
        return events

    def _update_possession(self, state: WorldState, events: list[Event]) -> None:
        # plain floats: for six robots this is several times cheaper than numpy calls
        bx, by = float(state.ball[0]), float(state.ball[1])
        xy = state.robots[:, :2].tolist()
        holder, radius = self.holder, self.radius_m
        if holder is not None and math.hypot(xy[holder][0] - bx, xy[holder][1] - by) < radius:
            return
        nearest, best = -1, radius
        for row, (x, y) in enumerate(xy):
            d = math.hypot(x - bx, y - by)
            if d < best:
                nearest, best = row, d
        if nearest < 0 or nearest == holder:
            return
        self.holder = nearest
        team, rid = robot_label(nearest)
        common = {
            "step": state.step,
            "sim_time_s": state.sim_time_s,
            "x": float(state.ball[0]),
            "y": float(state.ball[1]),
        }
        if holder is None:
            events.append(Possession(team=team, robot=rid, **common))
            return
        old_team, old_rid = robot_label(holder)
        events.append(
            Possession(team=team, robot=rid, from_team=old_team, from_robot=old_rid, **common)
        )
        if old_team == team:
            dist = float(np.hypot(*(state.robots[nearest, :2] - state.robots[holder, :2])))
            events.append(Pass(team=team, robot=old_rid, to_robot=rid, distance_m=dist, **common))
        else:
            events.append(Interception(team=team, robot=rid, from_robot=old_rid, **common))

    def _check_shot(self, state: WorldState, events: list[Event]) -> None:
        bx, by, vx, vy = state.ball.tolist()
        speed = math.hypot(vx, vy)
        if speed < self.cfg.free_ball_speed_mps or self.last_toucher is None:
            return
        team, rid = robot_label(self.last_toucher)
        goal_x = state.attack_sign(team) * self.cfg.half_length_m
        if vx == 0.0 or (goal_x - bx) / vx <= 0.0:
            return  # not heading toward the opponent's goal line
        t_line = (goal_x - bx) / vx
        target_y = by + vy * t_line
        path_m = speed * t_line
        reach_m = speed * speed / (2.0 * self.cfg.ball_decel_mps2)
        if abs(target_y) < self.cfg.goal_width_m / 2.0 and path_m <= reach_m:
            events.append(
                Shot(
                    step=state.step,
                    sim_time_s=state.sim_time_s,
                    team=team,
                    robot=rid,
                    x=bx,
                    y=by,
                    speed_mps=speed,
                    target_y=target_y,
                )
            )
            self._shot_armed = False
