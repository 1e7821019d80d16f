"""The scripted team for many matches at once: `ScriptedBatch` holds each match's memory (roles,
aim, kickoff wall, stuck guards) as arrays, one row per match, and plays a step of all of them
in numpy: the decisions of `team.ScriptedTeam.act`, bit for bit (tests/agents/
test_scripted_batch.py plays matches both ways and compares every action).

A step costs about 0.8 ms whatever the batch, plus 14 us a match: against `act`'s 45 us a match,
it pays from about 30 matches on (`team.BATCH_MIN_ROWS`), and is 2.2 times as fast at 128.

Each robot's behaviour is worked out for every row and the branch each row takes is picked
with masks: the three robots' plans end in one of `batch_control`'s drive requests (go to a
point, arrive along a heading, turn, spin), and every pushing of the ball (the keeper's
clearance, the attack, the defender's interception) is one `_push_ball` over all robots.
"""

from __future__ import annotations

import math

import numpy as np

from agents.scripted import batch_control as bc
from agents.scripted import control, kickoff, roles
from agents.scripted.batch_control import POINT, POSE, SPIN, TURN, Array
from agents.scripted.geometry import DT_S, GOAL_HALF_WIDTH_M, HALF_LENGTH_M, MAX_SPEED_MPS

COLUMNS = np.arange(3)
# a drive request per robot: kind, tx, ty, slow radius, heading, spin direction
Request = tuple[Array, Array, Array, Array, Array, Array]


