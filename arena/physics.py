"""The pymunk model of the field, the ball and six differential-drive robots.

Top-down 2D, so there is no gravity; grip and rolling resistance are constraints solved inside
Chipmunk's C solver (pymunk's top-down friction pattern), which needs no Python per substep:

- each robot is tied to its own kinematic *control body* by a pivot joint and a gear joint with
  `max_bias = 0` (pure velocity constraints). The control body's velocity is set once per env
  step from the wheel speeds; the joints' force and torque caps give torque-limited acceleration,
  no sideways slip (up to the cap) and turning in place;
- the ball is tied to the static body by a pivot joint whose force cap is m·a, which gives a
  constant rolling deceleration and holds the ball once stopped;
- the ball's roll (a 3D sphere's spin about a horizontal axis) is a shapeless body of mass
  I / r^2 (2/5 of the ball's for a solid sphere) moving at the speed the spin would roll it, tied
  to the ball by a pivot joint capped at the kinetic floor friction. An impact changes the ball's
  velocity but not its roll, so the ball slides, and the joint brings the two to a common speed:
  a ball struck from rest rolls on at 5/7 of its post-impact speed, as rSim's does. This runs
  inside Chipmunk; Python only runs at the start of a wall or robot contact, where the face's
  friction takes most of the roll into it (`ArenaConfig.ball_face_roll_kept`).

Body state is read and the control bodies are written through pymunk's batch API, and the
joints' anchors set with Chipmunk's own setters (`arena.chipmunk.SpaceLink`), so the Python
cost per step stays small.
"""

from __future__ import annotations

import math

import numpy as np
import pymunk
import pymunk.batch as pb

from arena.chipmunk import BODY_FIELDS, STATE_COLS, STRIDE, SpaceLink, chipmunk_lib
from arena.config import ArenaConfig
from arena.jit import jit

WALL_TYPE, BALL_TYPE, ROBOT_TYPE = 1, 2, 3
# beyond this turning radius a command is driven as a straight line (and the centre of rotation
# would sit far outside the field)
MAX_ARC_RADIUS_M = 100.0
GROOVE_M = 0.5  # half length of the lateral-grip groove, longer than a step's travel
N_ROBOTS = 6
_ROWS = np.arange(N_ROBOTS)
_POS, _ANG, _VEL, _SPIN = (int(STATE_COLS[k]) for k in (0, 2, 3, 5))


def field_outline(cfg: ArenaConfig) -> list[tuple[float, float]]:
    """Inner faces of the walls as a counter-clockwise polygon, goals and 45° corners included."""
    hl, hw = cfg.half_length_m, cfg.half_width_m
    gw, gd = cfg.goal_width_m / 2.0, hl + cfg.goal_depth_m
    cy, cx = cfg.corner_sum_m - hl, cfg.corner_sum_m - hw  # where the corners meet the walls
    return [
        (hl, -gw), (gd, -gw), (gd, gw), (hl, gw), (hl, cy), (cx, hw),
        (-cx, hw), (-hl, cy), (-hl, gw), (-gd, gw), (-gd, -gw), (-hl, -gw),
        (-hl, -cy), (-cx, -hw), (cx, -hw), (hl, -cy),
    ]  # fmt: skip


