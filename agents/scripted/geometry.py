"""Field constants and small geometry helpers for the scripted team, in the team's own frame
(it attacks +x: the opponent goal is at x = +0.75, its own at x = -0.75).

Plain floats throughout: for a handful of points, `math` is far cheaper than numpy calls.
"""

from __future__ import annotations

import math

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


def clamp(value: float, low: float, high: float) -> float:
    return low if value < low else high if value > high else value


def wrap(angle: float) -> float:
    """An angle wrapped into [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def unit(dx: float, dy: float) -> tuple[float, float]:
    """(dx, dy) scaled to length 1 ((1, 0) for a zero vector)."""
    norm = math.hypot(dx, dy)
    if norm < 1e-9:
        return 1.0, 0.0
    return dx / norm, dy / norm


def clamp_to_field(x: float, y: float, margin: float = 0.06) -> tuple[float, float]:
    """The nearest point at least `margin` inside the walls (goals excluded, corners included)."""
    x = clamp(x, -HALF_LENGTH_M + margin, HALF_LENGTH_M - margin)
    y = clamp(y, -HALF_WIDTH_M + margin, HALF_WIDTH_M - margin)
    excess = abs(x) + abs(y) - (CORNER_SUM_M - margin * math.sqrt(2.0))
    if excess > 0.0:  # slide back along the corner's inward normal (-sign x, -sign y) / sqrt 2
        x -= math.copysign(excess / 2.0, x)
        y -= math.copysign(excess / 2.0, y)
    return x, y


def to_local(px: float, py: float, ox: float, oy: float, ux: float, uy: float):
    """(s, p): a point in the frame at (ox, oy) with x axis u (s along u, p to its left)."""
    dx, dy = px - ox, py - oy
    return dx * ux + dy * uy, dy * ux - dx * uy


def from_local(s: float, p: float, ox: float, oy: float, ux: float, uy: float):
    """The inverse of `to_local`."""
    return ox + s * ux - p * uy, oy + s * uy + p * ux


def ball_travel(speed: float, t: float) -> float:
    """How far a ball rolling at `speed` gets in `t` seconds, decelerating until it stops."""
    t = min(t, speed / BALL_DECEL_MPS2)
    return speed * t - 0.5 * BALL_DECEL_MPS2 * t * t


def predict_ball(ball: list[float], t: float) -> tuple[float, float]:
    """The ball's position after `t` s of rolling (walls ignored, then kept on the field)."""
    bx, by, vx, vy = ball
    speed = math.hypot(vx, vy)
    if speed < 1e-6 or t <= 0.0:
        return bx, by
    d = ball_travel(speed, t)
    return clamp_to_field(bx + vx / speed * d, by + vy / speed * d, BALL_RADIUS_M)


def crossing_y(ball: list[float], line_x: float) -> float | None:
    """Where the rolling ball's path meets the line x = line_x, or None if it stops short or
    moves away. A bounce off a side wall is folded back in with the wall's restitution."""
    bx, by, vx, vy = ball
    speed = math.hypot(vx, vy)
    if speed < 1e-6 or (line_x - bx) * vx <= 0.0:
        return None
    path = (line_x - bx) / vx * speed  # distance along the path to the line
    if path > speed * speed / (2.0 * BALL_DECEL_MPS2):
        return None
    y = by + vy / vx * (line_x - bx)
    wall = HALF_WIDTH_M - BALL_RADIUS_M
    if abs(y) > wall:  # one bounce: the rebound keeps about half the normal speed
        y = math.copysign(wall - 0.5 * (abs(y) - wall), y)
    return y


def intercept_point(ball: list[float], x: float, y: float, speed: float = 0.9):
    """Where to meet the ball from (x, y): its predicted position after the time it takes to
    get there at `speed` (a few fixed-point iterations)."""
    px, py = ball[0], ball[1]
    for _ in range(3):
        t = min(1.0, math.hypot(px - x, py - y) / speed)
        px, py = predict_ball(ball, t)
    return px, py
