"""Field constants and small geometry helpers for the scripted team, in the team's own frame
(it attacks +x: the opponent goal is at x = +0.75, its own at x = -0.75).

Plain floats, compiled (`jit`): a robot row is a (6,) array [x, y, theta, vx, vy, omega], a
ball a (4,) array [x, y, vx, vy]. `pmin` and `pmax` are Python's `min` and `max` of two
(the first unless the second is smaller, or larger), and `hypot` is CPython's `math.hypot`.
"""

from __future__ import annotations

import math

from arena.jit import jit

HALF_LENGTH_M = 0.75
HALF_WIDTH_M = 0.65
GOAL_HALF_WIDTH_M = 0.20
CORNER_SUM_M = 1.318  # 45° corner walls on |x| + |y| = 1.318
GOAL_AREA_DEPTH_M = 0.15
GOAL_AREA_HALF_WIDTH_M = 0.35
BALL_RADIUS_M = 0.0215
ROBOT_HALF_M = 0.0375
BALL_DECEL_MPS2 = 0.14
MAX_SPEED_MPS = 1.198
DT_S = 0.025
SQRT2 = math.sqrt(2.0)
DBL_MIN = 2.2250738585072014e-308


@jit
def pmin(a: float, b: float) -> float:
    return b if b < a else a


@jit
def pmax(a: float, b: float) -> float:
    return b if b > a else a


@jit
def _split(x: float) -> tuple[float, float]:
    """Veltkamp's split of x into a 26-bit high part and the rest."""
    t = x * 134217729.0  # 2 ** 27 + 1
    hi = t - (t - x)
    return hi, x - hi


@jit
def _square(x: float, y: float) -> tuple[float, float]:
    """x * y as an unevaluated sum hi + lo (Dekker's product)."""
    xh, xl = _split(x)
    yh, yl = _split(y)
    p = xh * yh
    q = xh * yl + xl * yh
    z = p + q
    return z, p - z + q + xl * yl


@jit
def _fast_sum(a: float, b: float) -> tuple[float, float]:
    """a + b as hi + lo, exactly for |a| >= |b| (Dekker's fast two-sum)."""
    x = a + b
    return x, (a - x) + b


@jit
def _norm(a: float, b: float, scale: float) -> float:
    """sqrt(a * a + b * b) for 0 <= a, b with max(a, b) * scale in [0.5, 1): CPython 3.11's
    `vector_norm` (Modules/mathmodule.c) for two coordinates."""
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for x in (a * scale, b * scale):
        hi, lo = _square(x, x)
        csum, low = _fast_sum(csum, hi)
        frac1 += lo
        frac2 += low
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi, lo = _square(-h, h)
    csum, low = _fast_sum(csum, hi)
    frac1 += lo
    frac2 += low
    x = csum - 1.0 + (frac1 + frac2)
    h += x / (2.0 * h)  # the differential correction
    return h / scale


@jit
def hypot(dx: float, dy: float) -> float:
    """`math.hypot(dx, dy)` of CPython 3.11, the same float (the C library's `hypot`, which
    numba and numpy call, differs in the last bit for about 1 argument in 160)."""
    a, b = abs(dx), abs(dy)
    if math.isinf(a) or math.isinf(b):
        return math.inf
    if a != a or b != b:
        return math.nan
    top = pmax(a, b)
    if top == 0.0:
        return 0.0
    exponent = math.frexp(top)[1]
    if exponent < -1023:  # subnormal: scale up by DBL_MIN first, as CPython does
        a, b, top = a / DBL_MIN, b / DBL_MIN, top / DBL_MIN
        return DBL_MIN * _norm(a, b, math.ldexp(1.0, -math.frexp(top)[1]))
    return _norm(a, b, math.ldexp(1.0, -exponent))


@jit
def clamp(value: float, low: float, high: float) -> float:
    return low if value < low else high if value > high else value


@jit
def wrap(angle: float) -> float:
    """An angle wrapped into [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@jit
def unit(dx: float, dy: float) -> tuple[float, float]:
    """(dx, dy) scaled to length 1 ((1, 0) for a zero vector)."""
    norm = hypot(dx, dy)
    if norm < 1e-9:
        return 1.0, 0.0
    return dx / norm, dy / norm


@jit
def clamp_to_field(x: float, y: float, margin: float = 0.06) -> tuple[float, float]:
    """The nearest point at least `margin` inside the walls (goals excluded, corners included)."""
    x = clamp(x, -HALF_LENGTH_M + margin, HALF_LENGTH_M - margin)
    y = clamp(y, -HALF_WIDTH_M + margin, HALF_WIDTH_M - margin)
    excess = abs(x) + abs(y) - (CORNER_SUM_M - margin * SQRT2)
    if excess > 0.0:  # slide back along the corner's inward normal (-sign x, -sign y) / sqrt 2
        x -= math.copysign(excess / 2.0, x)
        y -= math.copysign(excess / 2.0, y)
    return x, y


@jit
def to_local(px: float, py: float, ox: float, oy: float, ux: float, uy: float):
    """(s, p): a point in the frame at (ox, oy) with x axis u (s along u, p to its left)."""
    dx, dy = px - ox, py - oy
    return dx * ux + dy * uy, dy * ux - dx * uy


@jit
def from_local(s: float, p: float, ox: float, oy: float, ux: float, uy: float):
    """The inverse of `to_local`."""
    return ox + s * ux - p * uy, oy + s * uy + p * ux


@jit
def ball_travel(speed: float, t: float) -> float:
    """How far a ball rolling at `speed` gets in `t` seconds, decelerating until it stops."""
    t = pmin(t, speed / BALL_DECEL_MPS2)
    return speed * t - 0.5 * BALL_DECEL_MPS2 * t * t


@jit
def predict_ball(ball, t: float) -> tuple[float, float]:
    """The ball's position after `t` s of rolling (walls ignored, then kept on the field)."""
    bx, by, vx, vy = ball[0], ball[1], ball[2], ball[3]
    speed = hypot(vx, vy)
    if speed < 1e-6 or t <= 0.0:
        return bx, by
    d = ball_travel(speed, t)
    return clamp_to_field(bx + vx / speed * d, by + vy / speed * d, BALL_RADIUS_M)


@jit
def crossing_y(ball, line_x: float) -> float:
    """Where the rolling ball's path meets the line x = line_x, or NaN if it stops short or
    moves away. A bounce off a side wall is folded back in with the wall's restitution."""
    bx, by, vx, vy = ball[0], ball[1], ball[2], ball[3]
    speed = hypot(vx, vy)
    if speed < 1e-6 or (line_x - bx) * vx <= 0.0:
        return math.nan
    path = (line_x - bx) / vx * speed  # distance along the path to the line
    if path > speed * speed / (2.0 * BALL_DECEL_MPS2):
        return math.nan
    y = by + vy / vx * (line_x - bx)
    wall = HALF_WIDTH_M - BALL_RADIUS_M
    if abs(y) > wall:  # one bounce: the rebound keeps about half the normal speed
        y = math.copysign(wall - 0.5 * (abs(y) - wall), y)
    return y


@jit
def intercept_point(ball, x: float, y: float, speed: float = 0.9) -> tuple[float, float]:
    """Where to meet the ball from (x, y): its predicted position after the time it takes to
    get there at `speed` (a few fixed-point iterations)."""
    px, py = ball[0], ball[1]
    for _ in range(3):
        t = pmin(1.0, hypot(px - x, py - y) / speed)
        px, py = predict_ball(ball, t)
    return px, py