class Physics:
    """One pymunk space holding the arena. Build a new one for every episode."""

    def __init__(self, cfg: ArenaConfig) -> None:
        self.cfg = cfg
        self.substep_s = cfg.dt_s / cfg.substeps
        space = pymunk.Space(threaded=False)
        space.iterations = 10
        space.collision_slop = 0.0005  # metres: the default 0.1 is for pixel-scale worlds
        # Chipmunk finds contacts after moving the bodies, so a head-on impact at 2.4 m/s starts
        # up to 12 mm deep; resolve 90 % of an overlap per substep rather than the default ~3 %
        space.collision_bias = 0.1 ** (1.0 / self.substep_s)
        self.space = space
        self._add_walls()
        self.ball, self.roll = self._add_ball()
        self.robots: list[pymunk.Body] = []
        self.controls: list[pymunk.Body] = []
        self.grips: list[pymunk.PivotJoint] = []
        self.slides: list[pymunk.GrooveJoint] = []
        for i in range(N_ROBOTS):
            self._add_robot(i)
        self._shape_robot: dict[pymunk.Shape, int] = {
            shape: i for i, body in enumerate(self.robots) for shape in body.shapes
        }
        self.touches: list[int] = []  # robot indices that started touching the ball this step
        space.on_collision(ROBOT_TYPE, BALL_TYPE, begin=self._on_touch)
        space.on_collision(BALL_TYPE, WALL_TYPE, begin=self._on_wall)

        lib = chipmunk_lib()
        rows = None
        if lib is not None:
            self.link: SpaceLink | None = SpaceLink(
                lib, space, self.grips, self.slides, dt_s=cfg.dt_s, substeps=cfg.substeps
            )
            rows = self.link.rows
        else:  # the public API: pymunk's batch read, properties, Space.step
            self.link = None
            self._read_buf = pb.Buffer()
            pb.get_space_bodies(space, pb.BodyFields.BODY_ID, self._read_buf)
            ids = memoryview(self._read_buf.int_buf()).cast("P").tolist()
            rows = {body_id: row for row, body_id in enumerate(ids)}
        self.ball_rows = np.array([rows[b.id] for b in [self.ball, *self.robots]])
        self.control_rows = np.array([rows[b.id] for b in self.controls])
        self._state_index = (self.ball_rows[:, None], STATE_COLS)
        # the drive starts from the robots' poses and body velocities of the last read
        self._robot_state = np.zeros((N_ROBOTS, 5))
        self._turn = cfg.spin_efficiency / cfg.track_m
        self._dv_max = cfg.robot_accel_mps2 * cfg.dt_s
        self.read()

    # --- construction -------------------------------------------------------------------
    def _add_walls(self) -> None:
        r = self.cfg.wall_thickness_m / 2.0
        pts = field_outline(self.cfg)
        static = self.space.static_body
        for (ax, ay), (bx, by) in zip(pts, pts[1:] + pts[:1], strict=True):
            length = math.hypot(bx - ax, by - ay)
            # outward normal of a counter-clockwise edge; move the segment out by its radius
            nx, ny = (by - ay) / length * r, -(bx - ax) / length * r
            seg = pymunk.Segment(static, (ax + nx, ay + ny), (bx + nx, by + ny), r)
            seg.elasticity = 1.0
            seg.friction = _surface_friction(self.cfg)
            seg.collision_type = WALL_TYPE
            self.space.add(seg)

    def _add_ball(self) -> tuple[pymunk.Body, pymunk.Body]:
        """The ball, its rolling resistance and its roll (see the module doc)."""
        cfg = self.cfg
        body = pymunk.Body(cfg.ball_mass_kg, pymunk.moment_for_circle(cfg.ball_mass_kg, 0, 1.0))
        shape = pymunk.Circle(body, cfg.ball_radius_m)
        shape.elasticity = cfg.ball_wall_restitution  # x wall 1.0; robots have 0 (no bounce)
        # the ball's contacts (walls and robots alike) get ball_wall_friction: a 2D disc's spin
        # is not a real ball's roll, so it is kept low
        surface = _surface_friction(cfg)
        shape.friction = cfg.ball_wall_friction / surface if surface > 0 else 0.0
        shape.collision_type = BALL_TYPE
        # the roll: no shape, no rotation; only its velocity matters (max_bias 0 on the joint)
        roll_mass = cfg.ball_mass_kg * cfg.ball_inertia_ratio
        roll = pymunk.Body(roll_mass, math.inf)
        slide = pymunk.PivotJoint(roll, body, (0, 0), (0, 0))
        slide.max_bias = 0.0
        slide.max_force = cfg.ball_mass_kg * cfg.ball_slide_decel_mps2
        # rolling resistance acts on the ball, which drags its roll along: the pair (m + I/r^2)
        # slows at ball_decel_mps2
        rolling = pymunk.PivotJoint(self.space.static_body, body, (0, 0), (0, 0))
        rolling.max_bias = 0.0
        rolling.max_force = (cfg.ball_mass_kg + roll_mass) * cfg.ball_decel_mps2
        self.space.add(body, shape, roll, slide, rolling)
        return body, roll

    def _add_robot(self, index: int) -> None:
        cfg = self.cfg
        side = cfg.robot_size_m
        body = pymunk.Body(
            cfg.robot_mass_kg, pymunk.moment_for_box(cfg.robot_mass_kg, (side, side))
        )
        body.position = (0.2 * index - 0.5, 0.0)
        shape = pymunk.Poly.create_box(body, (side, side))
        shape.elasticity = 0.0
        shape.friction = _surface_friction(cfg)
        shape.collision_type = ROBOT_TYPE
        control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        grip = pymunk.PivotJoint(control, body, (0, 0), (0, 0))
        grip.max_bias = 0.0
        grip.max_force = cfg.robot_mass_kg * cfg.robot_accel_mps2
        # lateral grip on its own: the robot's centre may not slide across the drive direction
        slide = pymunk.GrooveJoint(control, body, (-GROOVE_M, 0.0), (GROOVE_M, 0.0), (0, 0))
        slide.max_bias = 0.0
        slide.max_force = cfg.robot_mass_kg * 9.81 * cfg.robot_lateral_grip_mu
        yaw = pymunk.GearJoint(control, body, 0.0, 1.0)
        yaw.max_bias = 0.0
        yaw.max_force = body.moment * cfg.robot_spin_accel_radps2
        self.space.add(body, shape, control, grip, slide, yaw)
        self.robots.append(body)
        self.controls.append(control)
        self.grips.append(grip)
        self.slides.append(slide)

    def _on_touch(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        robot_shape = arbiter.shapes[0]
        self.touches.append(self._shape_robot[robot_shape])
        self._on_wall(arbiter, space, data)

    def _on_wall(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        """A face (wall or robot) starts touching the ball: its friction stops most of the roll
        along the contact normal (a 3D ball's topspin into the face); the roll along the face is
        kept. Called before Chipmunk solves the impact, which then only changes the ball."""
        nx, ny = arbiter.normal
        ux, uy = self.roll.velocity
        lost = (1.0 - self.cfg.ball_face_roll_kept) * (ux * nx + uy * ny)
        self.roll.velocity = (ux - lost * nx, uy - lost * ny)

    # --- per step -----------------------------------------------------------------------
    def place(
        self, ball_xy: np.ndarray, robots: np.ndarray, ball_v: np.ndarray | None = None
    ) -> None:
        """Teleport the ball and robots ((6, 3) x, y, theta) and stop everything.

        A ball given a velocity `ball_v` is released without spin: it slides, then rolls.
        """
        self.ball.position = (float(ball_xy[0]), float(ball_xy[1]))
        self.ball.velocity = (0.0, 0.0) if ball_v is None else (float(ball_v[0]), float(ball_v[1]))
        self.ball.angular_velocity = 0.0
        self.roll.position = self.ball.position
        self.roll.velocity = (0.0, 0.0)
        for body, control, pose in zip(self.robots, self.controls, robots, strict=True):
            body.position = (float(pose[0]), float(pose[1]))
            body.angle = float(pose[2])
            body.velocity = (0.0, 0.0)
            body.angular_velocity = 0.0
            control.velocity = (0.0, 0.0)
            control.angular_velocity = 0.0
        self.space.reindex_shapes_for_body(self.ball)
        for body in self.robots:
            self.space.reindex_shapes_for_body(body)
        self.read()

    def read(self) -> np.ndarray:
        """Ball and robot bodies as (7, 6) [x, y, theta, vx, vy, omega]; row 0 is the ball.

        The velocities are the bodies' own; observations use finite differences instead.
        """
        link = self.link
        if link is not None:
            link.pull()
            records = link.records
        else:
            self._read_buf.clear()
            pb.get_space_bodies(self.space, BODY_FIELDS, self._read_buf)
            records = np.frombuffer(self._read_buf.float_buf(), dtype=np.float64)
            records = records.reshape(-1, STRIDE)
        full = records[self._state_index]  # a new array: the caller may keep or change it;
        # the drive's inputs are taken now: x, y, theta, vx, vy of each robot
        self._robot_state = full[1:, :5].copy()
        return full

    def step(self, wheel_mps: np.ndarray) -> None:
        """Advance one env step with (6, 2) [left, right] wheel rim speeds (world robot order).

        A differential drive turning at omega moves on an arc about a centre of rotation to
        its side. Each robot's control body is put on that centre (at distance u / omega from
        the robot), spinning at omega, so the points fixed to it
        sweep arcs and their velocities turn with the robot through every substep, with no
        Python per substep (u is the robot's mean forward speed over the step, predicted from
        its current speed and the drive's acceleration cap):
        - the grip (pivot) joint's anchor sits on the same radial line at v / omega, so the
          velocity it asks of the robot is the commanded v along the turning heading; its
          force cap gives the torque-limited acceleration;
        - the lateral-grip groove runs along the heading through the robot itself, so it
          holds the robot on its arc (no sideways slip) with a force cap of its own.
        Nearly straight commands use a translating control body instead. `drive` computes it,
        compiled, into the control bodies' records and the joints' anchors.
        """
        cfg = self.cfg
        wheels = np.asarray(wheel_mps, dtype=np.float64)
        self.touches.clear()
        link = self.link
        if link is not None:
            drive(
                wheels, self._robot_state, self._turn, self._dv_max,
                link.records, self.control_rows, link.anchors,
            )  # fmt: skip
            link.advance()
            return
        records, anchors = np.zeros((N_ROBOTS, STRIDE)), np.zeros((3, N_ROBOTS, 2))
        drive(wheels, self._robot_state, self._turn, self._dv_max, records, _ROWS, anchors)
        self._drive_public(records[:, STATE_COLS], anchors)
        for _ in range(cfg.substeps):
            self.space.step(self.substep_s)

    def _drive_public(self, bodies: np.ndarray, anchors: np.ndarray) -> None:
        """`step`'s drive through pymunk's properties (a pymunk that hides its internals):
        (6, 6) control bodies [x, y, angle, vx, vy, omega], (3, 6, 2) grips, grooves' starts
        and ends."""
        grips, starts, ends = anchors.tolist()
        for k, (control, grip, slide) in enumerate(
            zip(self.controls, self.grips, self.slides, strict=True)
        ):
            x, y, angle, vx, vy, spin = bodies[k].tolist()
            control.position, control.angle = (x, y), angle
            control.velocity, control.angular_velocity = (vx, vy), spin
            grip.anchor_a = tuple(grips[k])
            slide.groove_a = tuple(starts[k])
            slide.groove_b = tuple(ends[k])

    def stop_ball(self) -> None:
        """Zero the ball's velocity and its roll (rSim does this below 0.01 m/s)."""
        self.ball.velocity = (0.0, 0.0)
        self.ball.angular_velocity = 0.0
        self.roll.velocity = (0.0, 0.0)
        if self.link is not None:
            self.link.pull()  # the next drive writes every record back: keep them current


def _surface_friction(cfg: ArenaConfig) -> float:
    """Per-shape friction of robots and walls: Chipmunk multiplies the two shapes' values, so
    robot-robot and robot-wall contacts get cfg.robot_friction (rSim's default surface mu)."""
    return math.sqrt(cfg.robot_friction)


@jit
def drive(wheel_mps, robots, turn, dv_max, records, control_rows, anchors) -> None:
    """`Physics.step`'s drive: from the (6, 2) wheel rim speeds and the (6, 5) robots [x, y,
    theta, vx, vy] of the last read, each control body's x, y, angle, vx, vy, omega into row
    control_rows[k] of `records`, and the (3, 6, 2) grip anchors, groove starts and ends into
    `anchors`. The floats of the plain-Python drive it replaced, bit for bit (the C library's
    cos and sin; Python's min and max of two)."""
    for k in range(N_ROBOTS):
        left, right = wheel_mps[k, 0], wheel_mps[k, 1]
        speed = 0.5 * (left + right)
        omega = (right - left) * turn
        x, y, theta, vx, vy = robots[k, 0], robots[k, 1], robots[k, 2], robots[k, 3], robots[k, 4]
        cos_t, sin_t = math.cos(theta), math.sin(theta)
        forward = vx * cos_t + vy * sin_t  # current speed along the heading
        # the groove must move with the robot: at its mean speed over the step, which the
        # drive's force cap limits
        gap = speed - forward
        capped = gap if gap < dv_max else dv_max  # min(dv_max, gap)
        forward += 0.5 * (capped if capped > -dv_max else -dv_max)  # max(-dv_max, ...)
        row = records[control_rows[k]]
        row[_ANG] = 0.0  # the control body's angle is 0: the local offsets are world offsets
        row[_SPIN] = omega
        fast = abs(forward) if abs(forward) > abs(speed) else abs(speed)
        if abs(omega) * MAX_ARC_RADIUS_M > fast:
            # offsets from the centre of rotation are multiples of -n_left = (sin, -cos)
            robot_r, grip_r = forward / omega, speed / omega
            fx, fy = robot_r * sin_t, -robot_r * cos_t  # the robot, seen from the centre
            row[_POS], row[_POS + 1] = x - fx, y - fy
            row[_VEL], row[_VEL + 1] = 0.0, 0.0
            anchors[0, k, 0], anchors[0, k, 1] = grip_r * sin_t, -grip_r * cos_t
        else:
            fx = fy = 0.0
            row[_POS], row[_POS + 1] = x, y
            row[_VEL], row[_VEL + 1] = speed * cos_t, speed * sin_t
            anchors[0, k, 0], anchors[0, k, 1] = 0.0, 0.0
        gx, gy = GROOVE_M * cos_t, GROOVE_M * sin_t  # the groove runs along the heading
        anchors[1, k, 0], anchors[1, k, 1] = fx - gx, fy - gy
        anchors[2, k, 0], anchors[2, k, 1] = fx + gx, fy + gy
