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


def _floats(a: Array) -> list[float]:
    return a.ravel().tolist()


def _from(values, like: Array) -> Array:
    """An array shaped like `like` from an iterator of its floats."""
    return np.fromiter(values, np.float64, like.size).reshape(like.shape)


def _map2(fn: Callable[[float, float], float], a: Array, b: Array) -> Array:
    if a.shape != b.shape:
        a, b = np.broadcast_arrays(a, b)
    return _from(map(fn, _floats(a), _floats(b)), a)


def hypot(dx: Array, dy: Array) -> Array:
    """`math.hypot`, element by element."""
    return _map2(math.hypot, dx, dy)


def atan2(y: Array, x: Array) -> Array:
    """`math.atan2`, element by element."""
    return _map2(math.atan2, y, x)


def hypot_atan2(dx: Array, dy: Array) -> Pair:
    """`math.hypot(dx, dy)` and `math.atan2(dy, dx)`, element by element, from one conversion
    of the arrays to floats (same shapes)."""
    xs, ys = _floats(dx), _floats(dy)
    return _from(map(math.hypot, xs, ys), dx), _from(map(math.atan2, ys, xs), dx)


def cos(a: Array) -> Array:
    return _from(map(math.cos, _floats(a)), a)


def sin(a: Array) -> Array:
    return _from(map(math.sin, _floats(a)), a)


def wrap(angle: Array) -> Array:
    """`geometry.wrap`: into [-pi, pi) (np.mod is Python's float %)."""
    return np.mod(angle + math.pi, TWO_PI) - math.pi


def unit(dx: Array, dy: Array) -> Pair:
    """`geometry.unit`."""
    norm = hypot(dx, dy)
    small = norm < 1e-9
    if not any_of(small):
        return dx / norm, dy / norm
    return np.where(small, 1.0, dx / norm), np.where(small, 0.0, dy / norm)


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
    ex, ey = px - ax, py - ay
    length2 = dx * dx + dy * dy
    t = clamp((ex * dx + ey * dy) / length2, 0.0, 1.0)
    point = length2 < 1e-12
    if any_of(point):
        t = np.where(point, 0.0, t)
    return hypot(ex - t * dx, ey - t * dy)


def in_goal_area(x: Array, y: Array, margin: float = 0.03) -> Array:
    """`roles.in_goal_area` of the point (x, y)."""
    return (x < -HALF_LENGTH_M + GOAL_AREA_DEPTH_M + margin) & (
        abs(y) < GOAL_AREA_HALF_WIDTH_M + margin
    )


def field_bounds(margin: float, ndim: int) -> tuple[Array, Array, float]:
    """`geometry.clamp_to_field`'s limits for (2, ...) points of `ndim` axes: the low and
    high (x, y) corners, and the corner walls' |x| + |y| limit."""
    shape = (2,) + (1,) * (ndim - 1)
    low = np.array([-HALF_LENGTH_M + margin, -HALF_WIDTH_M + margin]).reshape(shape)
    high = np.array([HALF_LENGTH_M - margin, HALF_WIDTH_M - margin]).reshape(shape)
    return low, high, CORNER_SUM_M - margin * math.sqrt(2.0)


BALL_BOUNDS = field_bounds(BALL_RADIUS_M, 3)
WAYPOINT_BOUNDS = {ndim: field_bounds(0.06, ndim) for ndim in (3, 4)}
NOT_KEEPER = np.arange(3) != 0
# a perpendicular: (uy, -ux) is (ux, uy)[::-1] * FLIP
FLIP = np.array([1.0, -1.0])


def clamp_points(points: Array, bounds: tuple[Array, Array, float]) -> Array:
    """`geometry.clamp_to_field` of (2, ...) points [x, y] (`field_bounds`): a new array."""
    low, high, corner = bounds
    points = clamp(points, low, high)
    size = abs(points)
    excess = size[0] + size[1] - corner
    over = excess > 0.0
    if not any_of(over):  # in a corner
        return points
    half = excess / 2.0
    return np.where(over, points - np.copysign(half, points), points)