class ScriptedBatch:
    """The memory of `n` scripted teams in lockstep matches (row i plays match i).

    `act(robots, ball, step)` plays one step of every row. A row starts afresh when
    `reset(rows)` says so, or by itself when its step is not after the last one it saw (a new
    match in that row), as `ScriptedTeam.act` does.
    """

    def __init__(self, n: int, *, switch_margin_m: float = roles.SWITCH_MARGIN_M) -> None:
        if n < 0:
            raise ValueError(f"a batch cannot have {n} rows")
        self.switch_margin_m = float(switch_margin_m)
        window = control.GUARD_WINDOW
        self.attacker = np.full(n, 2, dtype=np.int64)  # robot 1 or 2; the other defends
        self.aim_y = np.zeros(n)
        self.last_step = np.full(n, -1, dtype=np.int64)
        self.wall_steps = np.full(n, -1, dtype=np.int64)  # `KickoffWall.steps`
        self.wall_whistle = np.zeros(n, dtype=np.int64)
        self.wall_placed = np.zeros(n, dtype=bool)
        # the stuck guards: the last `window` poses and efforts, oldest first, of which the
        # last `guard_count` are filled since the guard was last cleared
        self.guard_poses = np.zeros((n, 3, window, 3))
        self.guard_efforts = np.zeros((n, 3, window))
        self.guard_count = np.zeros((n, 3), dtype=np.int64)
        self.escape_left = np.zeros((n, 3), dtype=np.int64)
        self.escape = np.zeros((n, 3, 2))

    def __len__(self) -> int:
        return len(self.attacker)

    def reset(self, rows: Array | slice | list[int] | None = None) -> None:
        """Start new matches in `rows` (indices or a mask; all rows when None)."""
        rows = slice(None) if rows is None else rows
        self.attacker[rows] = 2
        self.aim_y[rows] = 0.0
        self.last_step[rows] = -1
        self.wall_steps[rows] = -1
        self.wall_whistle[rows] = 0
        self.wall_placed[rows] = False
        self.guard_count[rows] = 0
        self.escape_left[rows] = 0
        self.escape[rows] = 0.0

    def act(self, robots: Array, ball: Array, step: Array) -> Array:
        """(n, 3, 2) float32 wheels from (n, 6, 6) robots and (n, 4) balls in each team's frame
        (`TeamObservation.state`: own robots first) and the (n,) steps of the matches."""
        robots = np.asarray(robots, dtype=np.float64)
        ball = np.asarray(ball, dtype=np.float64)
        step = np.asarray(step, dtype=np.int64)
        n = len(self)
        if robots.shape != (n, 6, 6) or ball.shape != (n, 4) or step.shape != (n,):
            raise ValueError(
                f"a batch of {n} takes robots (n, 6, 6), ball (n, 4) and step (n,), got "
                f"{robots.shape}, {ball.shape} and {step.shape}"
            )
        self.reset(step <= self.last_step)
        self.last_step[:] = step
        with np.errstate(all="ignore"):  # both sides of every branch are computed
            left, right = self._step(robots, ball)
            out = bc.clamp(np.stack([left, right], axis=-1), -1.0, 1.0)
            # as np.clip(np.nan_to_num(float32)) (team._bounded): the rounding is monotonic
            return np.where(np.isnan(out), 0.0, out).astype(np.float32)

    def _step(self, robots: Array, ball: Array) -> tuple[Array, Array]:
        """`ScriptedTeam.act` before the bounding: every row's left and right wheels, (n, 3)."""
        own = robots[:, :3]
        bx, by = ball[:, 0], ball[:, 1]
        speed = bc.hypot(ball[:, 2], ball[:, 3])
        # robot to ball, all six: hypot(a, b) == hypot(-a, -b), so one serves every use
        reach = bc.hypot(robots[..., 0] - bx[:, None], robots[..., 1] - by[:, None])
        self.aim_y = _choose_aim(ball, robots[:, 3:], self.aim_y)
        self._assign_roles(own, ball)
        wall = self._update_wall(robots, ball, speed, reach)
        request = self._plan(own, ball, speed, reach, wall)
        left, right = bc.drive(own, *request)
        enabled = np.where(
            COLUMNS == 0, (bx > 0.0)[:, None], ~((reach[:, :3] < 0.15) & (bx < -0.45)[:, None])
        )
        return self._guard(own, enabled, left, right)

    def _assign_roles(self, own: Array, ball: Array) -> None:
        """`ScriptedTeam._assign_roles`: `roles.line_up_cost` of robots 1 and 2."""
        bx, by = ball[:, 0], ball[:, 1]
        ux, uy = bc.unit(HALF_LENGTH_M - bx, self.aim_y - by)
        rx, ry = own[:, 1:, 0], own[:, 1:, 1]
        s, _ = bc.to_local(rx, ry, bx[:, None], by[:, None], ux[:, None], uy[:, None])
        qx, qy = bc.from_local(-roles.BEHIND_M, 0.0, bx, by, ux, uy)
        detour = np.where(s < -0.03, 0.0, 0.15 + 0.5 * s)
        cost = bc.hypot(qx[:, None] - rx, qy[:, None] - ry) + detour
        first = self.attacker == 1
        cost_att = np.where(first, cost[:, 0], cost[:, 1])
        cost_dfd = np.where(first, cost[:, 1], cost[:, 0])
        self.attacker = np.where(
            cost_dfd + self.switch_margin_m < cost_att, 3 - self.attacker, self.attacker
        )

    def _update_wall(self, robots: Array, ball: Array, speed: Array, reach: Array) -> Array:
        """`KickoffWall.update`; whether each row's wall stands."""
        bx, by = ball[:, 0], ball[:, 1]
        spot = ~((bc.hypot(bx, by) > kickoff.CENTRE_M) | (speed > kickoff.STILL_MPS))
        near = reach < kickoff.KICKER_M
        ours, theirs = near[:, :3].any(axis=1), near[:, 3:].any(axis=1)
        placement = spot & (ours != theirs)
        fresh = placement & ~self.wall_placed
        running = ~fresh & (self.wall_steps >= 0)
        self.wall_placed = placement
        if not (bc.any_of(fresh) or bc.any_of(running)):  # no wall and none to put up
            return running
        them = placement & theirs
        steps = np.where(fresh, np.where(them, 0, -1), self.wall_steps)
        steps = np.where(running, np.where(them, 0, steps + 1), steps)
        whistle = np.where(fresh, 0, self.wall_whistle + running)
        # KickoffWall._over, on the updated clocks
        opp, dist = robots[:, 3:], reach[:, 3:]
        dx, dy = bx[:, None] - opp[..., 0], by[:, None] - opp[..., 1]
        approach = np.where(dist < 1e-9, 0.0, (opp[..., 3] * dx + opp[..., 4] * dy) / dist)
        coming = (approach > kickoff.APPROACH_MPS).any(axis=1)
        late = (whistle == kickoff.QUIET_STEPS) & (ball[:, 2] > kickoff.UNPLAYED_VX_MPS)
        over = (steps >= kickoff.WINDOW_STEPS) | (bx > kickoff.CLEARED_X_M)
        over |= np.where(whistle == kickoff.LOOK_STEPS, ~coming, late)
        self.wall_steps = np.where(running & over, -1, steps)
        self.wall_whistle = whistle
        return self.wall_steps >= 0

    def _plan(self, own: Array, ball: Array, speed: Array, reach: Array, wall: Array) -> Request:
        """`ScriptedTeam.plan` as drive requests: each robot's own behaviour, or the pushing of
        the ball where the keeper clears, the attacker attacks or the defender intercepts."""
        bx, by = ball[:, 0], ball[:, 1]
        att = self.attacker[:, None]
        is_att, is_keeper = att == COLUMNS, COLUMNS == 0
        wall = wall[:, None] & ~is_keeper
        side = np.where(by >= 0.0, 1.0, -1.0)
        push_tx = np.where(is_keeper, -0.3, np.where(is_att, HALF_LENGTH_M + 0.05, HALF_LENGTH_M))
        push_ty = np.where(
            is_keeper,
            (side * 0.6)[:, None],
            np.where(is_att, self.aim_y[:, None], bc.clamp(by, -0.3, 0.3)[:, None]),
        )
        pushed = _push_ball(own, ball, speed, push_tx, push_ty, is_keeper)
        keeper, clears = _goalkeeper(own[:, 0], ball, speed, reach[:, 0])
        defender, intercepts = _defender(own, ball, reach[:, :3])
        waits = bc.in_goal_area(bx, by, margin=0.05)[:, None]
        attacker = (POINT, -0.40, (side * 0.35)[:, None], 0.08, 0.0, 0.0)
        walled = bc.any_of(wall)
        use_push = np.where(is_att, ~waits, intercepts)
        use_push = np.where(is_keeper, clears[:, None], use_push & ~wall if walled else use_push)
        out = []
        for k, d, a, p in zip(keeper, defender, attacker, pushed, strict=True):
            out.append(np.where(use_push, p, np.where(is_keeper, _col(k), np.where(is_att, a, d))))
        if walled:  # the other team's kickoff: the field players' wall, where it stands
            out = [
                np.where(wall, w, o) for w, o in zip(_wall(own, self.wall_steps), out, strict=True)
            ]
        return tuple(out)

    def _guard(self, own: Array, enabled: Array, left: Array, right: Array) -> tuple[Array, Array]:
        """`StuckGuard.filter` of every robot's command."""
        window = control.GUARD_WINDOW
        escaping = enabled & (self.escape_left > 0)
        adding = enabled & ~escaping
        self.escape_left = np.where(enabled, self.escape_left - escaping, 0)
        self.guard_count = np.where(enabled, self.guard_count, 0)
        pose, effort = own[..., :3], 0.5 * (left + right)
        poses = np.concatenate([self.guard_poses[:, :, 1:], pose[:, :, None]], axis=2)
        efforts = np.concatenate([self.guard_efforts[:, :, 1:], effort[:, :, None]], axis=2)
        self.guard_poses = np.where(adding[..., None, None], poses, self.guard_poses)
        self.guard_efforts = np.where(adding[..., None], efforts, self.guard_efforts)
        self.guard_count = np.minimum(self.guard_count + adding, window)
        full = adding & (self.guard_count >= window)
        trigger = np.zeros_like(full)
        if bc.any_of(full):
            # added up oldest first, one after another, like `control.left_sum`
            effort = np.add.accumulate(self.guard_efforts, axis=2)[..., -1] / window
            x0, y0, th0 = (self.guard_poses[:, :, 0, k] for k in range(3))
            moved = bc.hypot(own[..., 0] - x0, own[..., 1] - y0)
            expected = abs(effort) * MAX_SPEED_MPS * window * DT_S
            free = bc.pmax(control.GUARD_MIN_MOVE_M, control.GUARD_MIN_SHARE * expected)
            trigger = full & ~((abs(effort) < 0.25) | (moved > free))
            if bc.any_of(trigger):
                back = -np.copysign(0.8, effort)
                turn = np.where(bc.wrap(own[..., 2] - th0) >= 0, 0.35, -0.35)
                escape = np.stack(bc.wheels(back, turn), axis=-1)
                self.escape = np.where(trigger[..., None], escape, self.escape)
                self.escape_left = np.where(trigger, control.GUARD_ESCAPE_STEPS, self.escape_left)
                self.guard_count = np.where(trigger, 0, self.guard_count)
        backing = escaping | trigger
        return np.where(backing, self.escape[..., 0], left), np.where(
            backing, self.escape[..., 1], right
        )


