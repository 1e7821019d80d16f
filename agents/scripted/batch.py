"""The scripted team for many matches at once: `ScriptedBatch` holds each match's memory (roles,
aim, kickoff wall, stuck guards) as arrays, one row per match, and plays a step of all of them
in numpy: the decisions of `team.ScriptedTeam.act`, bit for bit (tests/agents/
test_scripted_batch.py plays matches both ways and compares every action).

A step costs about 0.65 ms for one match, 0.85 ms for 10 and 2.1 ms for 128 (0.75 ms plus
10 us a match from a few dozen on): against `act`'s 40 us a match, it pays from 26 matches on
(`team.BATCH_MIN_ROWS`), and is 2.4 times as fast at 128 (bench/scripted_batch.py).

Each robot's behaviour is worked out for every row and the branch each row takes is picked
with masks: the three robots' plans end in one of `batch_control`'s drive requests (go to a
point, arrive along a heading, turn, spin), and every pushing of the ball (the keeper's
clearance, the attack, the defender's interception) is one `_push_ball` over all robots.
Nearly all of a small batch's cost is numpy's per call, some 0.5 us on contiguous operands of
the same shape and twice that on strided or broadcast ones: so a step works on contiguous
(n, 3) columns (the ball too is spread against every robot), stacks what shares its
operations (x with y, the four waypoints of a push), assembles the requests in place, and
computes a branch that rows seldom take only when one does.
"""

from __future__ import annotations

import math

import numpy as np

from agents.scripted import batch_control as bc
from agents.scripted import control, kickoff, roles
from agents.scripted.batch_control import POINT, POSE, SPIN, TURN, Array
from agents.scripted.geometry import DT_S, GOAL_HALF_WIDTH_M, HALF_LENGTH_M, MAX_SPEED_MPS

