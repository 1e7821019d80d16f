"""A VSSS 3v3 match: physics, rules, observations and events, one env step at a time.

match = Match(ArenaConfig(mode="match"))
result = match.reset(seed=7)
while not result.done:
    result = match.step(blue_actions, yellow_actions)  # (3, 2) each, in the team's frame
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from arena import rules
from arena.config import ArenaConfig, Mode
from arena.events import (
    AgentError,
    Event,
    EventDetector,
    Forfeit,
    FreeBall,
    Goal,
    GoalKick,
    HalfTime,
    InvalidAction,
    Kickoff,
    Penalty,
    Timeout,
    robot_label,
)
from arena.jit import jit
from arena.observe import action_to_wheels, checked_actions, observation, observations
from arena.physics import Physics
from arena.state import TEAMS, Side, WorldState, other_team
from arena.variation import Restart, VisionNoise, perturb

BALL_COLUMNS = np.array([0, 1, 3, 4])  # x, y, vx, vy of the ball's row


@dataclasses.dataclass(frozen=True, slots=True)
class StepResult:
    """What one env step produced.

    `obs_blue`/`obs_yellow` are (3, 40) float32 in each team's own frame. `wheel_mps` is the
    (6, 2) [left, right] wheel rim speed command actually applied, in world robot order (after
    clipping, the deadzone and NaN replacement). `goal` is the team that scored this step.
    `terminated` is rSoccer's episode end at a goal (rsoccer mode only); `truncated` is the end
    of the match clock; `done` is either. With vision noise (`Variation.noisy_vision`),
    `view_blue`/`view_yellow` are what each team's camera saw (its observations are built from
    it); without, they are None and a team sees `state`. `restarted`: a restart re-placed the
    bodies during the step (reset results say False).
    """

    state: WorldState
    obs_blue: np.ndarray
    obs_yellow: np.ndarray
    events: tuple[Event, ...]
    wheel_mps: np.ndarray
    goal: Side | None = None
    terminated: bool = False
    truncated: bool = False
    view_blue: WorldState | None = None
    view_yellow: WorldState | None = None
    restarted: bool = False  # a restart (kickoff, free ball, ...) re-placed the bodies

    @property
    def score(self) -> tuple[int, int]:
        return self.state.score

    @property
    def done(self) -> bool:
        return self.terminated or self.truncated

    def obs(self, team: Side) -> np.ndarray:
        """The (3, 40) observations of `team`."""
        return self.obs_blue if team == "blue" else self.obs_yellow

    def view(self, team: Side) -> WorldState:
        """The world state as `team` saw it (the true state unless vision is noisy)."""
        seen = self.view_blue if team == "blue" else self.view_yellow
        return self.state if seen is None else seen


class Match:
    """One match (or rSoccer episode). Call `reset` before `step`; a reset starts afresh."""

    def __init__(self, cfg: ArenaConfig | None = None) -> None:
        self.cfg = cfg or ArenaConfig()
        self._length = self.cfg.steps_per_match  # a property: read once, not every step
        self._physics: Physics | None = None
        self._state: WorldState | None = None
        self._pending: list[Event] = []
        self.detector = EventDetector(self.cfg)

    # --- public API ---------------------------------------------------------------------
    @property
    def state(self) -> WorldState:
        """The current world state (read-only arrays; cheap, no copy)."""
        if self._state is None:
            raise RuntimeError("call reset() before reading the state")
        return self._state

    @property
    def possession_steps(self) -> tuple[int, int]:
        """Steps in which blue / yellow was last to control the ball."""
        blue, yellow = self.detector.possession_steps
        return blue, yellow

    def reset(self, seed: int | None = None) -> StepResult:
        """Start a match: a fresh physics space, placement by the mode's rules, step 0.

        `seed` is None (fresh entropy) or a non-negative integer.
        """
        if seed is not None and (
            isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0
        ):
            raise ValueError(f"seed must be None or a non-negative integer, got {seed!r}")
        self._rng = np.random.default_rng(seed)
        self._start_variation(seed)
        self._physics = Physics(self.cfg)
        self.detector = EventDetector(self.cfg)
        self._pending = []
        self._score = [0, 0]
        self._half = 1
        self._swapped = False
        self._stuck_steps = 0
        self._area_steps: dict[Side, int] = {}  # consecutive steps the ball is in a team's area
        self._step = 0
        events: list[Event] = []
        if self.cfg.mode is Mode.RSOCCER:
            self._place(rules.random_placement(self._rng, self.cfg))
        else:
            self._first_kicker: Side = TEAMS[int(self._rng.integers(2))]
            self._kickoff(self._first_kicker, events)
        self._state = self._snapshot(self._physics.read(), moving=False)
        return self._result(self._state, tuple(events), np.zeros((6, 2)))

    def step(self, blue_actions: np.ndarray, yellow_actions: np.ndarray) -> StepResult:
        """Advance 0.025 s with each team's (3, 2) wheel actions in its own frame."""
        if self._physics is None or self._state is None:
            raise RuntimeError("call reset() before step()")
        if self._step >= self._length:
            raise RuntimeError("the match is over: call reset() to start a new one")
        blue = checked_actions(blue_actions, "blue")
        yellow = checked_actions(yellow_actions, "yellow")
        prev = self._state
        self._step += 1
        events, self._pending = self._pending, []
        # both teams at once, in world robot order, copied into one fresh float64 array: a
        # mirrored team's left wheel is its robot's right wheel
        if self._swapped:  # blue attacks -x: blue sees the mirrored world
            world = np.concatenate((blue[:, ::-1], yellow), dtype=np.float64)
        else:
            world = np.concatenate((blue, yellow[:, ::-1]), dtype=np.float64)
        wheels, invalid = action_to_wheels(world, mirrored=False, cfg=self.cfg)
        if self._wheel_rng is not None:
            wheels = self._noisy_wheels(wheels)
        if invalid.any():
            events.extend(self._invalid_events(invalid, prev))
        physics = self._physics
        physics.step(wheels)
        raw = physics.read()
        if 0.0 < math.hypot(raw[0, 3], raw[0, 4]) < self.cfg.ball_stop_speed_mps:
            physics.stop_ball()
        state, goal, terminated, restarted = self._judge(
            self._snapshot(raw, moving=True), physics.touches, events
        )
        truncated = self._step >= self._length
        if terminated:
            self._step = self._length  # the episode is over
        result = self._result(state, tuple(events), wheels, goal, terminated, truncated)
        return dataclasses.replace(result, restarted=True) if restarted else result

    def report_fault(
        self,
        kind: type[AgentError | Timeout | Forfeit],
        team: Side,
        message: str,
        *,
        robot: int | None = None,
    ) -> None:
        """Record an agent fault (AgentError, Timeout or Forfeit) for the next step's events."""
        ball = self._state.ball if self._state is not None else np.zeros(4)
        self._pending.append(
            fault_event(kind, team, message, robot, self._step + 1, ball, self.cfg)
        )

    def pending_events(self) -> tuple[Event, ...]:
        """Reported faults not yet emitted by a step (a match that ends by forfeit has them)."""
        return tuple(self._pending)

    # --- internals ----------------------------------------------------------------------
    def _judge(
        self, state: WorldState, touches: list[int], events: list[Event]
    ) -> tuple[WorldState, Side | None, bool, bool]:
        """The events and rules of the step that produced `state` (snapshot of the moved
        bodies; `touches` the robot rows that started touching the ball): appends the events
        and returns (the step's final state, the team that scored, whether the episode ended,
        whether a restart re-placed the bodies).

        `arena.batch.MatchBatch` calls it for the matches of a batch in which something may
        happen this step, so both step paths judge with this one code.
        """
        events.extend(self.detector.update(state, touches))
        goal = self._apply_rules(state, events)
        restarted = self._state is None  # a restart re-placed the bodies
        if restarted:
            state = self._snapshot(self._physics.read(), moving=False)
        elif goal is not None:  # rsoccer mode: the episode ends where the goal was scored
            state = dataclasses.replace(state, score=(self._score[0], self._score[1]))
        self._state = state
        return state, goal, goal is not None and self.cfg.mode is Mode.RSOCCER, restarted

    def _start_variation(self, seed: int | None) -> None:
        """The match's variation generators, one stream each, from the match seed alone (the
        first kicker's draw from `self._rng` is unchanged, so `deterministic` plays as before)."""
        variation = self.cfg.variation
        opening, wheels, vision = np.random.SeedSequence(seed).spawn(3)
        perturbs = variation.perturbs_openings and self.cfg.mode is not Mode.RSOCCER
        self._opening_rng = np.random.default_rng(opening) if perturbs else None
        self._wheel_rng = np.random.default_rng(wheels) if variation.noisy_wheels else None
        self._vision = None
        if variation.noisy_vision:
            self._vision = VisionNoise(variation, np.random.default_rng(vision))

    def _noisy_wheels(self, wheels: np.ndarray) -> np.ndarray:
        """The commanded rim speeds with the step's wheel noise, within the wheels' range."""
        assert self._wheel_rng is not None
        noise = self._wheel_rng.normal(0.0, self.cfg.variation.wheel_noise_mps, wheels.shape)
        top = self.cfg.max_speed_mps
        return np.clip(wheels + noise, -top, top)

    def _result(self, state: WorldState, events: tuple[Event, ...], wheels: np.ndarray,
                goal: Side | None = None, terminated: bool = False,
                truncated: bool = False) -> StepResult:  # fmt: skip
        if self._vision is None:
            obs_blue, obs_yellow = observations(state)
            return StepResult(
                state, obs_blue, obs_yellow, events, wheels, goal, terminated, truncated
            )
        (ball_b, robots_b), (ball_y, robots_y) = self._vision.blur(state.ball, state.robots)
        views = {
            "blue": dataclasses.replace(state, ball=ball_b, robots=robots_b),
            "yellow": dataclasses.replace(state, ball=ball_y, robots=robots_y),
        }
        obs_blue = observation(views["blue"], "blue")
        obs_yellow = observation(views["yellow"], "yellow")
        return StepResult(
            state, obs_blue, obs_yellow, events, wheels, goal, terminated, truncated,
            views["blue"], views["yellow"],
        )  # fmt: skip

    def _snapshot(self, full: np.ndarray, *, moving: bool) -> WorldState:
        """A WorldState from a fresh (7, 6) `Physics.read` block (ball row first).

        When `moving`, the body velocities are replaced by finite differences against the
        previous snapshot (as rSim reports them); otherwise (after a reset or a restart) they
        are 0. Angles are wrapped into (-pi, pi]. The block becomes read-only and the WorldState
        arrays are views of it.
        """
        # pymunk's angles are continuous (never wrapped), so the finite differences are taken
        # on them before the state's angles are wrapped
        poses = np.empty((len(full), 3))
        settle(full, self._poses if moving else poses, 1.0 / self.cfg.dt_s, moving, poses)
        self._poses = poses
        full.setflags(write=False)
        ball = full[0].take(BALL_COLUMNS)  # a copy: make it read-only too
        ball.setflags(write=False)
        return WorldState(
            step=self._step,
            sim_time_s=self._step * self.cfg.dt_s,
            ball=ball,
            robots=full[1:],
            score=(self._score[0], self._score[1]),
            half=self._half,
            swapped=self._swapped,
        )

    def _place(self, placement: rules.Placement, *, kicking: Side | None = None) -> None:
        """Put the bodies where a (re)start places them, perturbed by the match's variation
        (`kicking`: the team kicking off, whose rules the perturbation keeps)."""
        assert self._physics is not None
        ball_xy, robots = placement.ball_xy, placement.robots
        if self._opening_rng is not None:
            restart = Restart.of(self.cfg, attack_sign=self._attack_sign(), kicking=kicking)
            ball_xy, robots = perturb(
                ball_xy, robots, self.cfg.variation, self._opening_rng, restart
            )
        self._physics.place(ball_xy, robots)
        self.detector.restart()
        self._stuck_steps = 0
        self._area_steps = {}
        self._state = None  # tells step() to re-read the bodies

    def _attack_sign(self) -> float:
        return -1.0 if self._swapped else 1.0

    def _common(self, state: WorldState) -> dict:
        return {
            "step": state.step,
            "sim_time_s": state.sim_time_s,
            "x": float(state.ball[0]),
            "y": float(state.ball[1]),
        }

    def _kickoff(self, team: Side, events: list[Event]) -> None:
        self._place(
            rules.kickoff_placement(team, self.cfg, attack_sign=self._attack_sign()), kicking=team
        )
        events.append(Kickoff(step=self._step, sim_time_s=self._step * self.cfg.dt_s, team=team))

    def _invalid_events(self, invalid: np.ndarray, prev: WorldState) -> list[Event]:
        t = self._step * self.cfg.dt_s
        bx, by = float(prev.ball[0]), float(prev.ball[1])
        events: list[Event] = []
        for row in np.flatnonzero(invalid):
            team, rid = robot_label(int(row))
            events.append(
                InvalidAction(step=self._step, sim_time_s=t, team=team, robot=rid, x=bx, y=by)
            )
        return events

    def _apply_rules(self, state: WorldState, events: list[Event]) -> Side | None:
        """Goals, restarts and halves; returns the team that scored this step, if any."""
        cfg = self.cfg
        sign = self._attack_sign()
        bx, _, vx, vy = state.ball.tolist()
        # the ball can only be past a goal line inside a goal: check the cheap part first
        scorer = None
        if abs(bx) > cfg.half_length_m:
            scorer = rules.goal_scored(state.ball[:2], cfg, attack_sign=sign)
        if scorer is not None:
            self._score_goal(scorer, state, events)
            if cfg.mode is not Mode.RSOCCER:
                self._kickoff(other_team(scorer), events)
            return scorer
        if cfg.mode is Mode.RSOCCER:
            return None
        if cfg.mode is Mode.OFFICIAL:
            if self._step == cfg.steps_per_half and self._half == 1:
                self._half_time(state, events)
                return None
            if self._official_fouls(state, events):
                return None
        speed = math.hypot(vx, vy)
        self._stuck_steps = self._stuck_steps + 1 if speed <= cfg.free_ball_speed_mps else 0
        if self._stuck_steps >= round(cfg.free_ball_time_s / cfg.dt_s):
            quadrant = rules.free_ball_quadrant(state.ball[:2])
            events.append(FreeBall(quadrant=quadrant, **self._common(state)))
            self._place(rules.free_ball_placement(state.ball[:2], cfg, attack_sign=sign))
        return None

    def _score_goal(self, scorer: Side, state: WorldState, events: list[Event]) -> None:
        index = TEAMS.index(scorer)
        self._score[index] += 1
        toucher = self.detector.last_toucher
        robot, own_goal = None, False
        if toucher is not None:
            team, rid = robot_label(toucher)
            own_goal = team != scorer
            robot = rid if not own_goal else None
        events.append(
            Goal(
                team=scorer,
                robot=robot,
                own_goal=own_goal,
                score_blue=self._score[0],
                score_yellow=self._score[1],
                **self._common(state),
            )
        )

    def _half_time(self, state: WorldState, events: list[Event]) -> None:
        events.append(HalfTime(**self._common(state)))
        self._half = 2
        self._swapped = True
        self._kickoff(other_team(self._first_kicker), events)

    def _official_fouls(self, state: WorldState, events: list[Event]) -> bool:
        cfg, sign = self.cfg, self._attack_sign()
        ball_xy, robots = state.ball[:2], state.robots[:, :3]
        bx, by = ball_xy.tolist()
        # the goal areas (and the goals) lie in |x| >= 0.60, |y| <= 0.35: most steps stop here
        if abs(bx) < cfg.half_length_m - cfg.goal_area_depth_m or abs(by) > (
            cfg.goal_area_width_m / 2
        ):
            self._area_steps.clear()
            return False
        in_area = rules.ball_area_team(ball_xy, cfg, attack_sign=sign)
        for team in TEAMS:
            self._area_steps[team] = self._area_steps.get(team, 0) + 1 if in_area == team else 0
        call = rules.penalty_due(ball_xy, robots, self._area_steps, cfg, attack_sign=sign)
        if call is not None:
            events.append(Penalty(team=call.awarded, reason=call.reason, **self._common(state)))
            self._place(rules.penalty_placement(call.awarded, cfg, attack_sign=sign))
            return True
        defending = rules.goal_kick_due(ball_xy, robots, cfg, attack_sign=sign)
        if defending is not None:
            events.append(GoalKick(team=defending, **self._common(state)))
            gk_y = float(robots[TEAMS.index(defending) * 3, 1])
            self._place(rules.goal_kick_placement(defending, gk_y, cfg, attack_sign=sign))
            return True
        return False