def _col(value: Array | float) -> Array | float:
    """A per-match (n,) value as a column against the (n, 3) robots."""
    return value[:, None] if isinstance(value, np.ndarray) and value.ndim == 1 else value


def _choose_aim(ball: Array, opponents: Array, previous: Array) -> Array:
    """`roles.choose_aim`: the candidates' lanes from the ball, against each opponent."""
    aim = np.asarray(roles.AIM_YS_M)
    bx, by = ball[:, 0, None, None], ball[:, 1, None, None]
    ox, oy = opponents[..., 0, None], opponents[..., 1, None]  # (n, opponent, aim)
    gap = bc.segment_distance(ox, oy, bx, by, HALF_LENGTH_M, aim[None, None, :]).min(axis=1)
    bonus = np.where(previous[:, None] == aim, 0.02, 0.0)
    score = bc.pmin(gap, 0.15) + bonus - 0.05 * abs(aim)
    # the first best (a later candidate must score strictly higher); every score is > -1
    return aim[score.argmax(axis=1)]


def _along_wall(bx: Array, by: Array, ux: Array, uy: Array, keeper: Array):
    """`roles.along_wall`."""
    near_wall = ~((bx > roles.WALL_PUSH_MAX_X_M) | (abs(by) < roles.WALL_BALL_Y_M))
    if not bc.any_of(near_wall):
        return ux, uy
    ix, iy = bc.from_local(-roles.BEHIND_M, 0.0, bx, by, ux, uy)
    cx, cy = bc.place(ix, iy, keeper)
    out_of_reach = ~(bc.hypot(cx - ix, cy - iy) < 0.01)
    vx, vy = bc.unit(bx - cx, by - cy)
    take = near_wall & out_of_reach & (vx > 0.3) & (vx * ux + vy * uy > 0.5)
    return np.where(take, vx, ux), np.where(take, vy, uy)