COLUMNS = np.arange(3)
KEEPER = COLUMNS == 0
AIMS = np.array(roles.AIM_YS_M)
AIM_PENALTIES = 0.05 * abs(AIMS)  # choose_aim's 0.05 * abs(y) of each candidate
AIM_BONUSES = np.where(np.eye(len(AIMS), dtype=bool), 0.02, 0.0)  # row k: the last aim was k
START_AIM = roles.AIM_YS_M.index(0.0)  # ScriptedTeam.reset's aim_y
# the guards' ring slots oldest first, by the oldest
RING_ORDER = (
    np.arange(control.GUARD_WINDOW)[None, :] + np.arange(control.GUARD_WINDOW)[:, None]
) % control.GUARD_WINDOW
# push_ball's target x of each robot, by the attacker (row 1: robot 1 attacks; row 0 unused)
PUSH_TX = np.array(
    [
        [-0.3, HALF_LENGTH_M, HALF_LENGTH_M],
        [-0.3, HALF_LENGTH_M + 0.05, HALF_LENGTH_M],
        [-0.3, HALF_LENGTH_M, HALF_LENGTH_M + 0.05],
    ]
)
# push_ball's waypoints off the ball, in its frame (along the push, to its left): through the
# ball, behind it, round it (side * CLEARANCE_M) and wider round it when the way clips the ball
ALONG = np.array([0.15, -roles.BEHIND_M, -roles.BEHIND_M])[:, None, None]
LEFT_OF = np.array([roles.CLEARANCE_M, roles.CLEARANCE_M + 0.04])[:, None, None]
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
        self.aim = np.full(n, START_AIM, dtype=np.int64)  # index into roles.AIM_YS_M
        self.aim_y = AIMS[self.aim]
        self.last_step = np.full(n, -1, dtype=np.int64)
        self.wall_steps = np.full(n, -1, dtype=np.int64)  # `KickoffWall.steps`
        self.wall_whistle = np.zeros(n, dtype=np.int64)
        self.wall_placed = np.zeros(n, dtype=bool)
        # the stuck guards: the (x, y, theta) poses and the efforts of the last `window` steps
        # in a ring (the step's slot is `guard_step % window`), of which each robot's last
        # `guard_count` are its own. A guard that is not adding is empty (cleared, or escaping
        # after a clear), so the entries a robot holds are those of its last steps, all alike
        self.guard_poses = np.zeros((window, 3, n, 3))
        self.guard_efforts = np.zeros((window, n, 3))
        self.guard_count = np.zeros((n, 3), dtype=np.int64)
        self.guard_step = 0
        self.escape_left = np.zeros((n, 3), dtype=np.int64)
        self.escape = np.zeros((n, 3, 2))

    def __len__(self) -> int:
        return len(self.attacker)

    def reset(self, rows: Array | slice | list[int] | None = None) -> None:
        """Start new matches in `rows` (indices or a mask; all rows when None)."""
        rows = slice(None) if rows is None else rows
        self.attacker[rows] = 2
        self.aim[rows] = START_AIM
        self.aim_y[rows] = AIMS[START_AIM]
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
        fresh = step <= self.last_step
        if bc.any_of(fresh):
            self.reset(fresh)
        self.last_step[:] = step
        out = np.empty((n, 3, 2))
        with np.errstate(all="ignore"):  # both sides of every branch are computed
            out[..., 0], out[..., 1] = self._step(robots, ball)
        # as np.clip(np.nan_to_num(float32)) (team._bounded): the rounding is monotonic, and
        # NaN goes through the clamp
        out = bc.clamp(out, -1.0, 1.0)
        np.copyto(out, 0.0, where=np.isnan(out))
        return out.astype(np.float32)

    def _step(self, robots: Array, ball: Array) -> tuple[Array, Array]:
        """`ScriptedTeam.act` before the bounding: every row's left and right wheels, (n, 3)."""
        n = len(self)
        # contiguous columns (numpy's cost per call doubles on strided or broadcast operands):
        # (6, 2, n, 3) robots [x, y, theta, vx, vy, omega] of each team, own first; (5, n)
        # balls [x, y, vx, vy, speed], and the same against every robot, (5, n, 3)
        cols = robots.reshape(n, 2, 3, 6).transpose(3, 1, 0, 2).copy()
        own = cols[:, 0]
        rows = np.empty((5, n))  # x, y, vx, vy, speed
        rows[:4] = ball.T
        # hypot(x, y) and hypot(vx, vy) of the ball at once
        centre, rows[4] = bc.hypot(rows[0:4:2], rows[1:4:2])
        speed = rows[4]
        at = np.empty((5, n, 3))
        at[...] = rows[:, :, None]
        # own robot to ball: hypot(a, b) == hypot(-a, -b), so one serves every use
        reach = bc.hypot(own[0] - at[0], own[1] - at[1])
        self.aim = _choose_aim(rows, cols[:2, 1], self.aim)
        self.aim_y = AIMS[self.aim]
        self._assign_roles(own, rows, at)
        wall = self._update_wall(cols, rows, at, centre, speed, reach)
        left, right = bc.drive(own, *self._plan(own, rows, at, speed, reach, wall))
        enabled = ~((reach < 0.15) & (at[0] < -0.45))
        enabled[:, 0] = rows[0] > 0.0
        return self._guard(own, enabled, left, right)

    def _assign_roles(self, own: Array, ball: Array, at: Array) -> None:
        """`ScriptedTeam._assign_roles`: `roles.line_up_cost` of robots 1 and 2 (and, unused,
        of the keeper), from the (5, n) ball and the same against each robot."""
        bx, by = at[0], at[1]
        ux, uy = bc.unit(HALF_LENGTH_M - ball[0], self.aim_y - ball[1])
        qx, qy = bc.from_local(-roles.BEHIND_M, 0.0, ball[0], ball[1], ux, uy)
        per_robot = np.empty((4, *bx.shape))  # the same against each robot
        per_robot[...] = np.array([ux, uy, qx, qy])[:, :, None]
        ux, uy, qx, qy = per_robot
        s = (own[0] - bx) * ux + (own[1] - by) * uy
        detour = np.where(s < -0.03, 0.0, 0.15 + 0.5 * s)
        cost = bc.hypot(qx - own[0], qy - own[1]) + detour
        second = self.attacker == 2
        cost_att = np.where(second, cost[:, 2], cost[:, 1])
        cost_dfd = np.where(second, cost[:, 1], cost[:, 2])
        self.attacker = np.where(
            cost_dfd + self.switch_margin_m < cost_att, 3 - self.attacker, self.attacker
        )

    def _update_wall(
        self, cols: Array, ball: Array, at: Array, centre: Array, speed: Array, reach: Array
    ) -> Array:
        """`KickoffWall.update`; whether each row's wall stands (`reach`: the own robots')."""
        spot = ~((centre > kickoff.CENTRE_M) | (speed > kickoff.STILL_MPS))
        standing = self.wall_steps >= 0
        if not (bc.any_of(spot) or bc.any_of(standing)):  # no wall and none to put up
            self.wall_placed = spot
            return standing
        bx = ball[0]
        opp = cols[:, 1]
        opp_reach = bc.hypot(opp[0] - at[0], opp[1] - at[1])
        ours = (reach < kickoff.KICKER_M).any(axis=1)
        theirs = (opp_reach < kickoff.KICKER_M).any(axis=1)
        placement = spot & (ours != theirs)
        fresh = placement & ~self.wall_placed
        running = ~fresh & standing
        self.wall_placed = placement
        if not (bc.any_of(fresh) or bc.any_of(running)):
            return running
        them = placement & theirs
        steps = np.where(fresh, np.where(them, 0, -1), self.wall_steps)
        steps = np.where(running, np.where(them, 0, steps + 1), steps)
        whistle = np.where(fresh, 0, self.wall_whistle + running)
        # KickoffWall._over, on the updated clocks
        dx, dy = at[0] - opp[0], at[1] - opp[1]
        approach = np.where(opp_reach < 1e-9, 0.0, (opp[3] * dx + opp[4] * dy) / opp_reach)
        coming = (approach > kickoff.APPROACH_MPS).any(axis=1)
        late = (whistle == kickoff.QUIET_STEPS) & (ball[2] > kickoff.UNPLAYED_VX_MPS)
        over = (steps >= kickoff.WINDOW_STEPS) | (bx > kickoff.CLEARED_X_M)
        over |= np.where(whistle == kickoff.LOOK_STEPS, ~coming, late)
        self.wall_steps = np.where(running & over, -1, steps)
        self.wall_whistle = whistle
        return self.wall_steps >= 0

    def _plan(
        self, own: Array, ball: Array, at: Array, speed: Array, reach: Array, wall: Array
    ) -> Request:
        """`ScriptedTeam.plan` as drive requests: the defender's behaviour, overwritten by the
        attacker's wait where it attacks, the keeper's in column 0, the pushing of the ball
        where the keeper clears, the attacker attacks or the defender intercepts, and the
        kickoff wall where it stands."""
        bx, by = ball[0], ball[1]
        is_att = self.attacker[:, None] == COLUMNS
        side = np.where(by >= 0.0, 1.0, -1.0)
        (keeper_kind, keeper_ty, spin_dir), clears = _goalkeeper(own[:, :, 0], ball, speed, reach)
        target = np.empty((2, *reach.shape))  # push_ball's (tx, ty) of each robot
        target[0] = PUSH_TX[self.attacker]
        target[1, :, 0] = side * 0.6
        target[1, :, 1:] = bc.clamp(by, -0.3, 0.3)[:, None]
        np.copyto(target[1], self.aim_y[:, None], where=is_att)
        pushed = _push_ball(own, at, reach, target, keeper=bc.any_of(clears))
        request, intercepts = _defender(own, ball, at, reach)
        kind, tx, ty, slow, heading = request
        # the attacker waits outside the goal area while the keeper has the ball there
        waits = bc.in_goal_area(bx, by, margin=0.05)[:, None]
        # (its slow radius is the defender's 0.08 m; a POINT request has no heading)
        for field, value in zip(request, (POINT, -0.40, (side * 0.35)[:, None]), strict=False):
            np.copyto(field, value, where=is_att)
        kind[:, 0], tx[:, 0], ty[:, 0] = keeper_kind, roles.KEEPER_X_M, keeper_ty
        slow[:, 0], heading[:, 0] = 0.05, math.pi / 2
        use_push = np.where(is_att, ~waits, intercepts)
        use_push[:, 0] = clears
        for field, value in zip(request, pushed, strict=True):
            np.copyto(field, value, where=use_push)
        if bc.any_of(wall):  # the other team's kickoff: the field players' wall, where it stands
            walled = wall[:, None] & ~KEEPER
            for field, value in zip(request, _wall(own, self.wall_steps), strict=True):
                np.copyto(field, value, where=walled)
        return kind, tx, ty, slow, heading, spin_dir[:, None]

    def _guard(self, own: Array, enabled: Array, left: Array, right: Array) -> tuple[Array, Array]:
        """`StuckGuard.filter` of every robot's command."""
        window = control.GUARD_WINDOW
        escaping = enabled & (self.escape_left > 0)
        adding = enabled & ~escaping
        self.escape_left = np.where(enabled, self.escape_left - escaping, 0)
        # every robot writes its slot; only those adding count it (the others hold nothing)
        slot = self.guard_step % window
        self.guard_step += 1
        self.guard_poses[slot] = own[:3]
        self.guard_efforts[slot] = 0.5 * (left + right)
        self.guard_count = np.where(adding, np.minimum(self.guard_count + 1, window), 0)
        full = self.guard_count >= window
        trigger = full
        if bc.any_of(full):
            oldest = (slot + 1) % window
            # added up oldest first, one after another, like `control.left_sum`
            efforts = self.guard_efforts[RING_ORDER[oldest]]
            effort = np.add.accumulate(efforts, axis=0)[-1] / window
            x0, y0, th0 = self.guard_poses[oldest]
            moved = bc.hypot(own[0] - x0, own[1] - y0)
            expected = abs(effort) * MAX_SPEED_MPS * window * DT_S
            free = bc.pmax(control.GUARD_MIN_MOVE_M, control.GUARD_MIN_SHARE * expected)
            trigger = full & ~((abs(effort) < 0.25) | (moved > free))
            if bc.any_of(trigger):
                back = -np.copysign(0.8, effort)
                turn = np.where(bc.wrap(own[2] - th0) >= 0, 0.35, -0.35)
                escape = np.stack(bc.wheels(back, turn), axis=-1)
                self.escape = np.where(trigger[..., None], escape, self.escape)
                self.escape_left = np.where(trigger, control.GUARD_ESCAPE_STEPS, self.escape_left)
                self.guard_count = np.where(trigger, 0, self.guard_count)
        backing = escaping | trigger
        if not bc.any_of(backing):
            return left, right
        return np.where(backing, self.escape[..., 0], left), np.where(
            backing, self.escape[..., 1], right
        )


