"""N matches stepped together: each its own pymunk space, everything else in numpy.

batch = MatchBatch(ArenaConfig(mode="match"), n=32)
batch.reset([0, 1, ...], seeds=[7, 8, ...])       # any subset, any time
out = batch.step(blue, yellow)                     # (n, 3, 2) each, in each team's frame
out.obs                                            # (n, 6, 40): blue's three rows, yellow's

A step plays every match (or the `live` ones) exactly as `Match.step` plays it, bit for bit
(tests/arena/test_match_batch.py steps both side by side), at a fraction of the Python per match:

- in numpy for all matches at once: the action checks and their decoding, the control bodies'
  velocities and the joints' anchors (`Physics.step`'s drive, restated on arrays), the
  snapshot (finite-difference velocities, wrapped angles), the observations, and for each
  match whether anything can happen this step;
- per match, only C calls: one `pymunk.batch` write of the control bodies, the 18 joint
  anchors, the substeps and one `pymunk.batch` read, all into one shared array;
- a match in which something may happen (a touch, a possession change, a possible shot or
  goal, a restart due, a foul zone) is judged by its own `Match` with the very code of
  `Match.step` (`Match._judge`); the screening is conservative: where a float's last bit could
  change the answer, the match is judged rather than the answer guessed. All other matches
  had a quiet step, whose only effects (the possession clock, the free-ball counter) are
  applied on the arrays.

The matches' `Match` objects hold the rarely used state (physics, generators, the detector's
details); their hot fields (step, score, sides, counters, who holds the ball) live in the
batch's arrays and are copied into a match before it is judged and back after. Read the
state through the batch (`state(i)`, `result(i)`), not through `matches[i]`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
import pymunk.batch as pb

from arena.chipmunk import ANCHORS, ANG, PAD, POS, STATE_COLS, STRIDE, VEL, chipmunk_lib
from arena.config import ArenaConfig, Mode
from arena.events import AgentError, Event, Forfeit, Timeout
from arena.jit import jit
from arena.match import BALL_COLUMNS, Match, StepResult, fault_event, settle_batch
from arena.observe import action_to_wheels, batch_observations
from arena.physics import N_ROBOTS, Physics, drive
from arena.state import ROBOTS_PER_TEAM, TEAMS, Side, WorldState

PER_MATCH_BELOW = 3  # measured: at 2 matches per-match stepping is 12 % faster, at 3 9 % slower
_TOL = 1e-9  # metres or m/s: far above a last-bit difference of hypot, far below any physics
_NO_ROBOT = -1
_EMPTY: tuple[Event, ...] = ()


@dataclasses.dataclass(frozen=True, slots=True)
class BatchStep:
    """What one batch step produced; row i is match i (rows of matches not stepped repeat
    their last values, with no events).

    `ball` (n, 4) and `robots` (n, 6, 6) the states' arrays (read-only), `obs` (n, 6, 40)
    float32 (blue's robots, then yellow's, each in its team's frame), `wheel_mps` (n, 6, 2),
    `goal` (n,) int8 (-1, or the scoring team's index), `terminated`, `truncated` and
    `restarted` (n,) bool (restarted: a restart re-placed the bodies on this step), `events`
    one tuple per match.
    """

    ball: np.ndarray
    robots: np.ndarray
    obs: np.ndarray
    wheel_mps: np.ndarray
    goal: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    restarted: np.ndarray
    events: list[tuple[Event, ...]]


class MatchBatch:
    """`n` matches of one ArenaConfig, stepped together (module docstring)."""

    def __init__(self, cfg: ArenaConfig, n: int, *, per_match: bool | None = None) -> None:
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"n must be a positive integer, got {n!r}")
        # below PER_MATCH_BELOW matches, numpy's cost per call outweighs what it saves: each
        # match then steps through Match.step itself (the same floats either way)
        self.per_match = n < PER_MATCH_BELOW if per_match is None else per_match
        self._results: list[StepResult | None] = [None] * n  # the per-match path's last results
        self._lib = chipmunk_lib()
        if self._lib is None:  # pragma: no cover - every pymunk 7 exposes it
            raise RuntimeError("this pymunk hides Chipmunk's C library: use Match instead")
        self.cfg, self.n = cfg, n
        self.matches = [Match(cfg) for _ in range(n)]
        probe = Physics(cfg)
        assert probe.link is not None
        self._bodies = probe.link.bodies
        self._dyn_rows = probe.ball_rows  # ball, then the robots
        self._robot_rows = self._dyn_rows[1:]
        self._control_rows = probe.control_rows
        record = self._bodies * STRIDE
        # every match's body records (arena.chipmunk.SpaceLink), one row each, and their view
        # as (n, bodies, stride); every match's 18 joint anchors, cpVect structs, and their
        # float view
        self._raw = np.zeros((n, record + PAD))
        self._bodies_view = self._raw[:, :record].reshape(n, self._bodies, STRIDE)
        self._anchor_store = pb.ffi.new("cpVect[]", n * ANCHORS)
        self._anchors = np.frombuffer(pb.ffi.buffer(self._anchor_store), np.float64).reshape(
            n, 3, N_ROBOTS, 2
        )
        self._physics: list[Physics | None] = [None] * n
        # the hot fields of every match (module docstring)
        self.step_no = np.zeros(n, dtype=np.int64)
        self.score = np.zeros((n, 2), dtype=np.int64)
        self.half = np.ones(n, dtype=np.int64)
        self.swapped = np.zeros(n, dtype=bool)
        self._stuck = np.zeros(n, dtype=np.int64)
        self._holder = np.full(n, _NO_ROBOT, dtype=np.int64)
        self._toucher = np.full(n, _NO_ROBOT, dtype=np.int64)
        self._armed = np.zeros(n, dtype=bool)
        self._possession = np.zeros((n, 2), dtype=np.int64)
        self._area = np.zeros(n, dtype=bool)  # the match's foul-zone counters are non-empty
        self._poses = np.zeros((n, 7, 3))
        self._started = np.zeros(n, dtype=bool)
        self._over = np.zeros(n, dtype=bool)  # ended by an rsoccer goal
        self._length = cfg.steps_per_match
        self._free_ball_steps = round(cfg.free_ball_time_s / cfg.dt_s)
        self._screen_limits = np.array(
            [
                cfg.possession_radius_m,
                cfg.free_ball_speed_mps,
                cfg.half_length_m,
                cfg.goal_width_m / 2.0,
                cfg.ball_decel_mps2,
                cfg.goal_area_depth_m,
                cfg.goal_area_width_m / 2.0,
            ]
        )
        self._noisy = cfg.variation.noisy_wheels or cfg.variation.noisy_vision
        self._views: list[tuple[WorldState, WorldState] | None] = [None] * n
        self._seen: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # this step's noisy views' obs
        self.last = BatchStep(
            ball=np.zeros((n, 4)),
            robots=np.zeros((n, N_ROBOTS, 6)),
            obs=np.zeros((n, 2 * ROBOTS_PER_TEAM, 40), dtype=np.float32),
            wheel_mps=np.zeros((n, N_ROBOTS, 2)),
            goal=np.full(n, -1, dtype=np.int8),
            terminated=np.zeros(n, dtype=bool),
            truncated=np.zeros(n, dtype=bool),
            restarted=np.zeros(n, dtype=bool),
            events=[_EMPTY] * n,
        )

    # --- public API ---------------------------------------------------------------------
    def reset(self, indices: Sequence[int], seeds: Sequence[int | None]) -> None:
        """Start matches `indices` afresh, match indices[k] with seeds[k] (as `Match.reset`);
        their rows of `last` then hold the first state and observations (and the kickoff
        event, where there is one)."""
        if len(indices) != len(seeds):
            raise ValueError(f"{len(indices)} indices but {len(seeds)} seeds")
        if not len(indices):
            return
        last = self.last
        ball, robots, obs = last.ball.copy(), last.robots.copy(), last.obs.copy()
        wheels, goal = last.wheel_mps.copy(), last.goal.copy()
        term, trunc, restarted = (
            last.terminated.copy(),
            last.truncated.copy(),
            last.restarted.copy(),
        )
        events = list(last.events)
        for i, seed in zip(indices, seeds, strict=True):
            match = self.matches[i]
            result = match.reset(seed)
            self._attach(i, match._physics)
            self._pull(i)
            self._poses[i] = match._poses
            ball[i], robots[i] = result.state.ball, result.state.robots
            obs[i, :ROBOTS_PER_TEAM], obs[i, ROBOTS_PER_TEAM:] = result.obs_blue, result.obs_yellow
            self._views[i] = (
                None if result.view_blue is None else (result.view_blue, result.view_yellow)
            )
            wheels[i], goal[i], term[i], trunc[i], restarted[i] = 0.0, -1, False, False, False
            self._results[i] = result
            events[i] = result.events
            self._started[i] = True
            self._over[i] = False
        self.last = _frozen(ball, robots, obs, wheels, goal, term, trunc, restarted, events)

    def step(
        self, blue: np.ndarray, yellow: np.ndarray, live: np.ndarray | None = None
    ) -> BatchStep:
        """Advance the `live` matches (default: all) 0.025 s with each team's (n, 3, 2)
        actions in its own frame; the rows of the others are left as they were."""
        n = self.n
        live = np.ones(n, dtype=bool) if live is None else np.asarray(live, dtype=bool)
        if live.shape != (n,):
            raise ValueError(f"live must have shape ({n},), got {live.shape}")
        blue, yellow = _checked(blue, "blue", n), _checked(yellow, "yellow", n)
        rows = np.flatnonzero(live)
        if not self._started[rows].all():
            raise RuntimeError("reset a match before stepping it")
        ended = rows[(self.step_no[rows] >= self._length) | self._over[rows]]
        if len(ended):
            raise RuntimeError(f"match {int(ended[0])} is over: reset it before stepping it")
        if self.per_match:
            return self._step_each(blue, yellow, live)
        last = self.last
        events: list[tuple[Event, ...]] = [_EMPTY] * n
        # the actions in world robot order, checked and decoded as Match.step does
        sw = self.swapped[:, None, None]
        world = np.concatenate(
            (np.where(sw, blue[..., ::-1], blue), np.where(sw, yellow, yellow[..., ::-1])),
            axis=1,
            dtype=np.float64,
        )
        wheels, invalid = action_to_wheels(world, mirrored=False, cfg=self.cfg)
        pending = self._take_pending(rows)
        if self._noisy:
            for i in rows.tolist():
                if self.matches[i]._wheel_rng is not None:
                    wheels[i] = self.matches[i]._noisy_wheels(wheels[i])
        if invalid[rows].any():
            for i in rows[invalid[rows].any(axis=1)].tolist():
                prev = self.state(i)
                match = self._push(i, prev)
                match._step += 1
                pending.setdefault(i, []).extend(match._invalid_events(invalid[i], prev))
        wheels[~live] = last.wheel_mps[~live]
        self._drive(wheels)
        touched = self._physics_steps(rows)
        full = self._bodies_view[:, self._dyn_rows[:, None], STATE_COLS]  # (n, 7, 6), new
        self._stop_balls(full, rows)
        # the snapshot (Match._snapshot on arrays); matches not stepped keep their rows
        poses = np.empty((n, len(self._dyn_rows), 3))
        settle_batch(full, self._poses, 1.0 / self.cfg.dt_s, poses)
        ball = full[:, 0].take(BALL_COLUMNS, axis=1)
        robots = full[:, 1:]
        stale = ~live
        if stale.any():  # matches not stepped keep their rows
            poses[stale] = self._poses[stale]
            ball[stale], robots[stale] = last.ball[stale], last.robots[stale]
        self._poses = poses
        self.step_no[rows] += 1
        goal = np.full(n, -1, dtype=np.int8)
        term = np.zeros(n, dtype=bool)
        restarted = np.zeros(n, dtype=bool)
        judge = self._screen(ball, robots, live, touched)
        for i in np.flatnonzero(judge).tolist():
            judged = self._judge(i, ball, robots, touched.get(i, ()), pending.pop(i, None))
            events[i], goal[i], term[i], restarted[i] = judged
        for i, early in pending.items():  # faults and invalid actions of quiet matches
            events[i] = tuple(early)
        trunc = np.where(live, self.step_no >= self._length, last.truncated)
        self._over |= term  # an rsoccer goal: the episode is over
        term |= stale & last.terminated
        obs = self._observations(ball, robots, live, last.obs)
        for array in (ball, robots, full):
            array.setflags(write=False)
        self.last = BatchStep(ball, robots, obs, wheels, goal, term, trunc, restarted, events)
        return self.last

    def state(self, i: int) -> WorldState:
        """Match i's current state (views of the batch's arrays, read-only)."""
        if self.per_match:
            return self.result(i).state
        last = self.last
        return WorldState(
            step=int(self.step_no[i]),
            sim_time_s=int(self.step_no[i]) * self.cfg.dt_s,
            ball=last.ball[i],
            robots=last.robots[i],
            score=(int(self.score[i, 0]), int(self.score[i, 1])),
            half=int(self.half[i]),
            swapped=bool(self.swapped[i]),
        )

    def result(self, i: int) -> StepResult:
        """Match i's last step (or reset) as `Match.step` returns it."""
        if self.per_match:
            result = self._results[i]
            if result is None:
                raise RuntimeError(f"reset match {i} before reading it")
            return result
        last = self.last
        goal = int(last.goal[i])
        views = self._views[i] or (None, None)
        return StepResult(
            self.state(i),
            last.obs[i, :ROBOTS_PER_TEAM],
            last.obs[i, ROBOTS_PER_TEAM:],
            last.events[i],
            last.wheel_mps[i],
            None if goal < 0 else TEAMS[goal],
            bool(last.terminated[i]),
            bool(last.truncated[i]),
            *views,
            bool(last.restarted[i]),
        )

    def view(self, i: int, team: Side) -> WorldState:
        """Match i's state as `team` saw it on the last step (`StepResult.view`): the true
        state unless vision is noisy."""
        if self.per_match:
            return self.result(i).view(team)
        views = self._views[i]
        return self.state(i) if views is None else views[TEAMS.index(team)]

    def possession_steps(self, i: int) -> tuple[int, int]:
        """Steps in which blue / yellow was last to control the ball, in match i."""
        if self.per_match:
            return self.matches[i].possession_steps
        return int(self._possession[i, 0]), int(self._possession[i, 1])

    def report_fault(
        self,
        i: int,
        kind: type[AgentError | Timeout | Forfeit],
        team: Side,
        message: str,
        *,
        robot: int | None = None,
    ) -> None:
        """As `Match.report_fault`, for match i: the fault is an event of its next step."""
        if self.per_match:
            self.matches[i].report_fault(kind, team, message, robot=robot)
            return
        ball = self.last.ball[i] if self._started[i] else np.zeros(4)
        self.matches[i]._pending.append(
            fault_event(kind, team, message, robot, int(self.step_no[i]) + 1, ball, self.cfg)
        )

    def pending_events(self, i: int) -> tuple[Event, ...]:
        """Match i's reported faults not yet emitted by a step."""
        return tuple(self.matches[i]._pending)

    # --- the per-match path: Match.step, its results stacked --------------------------------
    def _step_each(self, blue: np.ndarray, yellow: np.ndarray, live: np.ndarray) -> BatchStep:
        n = self.n
        results = self._results
        events = [_EMPTY] * n
        for i in np.flatnonzero(live).tolist():
            result = self.matches[i].step(blue[i], yellow[i])
            results[i] = result
            events[i] = result.events
            self.step_no[i] = result.state.step
            self.score[i] = result.state.score
            self.swapped[i] = result.state.swapped
            if result.terminated:
                self._over[i] = True
        for i in np.flatnonzero(~live).tolist():  # not stepped: no events, no goal
            results[i] = dataclasses.replace(results[i], events=(), goal=None, restarted=False)
        done = [r for r in results if r is not None]
        assert len(done) == n
        self.last = BatchStep(
            ball=_stack([r.state.ball for r in done]),
            robots=_stack([r.state.robots for r in done]),
            obs=_stack([o for r in done for o in (r.obs_blue, r.obs_yellow)]).reshape(
                n, 2 * ROBOTS_PER_TEAM, -1
            ),
            wheel_mps=_stack([r.wheel_mps for r in done]),
            goal=np.array([-1 if r.goal is None else TEAMS.index(r.goal) for r in done], np.int8),
            terminated=np.array([r.terminated for r in done]),
            truncated=np.array([r.truncated for r in done]),
            restarted=np.array([r.restarted for r in done]),
            events=events,
        )
        self.last.ball.setflags(write=False)
        self.last.robots.setflags(write=False)
        return self.last

    # --- the per-match C calls ------------------------------------------------------------
    def _attach(self, i: int, physics: Physics) -> None:
        """Keep match i's (new) space's records and anchors in the batch's arrays."""
        link = physics.link
        if (
            link is None
            or link.bodies != self._bodies
            or not np.array_equal(physics.ball_rows, self._dyn_rows)
            or not np.array_equal(physics.control_rows, self._control_rows)
        ):  # pragma: no cover - every space is built the same way
            raise RuntimeError("a match's bodies are not in the batch's order")
        link.rehome(self._raw[i], self._anchor_store, i * ANCHORS, self._anchors[i])
        self._physics[i] = physics

    def _physics_steps(self, rows: np.ndarray) -> dict[int, list[int]]:
        """Write the drive, run the substeps and read the bodies of the matches `rows`; returns
        the robot rows that started touching the ball, per match that had any."""
        every = self._physics
        touched: dict[int, list[int]] = {}
        for i in rows.tolist():  # C calls only
            physics = every[i]
            touches = physics.touches
            touches.clear()
            link = physics.link
            link.advance()
            link.pull()
            if touches:
                touched[i] = touches.copy()
        return touched

    # --- numpy for all matches --------------------------------------------------------------
    def _drive(self, wheels: np.ndarray) -> None:
        """`Physics.step`'s drive for every robot of every match (`physics.drive`), into the
        bodies' records and the anchors; rows of matches not stepped are computed too and
        never written to a space."""
        cfg = self.cfg
        turn = cfg.spin_efficiency / cfg.track_m
        drive_batch(
            wheels, self._bodies_view, self._robot_rows, self._control_rows, self._anchors,
            turn, cfg.robot_accel_mps2 * cfg.dt_s,
        )  # fmt: skip

    def _stop_balls(self, full: np.ndarray, rows: np.ndarray) -> None:
        """Physics' ball stop (rSim's, below `ball_stop_speed_mps`) where it applies."""
        stop = self.cfg.ball_stop_speed_mps
        vx, vy = full[rows, 0, 3], full[rows, 0, 4]
        speed = np.hypot(vx, vy)
        near = (speed > 0.0) & (speed < stop + _TOL)
        for i in rows[near].tolist():
            if 0.0 < math.hypot(full[i, 0, 3], full[i, 0, 4]) < stop:
                self.matches[i]._physics.stop_ball()  # its records too: the next drive

    def _screen(
        self, ball: np.ndarray, robots: np.ndarray, live: np.ndarray, touched: dict
    ) -> np.ndarray:
        """(n,) which live matches must be judged this step; applies the quiet ones' step
        (`screen`)."""
        cfg = self.cfg
        judge = np.zeros(self.n, dtype=bool)
        if touched:
            judge[list(touched)] = True
        if self._noisy:  # the vision noise is drawn per match: judged one by one
            judge |= np.array([m._vision is not None for m in self.matches])
        mode = _MODES.index(cfg.mode)
        quiet = np.empty(self.n, dtype=bool)
        screen(
            ball, robots, live, judge, quiet, self._holder, self._toucher, self._armed,
            self.swapped, self._stuck, self.step_no, self.half, self._possession,
            self._screen_limits, self._free_ball_steps, cfg.steps_per_half, mode,
        )  # fmt: skip
        if cfg.mode is Mode.OFFICIAL:
            for i in np.flatnonzero(quiet & self._area).tolist():
                self.matches[i]._area_steps.clear()
            self._area[quiet] = False
        return judge

    def _judge(
        self,
        i: int,
        ball: np.ndarray,
        robots: np.ndarray,
        touches: Sequence[int],
        early: list[Event] | None,
    ) -> tuple[tuple[Event, ...], int, bool, bool]:
        """Match i's step judged by its Match (`Match._judge`); returns (events, goal index,
        terminated, restarted) and updates the batch's rows of the match."""
        state = WorldState(
            step=int(self.step_no[i]),
            sim_time_s=int(self.step_no[i]) * self.cfg.dt_s,
            ball=ball[i],
            robots=robots[i],
            score=(int(self.score[i, 0]), int(self.score[i, 1])),
            half=int(self.half[i]),
            swapped=bool(self.swapped[i]),
        )
        match = self._push(i, state)
        events: list[Event] = early if early is not None else []
        final, goal, terminated, restarted = match._judge(state, list(touches), events)
        self._pull(i)
        if restarted:  # the bodies were re-placed: the state is the new placement at rest
            ball[i], robots[i] = final.ball, final.robots
            self._poses[i] = match._poses  # (the re-placement read the records afresh)
        if match._vision is not None:  # what each team's camera saw: one draw per step
            seen = match._result(final, (), np.zeros((N_ROBOTS, 2)))
            self._views[i] = (seen.view_blue, seen.view_yellow)
            self._seen[i] = (seen.obs_blue, seen.obs_yellow)
        return tuple(events), -1 if goal is None else TEAMS.index(goal), terminated, restarted

    def _push(self, i: int, state: WorldState) -> Match:
        """Copy match i's hot fields from the arrays into its Match."""
        match = self.matches[i]
        match._step = int(self.step_no[i])
        match._score = [int(self.score[i, 0]), int(self.score[i, 1])]
        match._half, match._swapped = int(self.half[i]), bool(self.swapped[i])
        match._stuck_steps = int(self._stuck[i])
        match._state = state
        detector = match.detector
        holder, toucher = int(self._holder[i]), int(self._toucher[i])
        detector.holder = None if holder < 0 else holder
        detector.last_toucher = None if toucher < 0 else toucher
        detector._shot_armed = bool(self._armed[i])
        detector.possession_steps = [int(self._possession[i, 0]), int(self._possession[i, 1])]
        return match

    def _pull(self, i: int) -> None:
        """Copy match i's hot fields from its Match into the arrays."""
        match = self.matches[i]
        self.step_no[i] = match._step
        self.score[i] = match._score
        self.half[i], self.swapped[i] = match._half, match._swapped
        self._stuck[i] = match._stuck_steps
        detector = match.detector
        self._holder[i] = _NO_ROBOT if detector.holder is None else detector.holder
        self._toucher[i] = _NO_ROBOT if detector.last_toucher is None else detector.last_toucher
        self._armed[i] = detector._shot_armed
        self._possession[i] = detector.possession_steps
        self._area[i] = bool(getattr(match, "_area_steps", None))

    def _take_pending(self, rows: np.ndarray) -> dict[int, list[Event]]:
        """The reported faults of the matches `rows`, which lead their step's events."""
        pending: dict[int, list[Event]] = {}
        for i in rows.tolist():
            match = self.matches[i]
            if match._pending:
                pending[i], match._pending = match._pending, []
        return pending

    def _observations(
        self, ball: np.ndarray, robots: np.ndarray, live: np.ndarray, previous: np.ndarray
    ) -> np.ndarray:
        """Every match's (6, 40) observations; the noisy views' where a camera blurred them."""
        obs = batch_observations(ball, robots, self.swapped)
        if not live.all():
            obs[~live] = previous[~live]
        for i, (blue, yellow) in self._seen.items():
            obs[i, :ROBOTS_PER_TEAM], obs[i, ROBOTS_PER_TEAM:] = blue, yellow
        self._seen.clear()
        return obs


def _stack(arrays: list[np.ndarray]) -> np.ndarray:
    """`np.stack` of equal-shaped arrays, about three times cheaper for small ones."""
    return np.concatenate(arrays).reshape(len(arrays), *arrays[0].shape)


def _checked(actions: object, team: Side, n: int) -> np.ndarray:
    arr = np.asarray(actions)
    if arr.shape != (n, ROBOTS_PER_TEAM, 2) or arr.dtype.kind not in "biuf":
        raise ValueError(
            f"{team} actions must be real numbers of shape ({n}, {ROBOTS_PER_TEAM}, 2), "
            f"got {arr.dtype} {arr.shape}"
        )
    return arr


def _frozen(ball, robots, obs, wheels, goal, term, trunc, restarted, events) -> BatchStep:
    ball.setflags(write=False)
    robots.setflags(write=False)
    return BatchStep(ball, robots, obs, wheels, goal, term, trunc, restarted, events)


@jit
def drive_batch(wheels, records, robot_rows, control_rows, anchors, turn, dv_max) -> None:
    """`physics.drive` for each match i: its (6, 2) wheels and its robots' x, y, theta, vx, vy
    read from its (bodies, STRIDE) records, into the same records and its (3, 6, 2) anchors."""
    robots = np.empty((len(robot_rows), 5))
    for i in range(len(wheels)):
        own = records[i]
        for k in range(len(robot_rows)):
            body = own[robot_rows[k]]
            robots[k, 0], robots[k, 1], robots[k, 2] = body[POS], body[POS + 1], body[ANG]
            robots[k, 3], robots[k, 4] = body[VEL], body[VEL + 1]
        drive(wheels[i], robots, turn, dv_max, own, control_rows, anchors[i])


_MODES = (Mode.RSOCCER, Mode.MATCH, Mode.OFFICIAL)  # `screen`'s mode numbers


@jit
def screen(
    ball, robots, live, judge, quiet, holder, toucher, armed, swapped, stuck, step_no, half,
    possession, limits, free_ball_steps, steps_per_half, mode,
) -> None:  # fmt: skip
    """Which live matches may see something happen this step (set in `judge`, which arrives
    with the matches that must be judged anyway): a possession change, a shot, a goal, a free
    ball or, in official mode, the half's end or the ball in a goal area; each test is the
    detector's or the rule's own, widened by _TOL where a last-bit difference of hypot could
    decide it. The others are `quiet`: their possession clock and free-ball counter advance
    here, as `Match._judge` would have advanced them."""
    radius, free_ball, half_length, goal_half, decel = (
        limits[0], limits[1], limits[2], limits[3], limits[4],
    )  # fmt: skip
    area_depth, area_half = limits[5], limits[6]
    for i in range(len(ball)):
        bx, by, vx, vy = ball[i, 0], ball[i, 1], ball[i, 2], ball[i, 3]
        check = judge[i]
        # possession (EventDetector._update_possession): the holder keeps the ball, or no
        # robot is near it; anything else may change who holds it
        keeps = False
        alone = True
        for r in range(robots.shape[1]):
            dist = math.hypot(robots[i, r, 0] - bx, robots[i, r, 1] - by)
            if r == holder[i] and dist < radius - _TOL:
                keeps = True
            if not dist > radius + _TOL:
                alone = False
        check = check or not (keeps or alone)
        speed = math.hypot(vx, vy)
        # a shot (EventDetector._check_shot) is possible where this cannot rule it out
        if armed[i] and toucher[i] >= 0 and speed >= free_ball - _TOL and vx != 0.0:
            sign = -1.0 if swapped[i] else 1.0
            if toucher[i] // ROBOTS_PER_TEAM != 0:
                sign = -sign
            t_line = (sign * half_length - bx) / vx
            target_y = by + vy * t_line
            reach = speed * speed / (2.0 * decel)
            if t_line > 0.0 and abs(target_y) < goal_half + _TOL and speed * t_line <= reach + _TOL:
                check = True
        check = check or abs(bx) > half_length  # a goal is possible
        counted = 0
        if mode != 0:  # match and official: the free-ball counter
            check = check or abs(speed - free_ball) <= _TOL  # the counter's own test, exactly
            counted = stuck[i] + 1 if speed <= free_ball else 0
            check = check or counted >= free_ball_steps
            if mode == 2:
                check = check or (step_no[i] == steps_per_half and half[i] == 1)
                outside = abs(bx) < half_length - area_depth or abs(by) > area_half
                check = check or not outside
        check = check and live[i]
        judge[i] = check
        quiet[i] = live[i] and not check
        if quiet[i]:  # a quiet step's effects: the possession clock, the free-ball counter
            if holder[i] >= 0:
                possession[i, holder[i] // ROBOTS_PER_TEAM] += 1
            if mode != 0:
                stuck[i] = counted