def _push_ball(own: Array, ball: Array, speed: Array, tx: Array, ty: Array, keeper: Array):
    """`roles.push_ball` of every robot toward its (tx, ty), as a drive request."""
    rx, ry = own[..., 0], own[..., 1]
    bx, by = bc.intercept_point(ball, speed[:, None], rx, ry)
    ux, uy = bc.unit(tx - bx, ty - by)
    ux, uy = _along_wall(bx, by, ux, uy, keeper)
    s, p = bc.to_local(rx, ry, bx, by, ux, uy)
    lined_up = (s > -0.2) & (s < -0.03) & (abs(p) < 0.3 * -s + 0.012)
    ax, ay = bc.from_local(0.15, 0.0, bx, by, ux, uy)
    wx, wy = bc.place(*bc.from_local(-roles.BEHIND_M, 0.0, bx, by, ux, uy), keeper)
    heading = bc.atan2(uy, ux)
    behind = (s < -0.04) & (bc.segment_distance(bx, by, rx, ry, wx, wy) > 0.07)
    # beside or ahead of the ball: round it on the robot's own side
    side = np.where(p >= 0.0, 1.0, -1.0)
    gx, gy = bc.from_local(-roles.BEHIND_M, side * roles.CLEARANCE_M, bx, by, ux, uy)
    clips = bc.segment_distance(bx, by, rx, ry, gx, gy) < 0.08
    cx, cy = bc.from_local(bc.pmax(s, -0.02), side * (roles.CLEARANCE_M + 0.04), bx, by, ux, uy)
    gx, gy = bc.place(np.where(clips, cx, gx), np.where(clips, cy, gy), keeper)
    kind = np.where(lined_up, POINT, np.where(behind, POSE, POINT))
    tx = np.where(lined_up, ax, np.where(behind, wx, gx))
    ty = np.where(lined_up, ay, np.where(behind, wy, gy))
    return kind, tx, ty, np.where(lined_up, 1e-3, 0.04), heading, 0.0