def _choose_aim(ball: Array, opponents: Array, previous: Array) -> Array:
    """`roles.choose_aim` as an index into `roles.AIM_YS_M`: the candidates' lanes from the
    (x, y, ...) rows of the ball, against each of the (2, n, 3) opponents."""
    bx, by = ball[0, :, None, None], ball[1, :, None, None]
    ox, oy = opponents[0, :, :, None], opponents[1, :, :, None]  # (n, opponent, aim)
    gap = bc.segment_distance(ox, oy, bx, by, HALF_LENGTH_M, AIMS).min(axis=1)
    score = bc.pmin(gap, 0.15) + AIM_BONUSES[previous] - AIM_PENALTIES
    # the first best (a later candidate must score strictly higher); every score is > -1
    return score.argmax(axis=1)


def _along_wall(at: Array, u: Array, *, keeper: bool) -> Array:
    """`roles.along_wall` of (2, n, 3) balls and directions."""
    bx, by = at
    near_wall = ~((bx > roles.WALL_PUSH_MAX_X_M) | (abs(by) < roles.WALL_BALL_Y_M))
    if not bc.any_of(near_wall):
        return u
    ideal = bc.from_local_points(-roles.BEHIND_M, 0.0, at, u)
    reachable = bc.place_points(ideal, keeper=keeper)
    gap = reachable - ideal
    out_of_reach = ~(bc.hypot(gap[0], gap[1]) < 0.01)
    v = bc.unit_points(at - reachable)
    take = near_wall & out_of_reach & (v[0] > 0.3) & (v[0] * u[0] + v[1] * u[1] > 0.5)
    return np.where(take, v, u)


