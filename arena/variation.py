"""Seeded variation of a match: perturbed openings and restarts, wheel and vision noise.

Two deterministic teams started from the same kickoff play the same game every time, so a
league needs every game to start differently but fairly, the way chess testing plays openings
from a book. `Variation` holds the scales; `PROFILES` names the ones users pick from:

- `deterministic`: no variation at all (every match before variation existed);
- `standard`: each (re)start perturbed, robots by sigma 2 cm and 0.15 rad, the ball by 1 cm;
- `noisy`: `standard` plus per-step wheel-command noise and vision noise like a VSSS camera's.

Every draw comes from generators seeded by the match seed alone, so a match re-simulates bit for
bit. The two games of a colour-swapped pair share their seed, so they start from the same
perturbed kickoff with the teams' colours exchanged: each team plays each side of the opening,
and a pair still cancels the opening's bias.

A perturbed placement stays within the rules: every robot stays on the field, in its own half
at a kickoff (the side not kicking off outside the centre circle), out of the other team's goal
area, and clear of the ball and the robots placed before it; a draw that breaks a rule is drawn
again, and a robot that cannot be placed after a few draws keeps its nominal pose.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from arena.state import ROBOTS_PER_TEAM, Side

# perturbations are truncated at this many sigmas, so a rare draw cannot cross a line
TRUNCATE_SIGMAS = 2.0
REDRAWS = 8  # draws per robot before it keeps its nominal pose
ROBOT_GAP_M = 0.09  # centre to centre: a 0.075 m square turned by 45 degrees is 0.106 across
BALL_GAP_M = 0.065  # robot centre to ball centre: half a diagonal plus the ball's radius
WALL_MARGIN_M = 0.06  # a robot centre stays this far inside the side walls and goal lines
ROBOT_HALF_M = 0.0375  # half the 0.075 m robot: its body stays behind the centre line
ROBOT_HALF_DIAG_M = 0.053  # half its diagonal: its whole body outside the centre circle


@dataclasses.dataclass(frozen=True, slots=True)
class Variation:
    """The scales of a match's variation, all 0 for none (standard deviations, SI units).

    `wheel_noise_mps` is added to each commanded wheel rim speed every step; `vision_xy_m` and
    `vision_angle_rad` to the positions and headings each team observes (its own draw per team).
    """

    robot_xy_m: float = 0.0
    robot_heading_rad: float = 0.0
    ball_xy_m: float = 0.0
    wheel_noise_mps: float = 0.0
    vision_xy_m: float = 0.0
    vision_angle_rad: float = 0.0

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"variation {field.name} must be a number, got {value!r}")
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"variation {field.name} must be finite and >= 0, got {value}")
            object.__setattr__(self, field.name, float(value))

    @property
    def perturbs_openings(self) -> bool:
        return self.robot_xy_m > 0 or self.robot_heading_rad > 0 or self.ball_xy_m > 0

    @property
    def noisy_wheels(self) -> bool:
        return self.wheel_noise_mps > 0

    @property
    def noisy_vision(self) -> bool:
        return self.vision_xy_m > 0 or self.vision_angle_rad > 0

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Variation:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"unknown variation fields: {', '.join(unknown)}")
        return cls(**data)


PROFILES: dict[str, Variation] = {
    "deterministic": Variation(),
    "standard": Variation(robot_xy_m=0.02, robot_heading_rad=0.15, ball_xy_m=0.01),
    # wheel noise about 2 % of the 1.2 m/s top speed; a VSSS camera's few mm and about 1 degree
    "noisy": Variation(
        robot_xy_m=0.02,
        robot_heading_rad=0.15,
        ball_xy_m=0.01,
        wheel_noise_mps=0.025,
        vision_xy_m=0.003,
        vision_angle_rad=math.radians(1.0),
    ),
}


def profile(name: str) -> Variation:
    """The variation a profile names (`PROFILES`)."""
    try:
        return PROFILES[name]
    except KeyError:
        known = ", ".join(PROFILES)
        raise ValueError(f"unknown variation profile {name!r}: expected one of {known}") from None


def profile_name(variation: Variation) -> str | None:
    """The profile `variation` is, or None for custom scales."""
    return next((name for name, v in PROFILES.items() if v == variation), None)


def _truncated(rng: np.random.Generator, sigma: float, size: int | None = None) -> Any:
    limit = TRUNCATE_SIGMAS * sigma
    return np.clip(rng.normal(0.0, sigma, size), -limit, limit)


@dataclasses.dataclass(frozen=True, slots=True)
class Restart:
    """What a perturbed placement must keep: the field, and at a kickoff the halves and the
    centre circle (see the module docstring)."""

    half_length_m: float
    half_width_m: float
    centre_radius_m: float
    goal_area_depth_m: float
    goal_area_width_m: float
    attack_sign: float = 1.0  # +1 while blue attacks +x
    kicking: Side | None = None  # a kickoff: the team kicking off; None for other restarts

    @classmethod
    def of(cls, cfg: Any, *, attack_sign: float, kicking: Side | None = None) -> Restart:
        return cls(
            cfg.half_length_m, cfg.half_width_m, cfg.centre_radius_m, cfg.goal_area_depth_m,
            cfg.goal_area_width_m, attack_sign, kicking,
        )  # fmt: skip

    def allows(self, row: int, xy: np.ndarray, ball: np.ndarray, placed: list[np.ndarray]) -> bool:
        """Whether robot `row` (0..5, blue first) may start at `xy`."""
        x, y = float(xy[0]), float(xy[1])
        if (
            abs(y) > self.half_width_m - WALL_MARGIN_M
            or abs(x) > self.half_length_m - WALL_MARGIN_M
        ):
            return False
        team: Side = "blue" if row < ROBOTS_PER_TEAM else "yellow"
        forward = x * (self.attack_sign if team == "blue" else -self.attack_sign)
        if self.kicking is not None:
            if forward > -ROBOT_HALF_M:  # its whole body in its own half
                return False
            if team != self.kicking and math.hypot(x, y) < self.centre_radius_m + ROBOT_HALF_DIAG_M:
                return False
        # never in the goal area of the goal it attacks
        if (
            forward > self.half_length_m - self.goal_area_depth_m
            and abs(y) <= self.goal_area_width_m / 2
        ):
            return False
        if math.dist(xy, ball) < BALL_GAP_M:
            return False
        return all(math.dist(xy, other) >= ROBOT_GAP_M for other in placed)


def perturb(
    ball_xy: np.ndarray,
    robots: np.ndarray,
    variation: Variation,
    rng: np.random.Generator,
    restart: Restart,
) -> tuple[np.ndarray, np.ndarray]:
    """A perturbed copy of a placement: `ball_xy` (2,), `robots` (6, 3) [x, y, theta].

    The draws are made in a fixed order (the ball, then each robot row: its position, drawn
    again while it breaks a rule, then its heading), so the seed of `rng` fixes the result. A
    robot whose nominal spot already breaks one of the checks (a penalty's kicker, say) keeps
    its spot and only turns.
    """
    nominal_ball = np.array(ball_xy, dtype=np.float64)
    ball = nominal_ball
    if variation.ball_xy_m > 0:
        ball = nominal_ball + _truncated(rng, variation.ball_xy_m, 2)
    out = np.array(robots, dtype=np.float64)
    placed: list[np.ndarray] = []
    for row in range(2 * ROBOTS_PER_TEAM):
        nominal = out[row, :2].copy()
        chosen = nominal
        if variation.robot_xy_m > 0:
            draws = [nominal + _truncated(rng, variation.robot_xy_m, 2) for _ in range(REDRAWS)]
            if restart.allows(row, nominal, nominal_ball, placed):
                chosen = next((d for d in draws if restart.allows(row, d, ball, placed)), nominal)
        out[row, :2] = chosen
        placed.append(chosen)
        if variation.robot_heading_rad > 0:
            out[row, 2] += float(_truncated(rng, variation.robot_heading_rad))
    return ball, out


class VisionNoise:
    """Each team's camera noise on the positions and headings it observes: one draw per step
    for both teams, a row each, so the noise costs a few numpy calls however many robots."""

    def __init__(self, variation: Variation, rng: np.random.Generator) -> None:
        # the state's values as one row: ball [x, y, vx, vy], then robots [x, y, theta, ...]
        sigma = np.zeros(4 + 6 * 2 * ROBOTS_PER_TEAM)
        sigma[:2] = variation.vision_xy_m
        robots = sigma[4:].reshape(2 * ROBOTS_PER_TEAM, 6)
        robots[:, :2] = variation.vision_xy_m
        robots[:, 2] = variation.vision_angle_rad
        self.sigma = sigma
        self.angles = 4 + 6 * np.arange(2 * ROBOTS_PER_TEAM) + 2
        self.rng = rng

    def blur(self, ball: np.ndarray, robots: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """[(ball (4,), robots (6, 6))] noisy copies of a state's arrays: blue's, then
        yellow's. Velocities are left as they are."""
        row = np.concatenate((ball, robots.ravel()))
        seen = row + self.rng.standard_normal((2, row.size)) * self.sigma
        angles = seen[:, self.angles]
        seen[:, self.angles] = np.remainder(angles + math.pi, 2.0 * math.pi) - math.pi
        return [(seen[k, :4], seen[k, 4:].reshape(robots.shape)) for k in range(2)]