def _goalkeeper(keeper: Array, ball: Array, speed: Array, reach: Array):
    """`roles.goalkeeper` of the (n, 6) keepers: its request, and where it clears the ball
    (`push_ball` toward the side)."""
    rx, ry = keeper[:, 0], keeper[:, 1]
    bx, by = ball[:, 0], ball[:, 1]
    dx, dy = bx - rx, by - ry
    spins = (dx > 0.02) & (reach < 0.075) & (abs(dy) > 0.015)
    slow = (speed < 0.25) | (ball[:, 2] > 0.0)
    behind_line = (bx < roles.KEEPER_X_M + 0.02) & (abs(by) < GOAL_HALF_WIDTH_M + 0.03)
    clears = ~spins & (behind_line | ((dx > -0.01) & bc.in_goal_area(bx, by) & slow))
    # roles.keeper_target_y
    y, crosses = bc.crossing_y(ball, speed, roles.KEEPER_X_M + roles.ROBOT_HALF_M)
    y = np.where(~crosses | (abs(y) > GOAL_HALF_WIDTH_M + 0.15), by, y)
    ty = bc.clamp(y, -roles.KEEPER_MAX_Y_M, roles.KEEPER_MAX_Y_M)
    on_line = (abs(ty - ry) < 0.02) & (abs(rx - roles.KEEPER_X_M) < 0.03)
    kind = np.where(spins, SPIN, np.where(on_line, TURN, POINT))
    return (kind, roles.KEEPER_X_M, ty, 0.05, math.pi / 2, -dy), clears


def _defender(own: Array, ball: Array, reach: Array):
    """`roles.defender` (not intercepting) of every robot, and whether it would intercept
    (`ScriptedTeam._defender_intercepts`)."""
    rx, ry = own[..., 0], own[..., 1]
    bx, by = ball[:, 0], ball[:, 1]
    gx, gy = -HALF_LENGTH_M, 0.0
    dist = bc.hypot(bx - gx, by - gy)  # unit()'s norm too
    small = dist < 1e-9
    ux, uy = np.where(small, 1.0, (bx - gx) / dist), np.where(small, 0.0, (by - gy) / dist)
    d = bc.pmin(0.35, 0.6 * dist)
    px, py = gx + ux * d, gy + uy * d
    px = bc.clamp(px, -0.55, bc.pmax(-0.55, bx - 0.15))
    px, py = bc.clamp_to_field(px, py)
    px, py = px[:, None], py[:, None]
    there = bc.hypot(px - rx, py - ry) < 0.03
    heading = bc.atan2(by[:, None] - ry, bx[:, None] - rx)
    request = (np.where(there, TURN, POINT), px, py, 0.08, heading, 0.0)
    free = ~((bx > 0.0) | bc.in_goal_area(bx, by, margin=0.0))[:, None]
    intercepts = free & (rx < bx[:, None] - 0.03) & (reach < 0.4)
    return request, intercepts


def _wall(own: Array, steps: Array) -> Request:
    """`KickoffWall.plan` of robots 1 and 2 (and, unused, the keeper as robot 2)."""
    rx, ry = own[..., 0], own[..., 1]
    ty = np.where(COLUMNS == 1, kickoff.WALL_Y_M, -kickoff.WALL_Y_M)
    placed = (abs(ry - ty) < 0.015) & (abs(rx - kickoff.WALL_X_M) < 0.03)
    back = placed | (steps > kickoff.SET_STEPS)[:, None]
    tx = np.where(back, rx + 0.5, kickoff.WALL_X_M)
    return np.where(back, POINT, POSE), tx, ty, 1e-3, 0.0, 0.0