def _push_ball(own: Array, ball: Array, reach: Array, target: Array, *, keeper: bool):
    """`roles.push_ball` of every robot toward its (2, n, 3) `target` (robot 0 as the keeper,
    where `keeper`), as a drive request: kind, tx, ty, slow radius and heading. `ball` is the
    (5, n, 3) ball [x, y, vx, vy, speed] against each robot, `reach` the robots' distances
    to it."""
    robots = own[:2]
    at = bc.intercept_point(ball, ball[4], robots, reach)
    u = _along_wall(at, bc.unit_points(target - at), keeper=keeper)
    # to_local: (dx ux + dy uy, dy ux - dx uy) of d = robot - ball
    d = robots - at
    along_u, across_u = d * u, d[::-1] * u
    s, p = along_u[0] + along_u[1], across_u[0] - across_u[1]
    lined_up = (s > -0.2) & (s < -0.03) & (abs(p) < 0.3 * -s + 0.012)
    # from_local of the four waypoints at once: through the ball, behind it, round it on the
    # robot's side (from_local(-BEHIND_M, side * CLEARANCE_M)) and, when the way there clips
    # the ball, wider round it (from_local(max(s, -0.02), side * (CLEARANCE_M + 0.04)))
    along = np.empty((4, *s.shape))
    along[:3] = ALONG
    bc.pmax(s, -0.02, out=along[3])
    left_of = np.zeros((4, *s.shape))
    left_of[2:] = np.where(p >= 0.0, LEFT_OF, -LEFT_OF)  # side * offset: side is +-1.0
    ways = bc.from_local_points(along, left_of, at[:, None], u[:, None])
    heading = bc.atan2(u[1], u[0])
    placed = bc.place_points(ways[:, 1:], keeper=keeper)  # all but the one through the ball
    # segment_distance from the ball to the ways to the placed point behind it and to the
    # unplaced one round it
    ends = np.empty((2, 2, *s.shape))
    ends[:, 0], ends[:, 1] = placed[:, 0], ways[:, 2]
    seg, off = ends - robots[:, None], (at - robots)[:, None]
    length2, dot = seg * seg, off * seg
    t = bc.clamp((dot[0] + dot[1]) / (length2[0] + length2[1]), 0.0, 1.0)
    point = length2[0] + length2[1] < 1e-12
    if bc.any_of(point):
        t = np.where(point, 0.0, t)
    miss = off - t * seg
    clearance = bc.hypot(miss[0], miss[1])
    behind = (s < -0.04) & (clearance[0] > 0.07)
    round_it = np.where(clearance[1] < 0.08, placed[:, 2], placed[:, 1])
    kind = np.where(behind & ~lined_up, POSE, POINT)
    way = np.where(lined_up, ways[:, 0], np.where(behind, placed[:, 0], round_it))
    return kind, way[0], way[1], np.where(lined_up, 1e-3, 0.04), heading


