"""Arena configuration: geometry, bodies, timing and match mode.

Numbers come from rSim v1.2 and rSoccer v1.4 (see ../shared/spec/vsss_rsoccer_reference.md,
sections 1, 2 and 8). Where a 2D model cannot reproduce a 3D effect, the value is calibrated to
the behaviour rSim was measured to have, and the field says so.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from typing import Any

from arena.variation import Variation

# The arena's dynamics: bumped whenever a physics change alters how a stored match plays out, so
# that a match recorded by an older arena is not taken for one that fails to re-simulate.
# 1: the first arena; 2: the ball slides before it rolls (slide-to-roll loss, ball section).
DYNAMICS_VERSION = 2


class Mode(enum.StrEnum):
    """How a match starts, restarts and ends."""

    RSOCCER = "rsoccer"  # random placement, the episode ends at a goal, 1200 steps
    MATCH = "match"  # kickoff, kickoff after a goal, free ball, 2000 steps
    OFFICIAL = "official"  # two 300 s halves with a side swap, free ball, penalty, goal kick


# physical settings that may be switched off; every other number must be positive
_MAY_BE_ZERO = frozenset(
    {"ball_wall_restitution", "ball_wall_friction", "robot_friction", "wheel_deadzone_mps"}
)


@dataclasses.dataclass(frozen=True, slots=True)
class ArenaConfig:
    """Everything that decides how a match plays out, apart from the seed and the actions.

    Stored with each match so that it can be re-simulated.
    """

    mode: Mode = Mode.MATCH
    # match length in env steps; None takes the mode's default (see `steps_per_match`)
    match_steps: int | None = None
    # the dynamics the match was played with (`DYNAMICS_VERSION`); the physics always simulates
    # the current one, so an older match replays from its trajectory but cannot be re-simulated
    dynamics_version: int = DYNAMICS_VERSION

    # timing (rSoccer: 0.025 s env step, rSim: 5 ODE substeps)
    dt_s: float = 0.025
    substeps: int = 5

    # field (rSim field_type 0): inner faces of the walls
    field_length_m: float = 1.50
    field_width_m: float = 1.30
    goal_width_m: float = 0.40
    goal_depth_m: float = 0.10
    corner_sum_m: float = 1.318  # 45° corner walls on |x| + |y| = 1.318 (rSim's wall boxes)
    goal_area_depth_m: float = 0.15
    goal_area_width_m: float = 0.70
    centre_radius_m: float = 0.20
    free_ball_mark_x_m: float = 0.375
    free_ball_mark_y_m: float = 0.40
    penalty_mark_x_m: float = 0.375
    wall_thickness_m: float = 0.025

    # ball (rSim BallRadius, BallMass)
    ball_radius_m: float = 0.0215
    ball_mass_kg: float = 0.043
    # rSim's constant 0.00422 N friction gives 0.098 m/s^2 on a point mass; a solid sphere rolling
    # in rSim was measured to slow at 0.14 m/s^2, which is what we reproduce in 2D
    ball_decel_mps2: float = 0.14
    ball_stop_speed_mps: float = 0.01
    ball_wall_restitution: float = 0.5  # rSim ball-wall bounce
    ball_wall_friction: float = 0.1  # ball-wall and ball-robot
    # slide-to-roll (dynamics version 2). A ball set moving without spin (released, struck by a
    # robot, rebounding) slides, and floor friction turns it into rolling at 1 / (1 + I/(m r^2))
    # of its speed: 5/7 for a solid sphere (I = 2/5 m r^2), as rSim's does (released at 1.0 m/s:
    # 0.85 over the first step, then 0.71 m/s rolling)
    ball_inertia_ratio: float = 0.4  # I / (m r^2) of a solid sphere
    # kinetic floor friction while sliding, calibrated to rSim's first step (0.85 m/s from a
    # 1.0 m/s release) with our five 5 ms substeps; a continuous-time slide would need 12 m/s^2
    ball_slide_decel_mps2: float = 15.0
    # the share of the roll *into* a wall or robot face that survives the impact. A solid sphere
    # whose contact with a vertical face sticks keeps 2/7 of that spin (the face's friction stops
    # the contact point: 1 - (5/2) / (7/2)); with restitution 0.5 this gives rSim's measured
    # rebound, in rolling at 0.85 m/s and out at 0.28 m/s once rolling again
    ball_face_roll_kept: float = 2.0 / 7.0

    # robot (rSim: 0.075 m square chassis, 0.1528 kg with wheels and casters)
    robot_size_m: float = 0.075
    robot_mass_kg: float = 0.153
    wheel_radius_m: float = 0.026
    track_m: float = 0.0775
    max_wheel_radps: float = 440.0 / 60.0 * 2.0 * math.pi  # 46.077 rad/s = 1.198 m/s
    # rSim's full-forward speed curve rises at 7.6 m/s^2 (wheel grip, not the 0.0725 N·m torque
    # cap, limits it); the drive force is calibrated to that measurement
    robot_accel_mps2: float = 7.6
    # lateral grip, rSim's wheel mu 1.0 across the wheel: a separate force cap of mu m g (1.5 N)
    robot_lateral_grip_mu: float = 1.0
    # rSim spins at 29.7 rad/s with full opposite wheels, not the kinematic 30.9 rad/s of the
    # 0.0775 m track: the wheels slip. The yaw rate command is scaled by this measured ratio.
    spin_efficiency: float = 29.7 / (2.0 * 1.198 / 0.0775)
    robot_spin_accel_radps2: float = 300.0
    robot_friction: float = 0.5  # rSim's default surface mu: robot-robot and robot-wall
    wheel_deadzone_mps: float = 0.05  # rSoccer v_wheel_deadzone

    # rules
    free_ball_speed_mps: float = 0.1
    free_ball_time_s: float = 5.0
    half_time_s: float = 300.0
    ball_in_area_max_time_s: float = 3.0
    possession_radius_m: float = 0.1  # the paper's f_bp epsilon

    # seeded opening perturbations and noise (arena.variation); none by default, so a match
    # stored before variation existed replays as it was played
    variation: Variation = dataclasses.field(default_factory=Variation)

    def __post_init__(self) -> None:
        if not isinstance(self.mode, Mode):
            try:
                object.__setattr__(self, "mode", Mode(self.mode))
            except ValueError:
                modes = ", ".join(m.value for m in Mode)
                raise ValueError(f"unknown mode {self.mode!r}: expected one of {modes}") from None
        if self.match_steps is not None and (
            not isinstance(self.match_steps, int) or self.match_steps <= 0
        ):
            raise ValueError(f"match_steps must be a positive integer, got {self.match_steps!r}")
        version = self.dynamics_version
        if (
            isinstance(version, bool)
            or not isinstance(version, int)
            or not (1 <= version <= DYNAMICS_VERSION)
        ):
            raise ValueError(
                f"dynamics_version must be an integer from 1 to {DYNAMICS_VERSION}, got {version!r}"
            )
        if not isinstance(self.substeps, int) or self.substeps <= 0 or not self.dt_s > 0:
            raise ValueError("dt_s and substeps must be positive (substeps an integer)")
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if field.type != "float":
                continue
            if not isinstance(value, int | float) or not math.isfinite(value):
                raise ValueError(f"{field.name} must be a finite number, got {value!r}")
            if value < 0 or (value == 0 and field.name not in _MAY_BE_ZERO):
                raise ValueError(f"{field.name} must be positive, got {value!r}")
        if isinstance(self.variation, dict):
            object.__setattr__(self, "variation", Variation.from_dict(self.variation))
        if not isinstance(self.variation, Variation):
            raise ValueError(f"variation must be a Variation, got {self.variation!r}")
        if self.ball_wall_restitution > 1:
            raise ValueError(
                f"ball_wall_restitution must be in [0, 1], got {self.ball_wall_restitution}"
            )
        if self.ball_face_roll_kept > 1:
            raise ValueError(
                f"ball_face_roll_kept must be in (0, 1], got {self.ball_face_roll_kept}"
            )

    @property
    def steps_per_match(self) -> int:
        """Match length in env steps."""
        if self.match_steps is not None:
            return self.match_steps
        if self.mode is Mode.RSOCCER:
            return 1200
        if self.mode is Mode.MATCH:
            return 2000
        return 2 * self.steps_per_half

    @property
    def steps_per_half(self) -> int:
        """Official mode: steps in one half."""
        if self.mode is Mode.OFFICIAL and self.match_steps is not None:
            return self.match_steps // 2
        return round(self.half_time_s / self.dt_s)

    @property
    def max_speed_mps(self) -> float:
        """Top linear wheel speed, rSoccer's max_v (1.198 m/s)."""
        return self.max_wheel_radps * self.wheel_radius_m

    @property
    def half_length_m(self) -> float:
        return self.field_length_m / 2.0

    @property
    def half_width_m(self) -> float:
        return self.field_width_m / 2.0

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict, for storage beside a match."""
        out = dataclasses.asdict(self)  # the variation as a nested dict
        out["mode"] = self.mode.value
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ArenaConfig:
        """The inverse of `to_dict`; unknown keys are an error.

        A dict without `dynamics_version` was stored before the field existed, by the first
        arena: it reads as version 1.
        """
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"unknown ArenaConfig fields: {', '.join(unknown)}")
        return cls(**{"dynamics_version": 1, **data})