def fault_event(
    kind: type[AgentError | Timeout | Forfeit],
    team: Side,
    message: str,
    robot: int | None,
    step: int,
    ball: np.ndarray,
    cfg: ArenaConfig,
) -> Event:
    """The event of an agent fault reported for `step`, placed at the ball's position."""
    return kind(
        step=step,
        sim_time_s=step * cfg.dt_s,
        team=team,
        robot=robot,
        x=float(ball[0]),
        y=float(ball[1]),
        message=str(message),
    )


def _wrap_in_place(angle_rad: np.ndarray) -> None:
    """Wrap angles into (-pi, pi] (as `state.wrap_angle`) without allocating."""
    np.subtract(math.pi, angle_rad, out=angle_rad)
    np.remainder(angle_rad, 2.0 * math.pi, out=angle_rad)
    np.subtract(math.pi, angle_rad, out=angle_rad)


@jit
def settle(full, prev_poses, inv_dt, moving, poses) -> None:
    """`Match._snapshot`'s arithmetic on a (7, 6) read block, in place: its poses copied into
    `poses` (n, 3); its velocities (p - p_prev) * inv_dt when `moving`, else 0; its angles
    wrapped into (-pi, pi] (`_wrap_in_place`: numpy's remainder is Python's float %)."""
    two_pi = 2.0 * math.pi
    for k in range(len(full)):
        for j in range(3):
            poses[k, j] = full[k, j]
            full[k, 3 + j] = (full[k, j] - prev_poses[k, j]) * inv_dt if moving else 0.0
        full[k, 2] = math.pi - (math.pi - full[k, 2]) % two_pi


@jit
def settle_batch(full, prev_poses, inv_dt, poses) -> None:
    """`settle`, moving, for each of n (7, 6) blocks (n, 7, 6), their previous and new poses
    (n, 7, 3)."""
    for i in range(len(full)):
        settle(full[i], prev_poses[i], inv_dt, True, poses[i])