def _goalkeeper(keeper: Array, ball: Array, speed: Array, reach: Array):
    """`roles.goalkeeper` of the (6, n) keepers (columns): its request's kind, ty and spin
    direction, and where it clears the ball instead (`push_ball` toward the side)."""
    rx, ry = keeper[0], keeper[1]
    bx, by = ball[0], ball[1]
    dx, dy = bx - rx, by - ry
    spins = (dx > 0.02) & (reach[:, 0] < 0.075) & (abs(dy) > 0.015)
    slow = (speed < 0.25) | (ball[2] > 0.0)
    behind_line = (bx < roles.KEEPER_X_M + 0.02) & (abs(by) < GOAL_HALF_WIDTH_M + 0.03)
    clears = ~spins & (behind_line | ((dx > -0.01) & bc.in_goal_area(bx, by) & slow))
    # roles.keeper_target_y
    y, crosses = bc.crossing_y(ball, speed, roles.KEEPER_X_M + roles.ROBOT_HALF_M)
    y = np.where(~crosses | (abs(y) > GOAL_HALF_WIDTH_M + 0.15), by, y)
    ty = bc.clamp(y, -roles.KEEPER_MAX_Y_M, roles.KEEPER_MAX_Y_M)
    on_line = (abs(ty - ry) < 0.02) & (abs(rx - roles.KEEPER_X_M) < 0.03)
    kind = np.where(spins, SPIN, np.where(on_line, TURN, POINT))
    return (kind, ty, -dy), clears