def unit_points(v: Array) -> Array:
    """`geometry.unit` of (2, ...) vectors."""
    norm = hypot(v[0], v[1])
    small = norm < 1e-9
    if not any_of(small):
        return v / norm
    return np.where(small, np.array([1.0, 0.0]).reshape((2,) + (1,) * norm.ndim), v / norm)


def from_local_points(s, p, origin: Array, u: Array) -> Array:
    """`geometry.from_local` of (2, ...) points: origin + s u - p (uy, -ux), which is
    (ox + s ux - p uy, oy + s uy + p ux) bit for bit (a - b (-c) is a + b c)."""
    v = u[::-1] * FLIP.reshape((2,) + (1,) * (u.ndim - 1))
    return origin + s * u - p * v


def place_points(points: Array, *, keeper: bool) -> Array:
    """`roles.field_waypoint` of (2, ..., 3) points [x, y] of the three robots, or, where
    `keeper`, `roles.keeper_waypoint` for robot 0 (the last axis)."""
    placed = clamp_points(points, WAYPOINT_BOUNDS[points.ndim])
    cx, cy = placed
    area = (cx < -HALF_LENGTH_M + GOAL_AREA_DEPTH_M + 0.06) & (
        abs(cy) < GOAL_AREA_HALF_WIDTH_M + 0.06
    )
    if not keeper:
        np.copyto(cx, -HALF_LENGTH_M + GOAL_AREA_DEPTH_M + 0.06, where=area)
        return placed
    np.copyto(cx, -HALF_LENGTH_M + GOAL_AREA_DEPTH_M + 0.06, where=area & NOT_KEEPER)
    kx, ky = points[0, ..., 0], points[1, ..., 0]
    in_goal = (kx < -HALF_LENGTH_M + 0.06) & (abs(ky) < GOAL_HALF_WIDTH_M - 0.045)
    if any_of(in_goal):
        cx[..., 0] = np.where(in_goal, pmax(kx, -HALF_LENGTH_M - 0.04), cx[..., 0])
        cy[..., 0] = np.where(in_goal, ky, cy[..., 0])
    return placed


def intercept_point(ball: Array, speed: Array, robots: Array, reach: Array) -> Array:
    """`geometry.intercept_point` (with `predict_ball`) as (2, n, 3) points [x, y]: `ball` the
    (4+, n, 3) ball [x, y, vx, vy] against each robot, `speed` its (n, 3) hypot(vx, vy),
    `robots` the (2, n, 3) robots, `reach` their distances to the ball (the first
    iteration's: hypot(bx - x, by - y) is hypot(x - bx, y - by))."""
    at = ball[:2]
    still = speed < 1e-6
    if still.all():
        return at
    heading = ball[2:4] / speed  # vx / speed, vy / speed
    stop_s = speed / BALL_DECEL_MPS2
    point, dist = at, reach
    for k in range(3):
        if k:
            gap = point - robots
            dist = hypot(gap[0], gap[1])
        t = pmin(1.0, dist / 0.9)
        # ball_travel: t = min(t, speed / decel), then speed t - a t^2 / 2
        tt = pmin(t, stop_s)
        d = speed * tt - 0.5 * BALL_DECEL_MPS2 * tt * tt
        point = clamp_points(at + heading * d, BALL_BOUNDS)
        stays = still | (t <= 0.0)
        if any_of(stays):
            point = np.where(stays, at, point)
    return point


