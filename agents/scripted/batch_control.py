"""The scripted team's geometry and drive control over arrays, for `batch`: the helpers of
`geometry`, `control` and `roles`, one array element per robot (or per match).

Every function does, element by element, the floating-point operations of its scalar
counterpart in the same order, so that a batch of matches plays bit for bit like the same
matches played one at a time:

- a branch becomes a mask, and both sides are computed (warnings from the side not taken are
  silenced by the caller's `np.errstate`); a rare branch is computed only when a row takes it;
- Python's `min(a, b)`, `max(a, b)` and `clamp` become `np.minimum` and `np.maximum`, the
  same numbers but for NaNs (which a finite state never makes where a branch is taken: the
  scalar code would raise) and the sign of a zero in a tie (numpy keeps `b`, Python `a`):
  no tie here is between zeros of both signs that then reach an action (`wheels` with no room
  left gives -w and w whatever the sign of v; in `segment_distance` the sign of t = 0 only
  changes that of a zero that hypot drops);
- `math.hypot`, `math.atan2`, `math.cos` and `math.sin` are applied element by element:
  numpy's hypot differs from CPython's in the last bit for about 1 in 400 arguments, and its
  trigonometry may use SIMD code (SVML on AVX-512 machines) that is not the C library's.
  Arithmetic, `np.sqrt`, `np.mod` and `np.copysign` are IEEE-exact and match Python's.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from agents.scripted import control
from agents.scripted.geometry import (
    BALL_DECEL_MPS2,
    BALL_RADIUS_M,
    CORNER_SUM_M,
    GOAL_AREA_DEPTH_M,
    GOAL_AREA_HALF_WIDTH_M,
    GOAL_HALF_WIDTH_M,
    HALF_LENGTH_M,
    HALF_WIDTH_M,
    MAX_SPEED_MPS,
)

Array = np.ndarray
Pair = tuple[Array, Array]

HALF_PI = math.pi / 2
TWO_PI = 2.0 * math.pi

# a robot's drive request, resolved by `drive`: what `control`'s functions would be called with
POINT, POSE, TURN, SPIN = 0, 1, 2, 3


pmin, pmax = np.minimum, np.maximum  # Python's min and max of two (see above)


def any_of(mask: Array) -> bool:
    """`mask.any()`, at a third of its cost on a few elements."""
    return np.count_nonzero(mask) > 0


def clamp(value: Array, low: Array | float, high: Array | float) -> Array:
    """`geometry.clamp` (for low <= high)."""
    return np.minimum(np.maximum(value, low), high)


def _map2(fn: Callable[[float, float], float], a: Array, b: Array) -> Array:
    if a.shape != b.shape:
        a, b = np.broadcast_arrays(a, b)
    values = map(fn, a.ravel().tolist(), b.ravel().tolist())
    return np.fromiter(values, dtype=np.float64, count=a.size).reshape(a.shape)


def hypot(dx: Array, dy: Array) -> Array:
    """`math.hypot`, element by element."""
    return _map2(math.hypot, dx, dy)


def atan2(y: Array, x: Array) -> Array:
    """`math.atan2`, element by element."""
    return _map2(math.atan2, y, x)


def cos(a: Array) -> Array:
    return np.fromiter(map(math.cos, a.ravel().tolist()), np.float64, a.size).reshape(a.shape)


def sin(a: Array) -> Array:
    return np.fromiter(map(math.sin, a.ravel().tolist()), np.float64, a.size).reshape(a.shape)


def wrap(angle: Array) -> Array:
    """`geometry.wrap`: into [-pi, pi) (np.mod is Python's float %)."""
    return np.mod(angle + math.pi, TWO_PI) - math.pi


def unit(dx: Array, dy: Array) -> Pair:
    """`geometry.unit`."""
    norm = hypot(dx, dy)
    small = norm < 1e-9
    return np.where(small, 1.0, dx / norm), np.where(small, 0.0, dy / norm)


def to_local(px, py, ox, oy, ux, uy) -> Pair:
    """`geometry.to_local`."""
    dx, dy = px - ox, py - oy
    return dx * ux + dy * uy, dy * ux - dx * uy


def from_local(s, p, ox, oy, ux, uy) -> Pair:
    """`geometry.from_local`."""
    return ox + s * ux - p * uy, oy + s * uy + p * ux


def clamp_to_field(x: Array, y: Array, margin: float = 0.06) -> Pair:
    """`geometry.clamp_to_field`."""
    x = clamp(x, -HALF_LENGTH_M + margin, HALF_LENGTH_M - margin)
    y = clamp(y, -HALF_WIDTH_M + margin, HALF_WIDTH_M - margin)
    excess = abs(x) + abs(y) - (CORNER_SUM_M - margin * math.sqrt(2.0))
    over = excess > 0.0
    if not any_of(over):  # in a corner
        return x, y
    half = excess / 2.0
    return np.where(over, x - np.copysign(half, x), x), np.where(over, y - np.copysign(half, y), y)


def segment_distance(px, py, ax, ay, bx, by) -> Array:
    """`roles._segment_distance`: from point p to the segment a-b."""
    dx, dy = bx - ax, by - ay
    length2 = dx * dx + dy * dy
    t = clamp(((px - ax) * dx + (py - ay) * dy) / length2, 0.0, 1.0)
    t = np.where(length2 < 1e-12, 0.0, t)
    return hypot(px - ax - t * dx, py - ay - t * dy)


def in_goal_area(x: Array, y: Array, margin: float = 0.03) -> Array:
    """`roles.in_goal_area` of the point (x, y)."""
    return (x < -HALF_LENGTH_M + GOAL_AREA_DEPTH_M + margin) & (
        abs(y) < GOAL_AREA_HALF_WIDTH_M + margin
    )


def place(x: Array, y: Array, keeper: Array) -> Pair:
    """`roles.keeper_waypoint` where `keeper`, else `roles.field_waypoint`."""
    cx, cy = clamp_to_field(x, y)
    fx = np.where(in_goal_area(cx, cy, margin=0.06), -HALF_LENGTH_M + GOAL_AREA_DEPTH_M + 0.06, cx)
    in_goal = (x < -HALF_LENGTH_M + 0.06) & (abs(y) < GOAL_HALF_WIDTH_M - 0.045)
    kx = np.where(in_goal, pmax(x, -HALF_LENGTH_M - 0.04), cx)
    ky = np.where(in_goal, y, cy)
    return np.where(keeper, kx, fx), np.where(keeper, ky, cy)


def intercept_point(ball: Array, speed: Array, x: Array, y: Array) -> Pair:
    """`geometry.intercept_point` (with `predict_ball`): ball columns (n, 1) [x, y, vx, vy],
    `speed` its hypot(vx, vy), (x, y) the robots, (n, 3)."""
    bx, by, vx, vy = ball[:, 0:1], ball[:, 1:2], ball[:, 2:3], ball[:, 3:4]
    bx, by = np.broadcast_to(bx, x.shape), np.broadcast_to(by, x.shape)
    rolling = ~(speed < 1e-6)
    if not any_of(rolling):
        return bx, by
    ex, ey, stop_s = vx / speed, vy / speed, speed / BALL_DECEL_MPS2
    px, py = bx, by
    for _ in range(3):
        t = pmin(1.0, hypot(px - x, py - y) / 0.9)
        # ball_travel: t = min(t, speed / decel), then speed t - a t^2 / 2
        tt = pmin(t, stop_s)
        d = speed * tt - 0.5 * BALL_DECEL_MPS2 * tt * tt
        qx, qy = clamp_to_field(bx + ex * d, by + ey * d, BALL_RADIUS_M)
        moves = rolling & ~(t <= 0.0)
        px, py = np.where(moves, qx, bx), np.where(moves, qy, by)
    return px, py


def crossing_y(ball: Array, speed: Array, line_x: float) -> tuple[Array, Array]:
    """`geometry.crossing_y` for (n, 4) balls: (y, valid) where the scalar returns a number."""
    bx, by, vx, vy = ball[:, 0], ball[:, 1], ball[:, 2], ball[:, 3]
    valid = ~((speed < 1e-6) | ((line_x - bx) * vx <= 0.0))
    path = (line_x - bx) / vx * speed
    valid &= ~(path > speed * speed / (2.0 * BALL_DECEL_MPS2))
    y = by + vy / vx * (line_x - bx)
    wall = HALF_WIDTH_M - BALL_RADIUS_M
    y = np.where(abs(y) > wall, np.copysign(wall - 0.5 * (abs(y) - wall), y), y)
    return y, valid


def wheels(v: Array | float, w: Array) -> Pair:
    """`control.wheels`."""
    w = pmax(-1.0, pmin(1.0, w))
    room = 1.0 - abs(w)
    v = pmax(-room, pmin(room, v))
    return v - w, v + w


def turn_to(theta: Array, omega: Array, heading: Array) -> Pair:
    """`control.turn_to` (symmetric)."""
    err = wrap(heading - theta)
    err = np.where(abs(err) > HALF_PI, wrap(err + math.pi), err)
    return wheels(0.0, control.TURN_GAIN * err - control.TURN_DAMPING * omega)


def go_to_point(robot: Array, tx: Array, ty: Array, slow_radius_m: Array) -> Pair:
    """`control.go_to_point` at full speed, reversing allowed; `robot` (..., 6)."""
    rx, ry, theta, omega = robot[..., 0], robot[..., 1], robot[..., 2], robot[..., 5]
    dx, dy = tx - rx, ty - ry
    dist = hypot(dx, dy)
    err = wrap(atan2(dy, dx) - theta)
    back = abs(err) > HALF_PI
    direction = np.where(back, -1.0, 1.0)
    err = np.where(back, wrap(err + math.pi), err)
    align = pmax(0.0, cos(err))
    braking = np.sqrt(2.0 * control.BRAKE_MPS2 * dist) / MAX_SPEED_MPS
    v = direction * pmin(pmin(1.0, braking), dist / slow_radius_m) * align * align
    left, right = wheels(v, control.TURN_GAIN * err - control.TURN_DAMPING * omega)
    arrived = dist < control.ARRIVED_M
    return np.where(arrived, 0.0, left), np.where(arrived, 0.0, right)


def resolve_pose(robot: Array, kind: Array, tx: Array, ty: Array, heading: Array):
    """`control.go_to_pose` as a go-to-point or a turn: (kind, tx, ty) with POSE replaced by
    TURN (arrived) or POINT (toward the carrot; its slow radius is the default 0.12 m)."""
    rx, ry = robot[..., 0], robot[..., 1]
    pose = kind == POSE
    dist = hypot(tx - rx, ty - ry)
    hx, hy = cos(heading), sin(heading)
    back = pmin(0.5 * dist, 0.2)
    cx, cy = tx - hx * back, ty - hy * back
    past = (rx - cx) * hx + (ry - cy) * hy > 0.0
    cx, cy = np.where(past, tx, cx), np.where(past, ty, cy)
    kind = np.where(pose, np.where(dist < control.ARRIVED_M, TURN, POINT), kind)
    return kind, np.where(pose, cx, tx), np.where(pose, cy, ty)


def drive(robot: Array, kind: Array, tx, ty, slow_radius_m, heading, spin_dir) -> Pair:
    """The wheels of each robot's request: POINT (`go_to_point` to (tx, ty)), POSE
    (`go_to_pose` to (tx, ty) along `heading`), TURN (`turn_to(heading)`) or SPIN
    (`control.spin(spin_dir)`)."""
    if any_of(kind == POSE):
        was_pose = kind == POSE
        kind, tx, ty = resolve_pose(robot, kind, tx, ty, heading)
        slow_radius_m = np.where(was_pose, 0.12, slow_radius_m)
    left, right = go_to_point(robot, tx, ty, slow_radius_m)
    turn = kind == TURN
    if any_of(turn):
        tl, tr = turn_to(robot[..., 2], robot[..., 5], heading)
        left, right = np.where(turn, tl, left), np.where(turn, tr, right)
    spin = kind == SPIN
    if any_of(spin):
        d = np.where(spin_dir > 0, 1.0, -1.0)
        left, right = np.where(spin, -d, left), np.where(spin, d, right)
    return left, right