def _defender(own: Array, ball: Array, at: Array, reach: Array):
    """`roles.defender` (not intercepting) of every robot as a drive request (kind, tx, ty,
    slow radius, heading: fresh (n, 3) arrays), and whether it would intercept
    (`ScriptedTeam._defender_intercepts`)."""
    rx, ry = own[0], own[1]
    bx, by = ball[0], ball[1]
    gx, gy = -HALF_LENGTH_M, 0.0
    dist = bc.hypot(bx - gx, by - gy)  # unit()'s norm too
    small = dist < 1e-9
    ux, uy = np.where(small, 1.0, (bx - gx) / dist), np.where(small, 0.0, (by - gy) / dist)
    d = bc.pmin(0.35, 0.6 * dist)
    px, py = gx + ux * d, gy + uy * d
    px = bc.clamp(px, -0.55, bc.pmax(-0.55, bx - 0.15))
    px, py = bc.clamp_to_field(px, py)
    tx, ty = np.empty(rx.shape), np.empty(rx.shape)
    tx[...], ty[...] = px[:, None], py[:, None]
    there = bc.hypot(tx - rx, ty - ry) < 0.03
    heading = bc.atan2(at[1] - ry, at[0] - rx)
    request = np.where(there, TURN, POINT), tx, ty, np.full(rx.shape, 0.08), heading
    free = ~((bx > 0.0) | bc.in_goal_area(bx, by, margin=0.0))[:, None]
    intercepts = free & (rx < at[0] - 0.03) & (reach < 0.4)
    return request, intercepts


def _wall(own: Array, steps: Array):
    """`KickoffWall.plan` of robots 1 and 2 (and, unused, the keeper as robot 2): kind, tx, ty,
    slow radius and heading."""
    rx, ry = own[0], own[1]
    ty = np.where(COLUMNS == 1, kickoff.WALL_Y_M, -kickoff.WALL_Y_M)
    placed = (abs(ry - ty) < 0.015) & (abs(rx - kickoff.WALL_X_M) < 0.03)
    back = placed | (steps > kickoff.SET_STEPS)[:, None]
    tx = np.where(back, rx + 0.5, kickoff.WALL_X_M)
    return np.where(back, POINT, POSE), tx, ty, 1e-3, 0.0