def crossing_y(ball: Array, speed: Array, line_x: float) -> tuple[Array, Array]:
    """`geometry.crossing_y` for (4+, n) balls (rows x, y, vx, vy): (y, valid) where the scalar
    returns a number."""
    bx, by, vx, vy = ball[:4]
    valid = ~((speed < 1e-6) | ((line_x - bx) * vx <= 0.0))
    path = (line_x - bx) / vx * speed
    valid &= ~(path > speed * speed / (2.0 * BALL_DECEL_MPS2))
    y = by + vy / vx * (line_x - bx)
    wall = HALF_WIDTH_M - BALL_RADIUS_M
    bounces = abs(y) > wall
    if any_of(bounces):
        y = np.where(bounces, np.copysign(wall - 0.5 * (abs(y) - wall), y), y)
    return y, valid


def wheels(v: Array | float, w: Array) -> Pair:
    """`control.wheels`."""
    w = pmax(-1.0, pmin(1.0, w))
    room = 1.0 - abs(w)
    v = pmax(-room, pmin(room, v))
    return v - w, v + w


def resolve_pose(robot: Array, kind: Array, tx: Array, ty: Array, heading: Array):
    """`control.go_to_pose` as a go-to-point or a turn: (kind, tx, ty) with POSE replaced by
    TURN (arrived) or POINT (toward the carrot; its slow radius is the default 0.12 m)."""
    rx, ry = robot[0], robot[1]
    pose = kind == POSE
    dist = hypot(tx - rx, ty - ry)
    hx, hy = cos(heading), sin(heading)
    back = pmin(0.5 * dist, 0.2)
    cx, cy = tx - hx * back, ty - hy * back
    # the carrot only while the robot is behind it
    carrot = pose & ~((rx - cx) * hx + (ry - cy) * hy > 0.0)
    kind = np.where(pose, np.where(dist < control.ARRIVED_M, TURN, POINT), kind)
    return kind, np.where(carrot, cx, tx), np.where(carrot, cy, ty)


def drive(robot: Array, kind: Array, tx, ty, slow_radius_m, heading, spin_dir) -> Pair:
    """The wheels of each robot's request: POINT (`go_to_point` to (tx, ty) at full speed,
    reversing allowed), POSE (`go_to_pose` to (tx, ty) along `heading`), TURN
    (`turn_to(heading)`, symmetric) or SPIN (`control.spin(spin_dir)`); `robot` the (6, ...)
    columns x, y, theta, vx, vy, omega.

    A turn is go_to_point's steering toward `heading` instead of the target's bearing, with
    no forward speed (`turn_to` is `wheels(0.0, turn_command(err))` on the same error)."""
    if any_of(kind == POSE):
        was_pose = kind == POSE
        kind, tx, ty = resolve_pose(robot, kind, tx, ty, heading)
        slow_radius_m = np.where(was_pose, 0.12, slow_radius_m)
    rx, ry, theta, omega = robot[0], robot[1], robot[2], robot[5]
    dist, bearing = hypot_atan2(tx - rx, ty - ry)
    turn = kind == TURN
    turning = any_of(turn)
    if turning:
        bearing = np.where(turn, heading, bearing)
    err = wrap(bearing - theta)
    back = abs(err) > HALF_PI
    direction = np.where(back, -1.0, 1.0)
    err = np.where(back, wrap(err + math.pi), err)
    align = pmax(0.0, cos(err))
    braking = np.sqrt(2.0 * control.BRAKE_MPS2 * dist) / MAX_SPEED_MPS
    v = direction * pmin(pmin(1.0, braking), dist / slow_radius_m) * align * align
    arrived = dist < control.ARRIVED_M
    if turning:
        v = np.where(turn, 0.0, v)
        arrived &= ~turn
    left, right = wheels(v, control.TURN_GAIN * err - control.TURN_DAMPING * omega)
    left, right = np.where(arrived, 0.0, left), np.where(arrived, 0.0, right)
    spin = kind == SPIN
    if any_of(spin):
        d = np.where(spin_dir > 0, 1.0, -1.0)
        left, right = np.where(spin, -d, left), np.where(spin, d, right)
    return left, right
