"""Fidelity of the pymunk model against the rSim reference dynamics (spec: "Reference dynamics
measured in rSim"), and its robustness under long random play.

Speeds are finite differences of successive poses over one 0.025 s env step, as rSim's numbers
and rSoccer's observations are; the bodies' own velocities are not used for the fidelity checks.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scenes import PARKED

from arena.config import DYNAMICS_VERSION, ArenaConfig, Mode
from arena.match import Match
from arena.physics import Physics, field_outline

CFG = ArenaConfig()
DT = CFG.dt_s
TOP = 1.198  # rSim's top wheel speed, m/s
HALF_SIDE = CFG.robot_size_m / 2.0
BALL_R = CFG.ball_radius_m

FAR_BALL = (0.45, 0.50)


def make_physics(
    robots: dict[int, tuple[float, float, float]] | None = None,
    ball_xy: tuple[float, float] = FAR_BALL,
    ball_v: tuple[float, float] | None = None,
) -> Physics:
    """A fresh Physics with the parked formation, some robots (world rows 0..5) moved."""
    poses = PARKED.copy()
    for i, pose in (robots or {}).items():
        poses[i] = pose
    physics = Physics(CFG)
    physics.place(np.array(ball_xy), poses, ball_v=None if ball_v is None else np.array(ball_v))
    return physics


def run(physics: Physics, wheels: np.ndarray, steps: int) -> np.ndarray:
    """Poses (steps + 1, 7, 3) [x, y, theta], row 0 the ball, starting with the current one."""
    poses = [physics.read()[:, :3].copy()]
    for _ in range(steps):
        physics.step(wheels)
        poses.append(physics.read()[:, :3].copy())
    out = np.array(poses)
    out[:, :, 2] = np.unwrap(out[:, :, 2], axis=0)
    return out


def fd_speed(poses: np.ndarray, row: int) -> np.ndarray:
    """Finite-difference speed of body `row` over each step, m/s."""
    d = np.diff(poses[:, row, :2], axis=0)
    return np.hypot(d[:, 0], d[:, 1]) / DT


def wheels_for(row: int, left: float, right: float) -> np.ndarray:
    w = np.zeros((6, 2))
    w[row] = (left, right)
    return w


def square_overlap_m(a: np.ndarray, b: np.ndarray, side: float = CFG.robot_size_m) -> float:
    """Penetration depth of two squares with poses [x, y, theta] (0 when apart).

    Separating-axis test: two convex polygons overlap iff their projections overlap on every
    face normal; the smallest projection overlap is the depth needed to separate them.
    """
    half = side / 2.0
    corners = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) * half
    polys = []
    for x, y, th in (a, b):
        rot = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
        polys.append(corners @ rot.T + (x, y))
    depth = math.inf
    for th in (a[2], a[2] + math.pi / 2, b[2], b[2] + math.pi / 2):
        axis = np.array([math.cos(th), math.sin(th)])
        pa, pb = polys[0] @ axis, polys[1] @ axis
        depth = min(depth, min(pa.max(), pb.max()) - max(pa.min(), pb.min()))
        if depth <= 0.0:
            return 0.0
    return depth


def robot_overlap_m(physics: Physics, i: int, j: int) -> float:
    """Penetration depth of world robots i and j in the physics' current state."""
    state = physics.read()
    return square_overlap_m(state[1 + i, :3], state[1 + j, :3])


# --- robot drive ------------------------------------------------------------------------------

RSIM_FORWARD = [0.052, 0.231, 0.422, 0.611, 0.800, 0.988, 1.163, 1.199]


def test_full_forward_from_rest_follows_rsim_curve() -> None:
    physics = make_physics({0: (-0.5, 0.0, 0.0)})
    speed = fd_speed(run(physics, wheels_for(0, TOP, TOP), 40), row=1)
    # rSim's curve gains ~0.19 m/s per step. 0.05 m/s per step is a quarter of one step's gain:
    # the two curves must agree to within a quarter-step (6 ms) of timing at every step, which
    # is the resolution a 40 Hz controller can notice.
    np.testing.assert_allclose(speed[: len(RSIM_FORWARD)], RSIM_FORWARD, atol=0.05, rtol=0)
    # top speed: rSoccer normalises speeds by 1.198 m/s, so it must hold within a few percent
    top = speed[-10:].mean()
    print(f"forward: {speed[:10].round(3)}, top {top:.4f}")
    assert top == pytest.approx(TOP, rel=0.03)
    assert np.ptp(speed[-10:]) < 0.01  # it stays there
    # rSim reaches 90 % at 0.175 s; 0.10-0.30 s allows ~3 steps either way
    t90 = (int(np.argmax(speed >= 0.9 * top)) + 1) * DT
    print(f"forward: 90 % of top speed at {t90:.3f} s")
    assert 0.10 <= t90 <= 0.30
    # it drives straight along its heading
    poses = run(physics, wheels_for(0, TOP, TOP), 1)
    assert abs(poses[-1, 1, 1]) < 1e-6 and abs(poses[-1, 1, 2]) < 1e-6


def test_full_opposite_wheels_spin_in_place() -> None:
    start = (-0.3, 0.0, 0.3)
    physics = make_physics({0: start})
    poses = run(physics, wheels_for(0, -TOP, TOP), 40)  # 1 s
    omega = np.diff(poses[:, 1, 2]) / DT
    # rSim spins at 29.7 rad/s; 3 % covers the spin-up and solver tolerance
    print(
        f"spin: {omega[-20:].mean():.3f} rad/s, drift {np.hypot(*(poses[-1, 1, :2] - start[:2]))}"
    )
    assert omega[-20:].mean() == pytest.approx(29.7, rel=0.03)
    assert omega[-1] > 0  # right wheel forward turns counter-clockwise
    # no translation: the centre stays within 1 mm for the whole second
    drift = np.hypot(poses[:, 1, 0] - start[0], poses[:, 1, 1] - start[1])
    assert drift.max() < 1e-3


def test_half_opposite_wheels_turn_in_place_at_half_rate() -> None:
    start = (0.0, 0.0, -1.0)
    physics = make_physics({2: start}, ball_xy=FAR_BALL)
    poses = run(physics, wheels_for(2, 0.5 * TOP, -0.5 * TOP), 40)
    omega = np.diff(poses[:, 3, 2]) / DT
    assert omega[-20:].mean() == pytest.approx(-29.7 / 2, rel=0.03)  # yaw is linear in dv
    drift = np.hypot(poses[:, 3, 0] - start[0], poses[:, 3, 1] - start[1])
    assert drift.max() < 1e-3


def test_no_sideways_slip_while_driving_and_turning() -> None:
    physics = make_physics({0: (-0.2, -0.1, 0.4)})
    poses = run(physics, wheels_for(0, 1.0 * TOP, 0.6 * TOP), 60)
    d = np.diff(poses[:, 1, :2], axis=0)
    moving = np.hypot(d[:, 0], d[:, 1]) / DT > 0.05
    assert moving.sum() >= 55
    course = np.arctan2(d[:, 1], d[:, 0])
    # on a circular arc the chord of a step points along the heading half-way through it, so
    # any difference is sideways slip; 3 degrees is a lateral speed of ~5 % of the forward one
    mid_heading = 0.5 * (poses[1:, 1, 2] + poses[:-1, 1, 2])
    err = np.abs(np.degrees(np.angle(np.exp(1j * (course - mid_heading)))))[moving]
    assert err.max() < 3.0, f"course off the mid-step heading by {err.round(2)} degrees"
    # and it really turns (right wheel slower: clockwise, on a circle of radius b(vl+vr)/2(vl-vr))
    omega = np.diff(poses[:, 1, 2]) / DT
    assert omega[-10:].mean() < -2.0


# --- ball ---------------------------------------------------------------------------------------


def rolling_ball_match(ball_xy, ball_v) -> Match:
    match = Match(ArenaConfig(mode=Mode.MATCH, match_steps=100_000))
    match.reset(seed=0)
    match._physics.place(np.array(ball_xy), PARKED.copy(), ball_v=np.array(ball_v))
    return match


def test_rolling_ball_decelerates_and_stops() -> None:
    # along y = 0, far from every parked robot: released at 0.84 m/s it slides for a step and
    # rolls on at 0.6 m/s (5/7 of 0.84), which carries it 1.29 m, from x = -0.65 to about 0.66
    match = rolling_ball_match((-0.65, 0.0), (0.6 * 7 / 5, 0.0))
    xy = [match._physics.read()[0, :2].copy()]
    body_v = []
    for _ in range(200):
        match.step(np.zeros((3, 2)), np.zeros((3, 2)))
        xy.append(match._physics.read()[0, :2].copy())
        body_v.append(match._physics.read()[0, 3:5].copy())
    xy, body_v = np.array(xy), np.array(body_v)
    speed = np.hypot(*np.diff(xy, axis=0).T) / DT
    assert speed[1] == pytest.approx(0.6, abs=0.01)  # rolling from the second step on
    # constant deceleration: a straight-line fit of speed against time over the rolling phase
    k = np.flatnonzero(speed > 0.05)[1:]
    slope = np.polyfit(k * DT, speed[k], 1)[0]
    print(f"rolling: deceleration {-slope:.4f} m/s^2")
    assert -slope == pytest.approx(0.14, rel=0.10)
    # stopped: a body speed below 0.01 m/s is zeroed at once, so after every step it is either
    # >= 0.01 or exactly 0, and once 0 it stays 0
    body_speed = np.hypot(body_v[:, 0], body_v[:, 1])
    zero = np.flatnonzero(body_speed == 0.0)
    assert zero.size > 0, "the ball never stopped"
    first_zero = int(zero[0])
    assert np.all(body_speed[:first_zero] >= 0.01)
    assert np.all(body_speed[first_zero:] == 0.0)
    assert first_zero < 190  # 0.6 / 0.14 = 4.3 s = 171 steps, and no free ball yet (> 300)
    # it stays put, bit for bit (xy[k + 1] is the pose after step k): its roll stopped too
    assert np.all(xy[first_zero + 1 :] == xy[first_zero + 1])
    # from the first rolling step it went as far as a 0.14 m/s^2 deceleration predicts
    # (0.6^2 / 0.28 = 1.29 m), within 10 %
    assert xy[-1, 0] - xy[1, 0] == pytest.approx(0.6**2 / (2 * 0.14), rel=0.10)
    assert abs(xy[-1, 1]) < 1e-9
    # the state's finite-difference velocity of a resting ball is exactly zero
    assert np.all(match.state.ball[2:] == 0.0)


def test_released_ball_slides_then_rolls_like_rsim() -> None:
    # rSim: released at 1.0 m/s, 0.85 over the first step, then about 0.71 m/s once rolling
    # (a solid sphere keeps 5/7 of its speed), then 0.14 m/s^2 of rolling deceleration
    physics = make_physics(ball_xy=(-0.6, 0.0), ball_v=(1.0, 0.0))
    speed = fd_speed(run(physics, np.zeros((6, 2)), 60), row=0)
    print(f"released: {speed[:6].round(4)}")
    # the first step is the slide, the one number the kinetic friction is calibrated to; 0.02
    # is a fifteenth of the 0.29 m/s the slide takes, and fails a slide half or twice as long
    assert speed[0] == pytest.approx(0.85, abs=0.02)
    # rolling: 5/7 = 0.714 less one step of rolling deceleration (0.0035); the spec's 0.71 is
    # given to two decimals, so 0.01
    assert speed[1] == pytest.approx(0.71, abs=0.01)
    k = np.arange(1, 60)
    slope, _ = np.polyfit(k * DT, speed[k], 1)
    assert -slope == pytest.approx(0.14, rel=0.10)
    # and it rolls: a straight line from the second step on, to within a solver's rounding
    np.testing.assert_allclose(speed[k], speed[1] + slope * (k - 1) * DT, atol=1e-4)


@pytest.mark.parametrize("release_mps", [0.3, 2.0])
def test_released_ball_rolls_at_five_sevenths_at_any_speed(release_mps: float) -> None:
    # the slide-to-roll loss of a sphere is a ratio, not an amount: 5/7 of any release speed,
    # less the rolling deceleration of the steps since (1 % of the speed)
    physics = make_physics(ball_xy=(-0.6, 0.0), ball_v=(release_mps, 0.0))
    speed = fd_speed(run(physics, np.zeros((6, 2)), 6), row=0)
    assert speed[5] + 0.14 * 5 * DT == pytest.approx(release_mps * 5 / 7, rel=0.01)


def test_ball_rebounds_from_side_wall() -> None:
    # a ball rolling straight at the +y wall at 0.85 m/s (released at 0.85 x 7/5 m/s, 0.2 m
    # away: it slides for a step and rolls for about eight more before it gets there)
    physics = make_physics(ball_xy=(0.0, 0.65 - BALL_R - 0.2), ball_v=(0.0, 0.85 * 7 / 5 + 0.03))
    poses = run(physics, np.zeros((6, 2)), 30)
    vy = np.diff(poses[:, 0, 1]) / DT
    top = int(np.argmax(poses[:, 0, 1]))  # the pose nearest the wall: the impact is within a
    v_in = vy[top - 2]  # step of it, so this step is whole before it
    v_out = -vy[top + 1]  # and this one whole after it, the slide included
    assert v_in == pytest.approx(0.85, abs=0.02)
    ratio = v_out / v_in
    print(f"rebound: in {v_in:.4f} out {v_out:.4f} ratio {ratio:.3f} ({vy[top - 3 : top + 4]})")
    # rSim: out at 0.28 m/s, a ratio of 0.33. Here, with the nominal bounce 0.5, a face that
    # kept none of the roll would give 0.41, one that kept all of it 0.13, no slide 0.5: 10 %
    assert ratio == pytest.approx(0.28 / 0.85, rel=0.10)
    assert -vy[top + 2] == pytest.approx(v_out - 0.14 * DT, abs=1e-3)  # rolling on at once
    assert np.all(np.abs(np.diff(poses[:, 0, 0])) < 1e-9)  # no sideways kick from the wall


def push(steps_pushing: int | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """A robot at full speed pushes a resting ball 0.4 m ahead of its start; it stops driving
    `steps_pushing` steps after the ball starts to move (never if None). Returns the ball's and
    the robot's speed per step and the step in which the ball starts to move."""
    physics = make_physics({0: (-0.5, 0.0, 0.0)}, ball_xy=(-0.1, 0.0))
    poses = run(physics, wheels_for(0, TOP, TOP), 30)
    hit = int(np.flatnonzero(fd_speed(poses, 0) > 0)[0])
    if steps_pushing is not None:
        physics = make_physics({0: (-0.5, 0.0, 0.0)}, ball_xy=(-0.1, 0.0))
        driving = run(physics, wheels_for(0, TOP, TOP), hit + steps_pushing)
        poses = np.concatenate([driving, run(physics, np.zeros((6, 2)), 30)[1:]])
    return fd_speed(poses, 0), fd_speed(poses, 1), hit


def test_robot_at_full_speed_pushes_resting_ball_at_its_speed() -> None:
    # the robot starts 0.4 m behind the ball: top speed after ~0.2 m of run-up
    ball_v, robot_v, hit = push()
    assert robot_v[hit - 1] == pytest.approx(TOP, rel=0.01)  # at top speed when it hits
    # the impact is inelastic: robot and ball share the robot's momentum (0.153 / 0.196 of its
    # speed), then the drive brings both back to top speed within three steps, spinning the
    # ball's roll up as it pushes. From then on the ball moves at the robot's speed (rSim: 1.20
    # m/s, a push, not a kick): 10 %
    leave = ball_v[hit + 3 : hit + 8]
    np.testing.assert_allclose(leave, TOP, rtol=0.10)
    print(f"push: ball {ball_v[hit : hit + 8].round(4)} robot {robot_v[hit : hit + 8].round(4)}")


def test_a_pushed_ball_rolls_on_at_the_pushing_speed() -> None:
    # pushed for three steps, the ball is rolling at the robot's speed: when the robot stops, it
    # rolls on at ~1.18 m/s (rSim: leaves at 1.20 m/s; 3 %), not at 5/7 of it as a kicked ball
    ball_v, robot_v, hit = push(steps_pushing=3)
    assert robot_v[hit + 6] < 0.8  # braking: the ball has left it
    print(f"pushed then left: ball {ball_v[hit : hit + 8].round(4)}")
    assert ball_v[hit + 4] == pytest.approx(TOP, rel=0.03)
    # a one-step tap leaves it sliding: it rolls on slower (0.82 m/s), but faster than 5/7 of
    # the speed the impact alone gives it (the shared momentum, 0.153 / 0.196 of TOP)
    tapped, _, _ = push(steps_pushing=1)
    shared = CFG.robot_mass_kg / (CFG.robot_mass_kg + CFG.ball_mass_kg) * TOP
    assert 5 / 7 * shared < tapped[hit + 4] < ball_v[hit + 4] - 0.2


# --- dynamics version ------------------------------------------------------------------------


def test_the_arena_config_carries_its_dynamics_version() -> None:
    # the slide-to-roll ball is version 2; a config stored before the field existed was
    # recorded by the first arena
    assert DYNAMICS_VERSION == 2 and ArenaConfig().dynamics_version == DYNAMICS_VERSION
    assert ArenaConfig.from_dict(CFG.to_dict()) == CFG
    old = CFG.to_dict()
    del old["dynamics_version"]
    assert ArenaConfig.from_dict(old).dynamics_version == 1
    assert ArenaConfig.from_dict({**old, "dynamics_version": 1}).dynamics_version == 1
    for bad in (0, DYNAMICS_VERSION + 1, 1.0, True, "2"):
        with pytest.raises(ValueError, match="dynamics_version must be an integer from 1 to 2"):
            ArenaConfig(dynamics_version=bad)


# --- robot-robot ------------------------------------------------------------------------------


def test_robot_driving_into_resting_robot_never_overlaps() -> None:
    physics = make_physics({0: (-0.4, 0.0, 0.0), 3: (-0.15, 0.0, math.pi / 2)})
    wheels = wheels_for(0, TOP, TOP)
    overlaps, b_start = [], physics.read()[4, :2].copy()
    a_speed = []
    prev_a = physics.read()[1, :2].copy()
    for _ in range(40):
        physics.step(wheels)
        overlaps.append(robot_overlap_m(physics, 0, 3))
        a = physics.read()[1, :2].copy()
        a_speed.append(np.hypot(*(a - prev_a)) / DT)
        prev_a = a
    # they do meet (the gap of 0.175 m closes in ~8 steps)
    assert np.hypot(*(physics.read()[1, :2] - physics.read()[4, :2])) < 0.1
    # the pushed robot moves, or the pusher is held back
    pushed = np.hypot(*(physics.read()[4, :2] - b_start)) > 0.02
    stopped = np.mean(a_speed[-10:]) < 0.5 * TOP
    assert pushed or stopped
    print(f"robot into robot: max overlap {max(overlaps) * 1e3:.3f} mm, pushed {pushed}")
    # Chipmunk resolves contacts softly; 3 mm (4 % of the 75 mm side) is the most it may sink
    assert max(overlaps) < 3e-3, f"robots overlapped by {max(overlaps) * 1e3:.2f} mm"


def test_head_on_robots_never_overlap() -> None:
    physics = make_physics({1: (-0.2, 0.02, 0.0), 4: (0.2, -0.02, math.pi)})
    wheels = np.zeros((6, 2))
    wheels[1] = wheels[4] = (TOP, TOP)
    worst = 0.0
    for _ in range(60):
        physics.step(wheels)
        worst = max(worst, robot_overlap_m(physics, 1, 4))
    state = physics.read()
    assert abs(state[2, 0] - state[5, 0]) < 0.09  # pressed together
    print(f"head-on: max overlap {worst * 1e3:.3f} mm")
    # as above: 3 mm. Closing at 2 x 1.198 m/s they move 12 mm per 5 ms substep
    assert worst < 3e-3, f"robots overlapped by {worst * 1e3:.2f} mm"


# --- long random play -----------------------------------------------------------------------

OUTLINE = np.array(field_outline(CFG))
EDGES_A, EDGES_B = OUTLINE, np.roll(OUTLINE, -1, axis=0)


def wall_clearance_m(xy: np.ndarray) -> np.ndarray:
    """Signed distance of points (n, 2) from the walls' inner faces: positive inside."""
    ab = EDGES_B - EDGES_A  # (16, 2)
    ap = xy[:, None, :] - EDGES_A[None]  # (n, 16, 2)
    t = np.clip((ap * ab).sum(-1) / (ab * ab).sum(-1), 0.0, 1.0)
    dist = np.linalg.norm(ap - t[..., None] * ab, axis=-1).min(axis=1)
    # even-odd ray casting for inside/outside
    y0, y1 = EDGES_A[:, 1], EDGES_B[:, 1]
    crosses = (y0 > xy[:, 1:2]) != (y1 > xy[:, 1:2])
    x_at = EDGES_A[:, 0] + (xy[:, 1:2] - y0) * (EDGES_B[:, 0] - EDGES_A[:, 0]) / np.where(
        y1 == y0, 1.0, y1 - y0
    )
    inside = (crosses & (xy[:, 0:1] < x_at)).sum(axis=1) % 2 == 1
    return np.where(inside, dist, -dist)


def in_field_or_goal(xy: np.ndarray, tol: float = 0.0) -> np.ndarray:
    """The brief's region for centres: field rectangle less the 45° corners, or a goal."""
    ax, ay = np.abs(xy[:, 0]), np.abs(xy[:, 1])
    field = (ax <= 0.75 + tol) & (ay <= 0.65 + tol) & (ax + ay <= 1.318 + tol)
    goal = (ax > 0.75) & (ax <= 0.85 + tol) & (ay < 0.2 + tol)
    return field | goal


def chase_actions(state, noise: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each team's (3, 2) actions: keepers wander on OU noise, robots 1 and 2 chase the ball
    towards the goal they attack (so goals, kickoffs and free balls all happen), plus noise."""
    wheels = noise.copy()
    rows = np.array([1, 2, 4, 5])
    sign = np.array([state.attack_sign("blue")] * 2 + [state.attack_sign("yellow")] * 2)
    ball = state.ball[:2]
    goal = np.stack([0.8 * sign, np.zeros(4)], axis=1)
    to_goal = goal - ball
    to_goal /= np.linalg.norm(to_goal, axis=1, keepdims=True)
    target = ball - 0.06 * to_goal
    x, y, th = state.robots[rows, 0], state.robots[rows, 1], state.robots[rows, 2]
    err = np.angle(np.exp(1j * (np.arctan2(target[:, 1] - y, target[:, 0] - x) - th)))
    back = np.abs(err) > math.pi / 2
    err = np.where(back, np.angle(np.exp(1j * (err - math.pi))), err)
    v = np.where(back, -0.8, 0.8)
    chase = np.clip(np.stack([v - err, v + err], axis=1), -1.0, 1.0)
    wheels[rows] = 0.7 * chase + 0.3 * noise[rows]
    # world [left, right] to each team's frame: yellow's frame is mirrored (wheels swapped)
    blue, yellow = wheels[:3], wheels[3:]
    if state.attack_sign("blue") < 0:
        blue = blue[:, ::-1]
    if state.attack_sign("yellow") < 0:
        yellow = yellow[:, ::-1]
    return blue, yellow


def random_play(steps: int, seed: int, mode: Mode = Mode.MATCH) -> dict:
    match = Match(ArenaConfig(mode=mode, match_steps=steps))
    result = match.reset(seed=seed)
    rng = np.random.default_rng(seed)
    noise = np.zeros((6, 2))
    balls = np.empty((steps, 2))
    robots = np.empty((steps, 6, 2))
    finite = True
    worst_overlap, worst_lasting, kinds = 0.0, 0.0, {}
    pairs = np.array(list(itertools.combinations(range(6), 2)))
    previous: dict[tuple[int, int], float] = {}
    for k in range(steps):
        # Ornstein-Uhlenbeck noise: smooth random wheel commands, with full-range excursions
        noise += -0.15 * noise + 0.15 * rng.standard_normal((6, 2))
        np.clip(noise, -1.0, 1.0, out=noise)
        blue, yellow = chase_actions(result.state, noise)
        if k % 97 == 0:  # now and then plain uniform random actions for everyone
            blue, yellow = rng.uniform(-1, 1, (3, 2)), rng.uniform(-1, 1, (3, 2))
        result = match.step(blue, yellow)
        for e in result.events:
            kinds[e.kind] = kinds.get(e.kind, 0) + 1
        raw = match._physics.read()
        finite &= bool(np.isfinite(raw).all()) and bool(np.isfinite(result.state.robots).all())
        balls[k] = raw[0, :2]
        robots[k] = raw[1:, :2]
        # robot pairs whose centres are closer than the squares' diagonal may touch
        d = np.linalg.norm(raw[1 + pairs[:, 0], :2] - raw[1 + pairs[:, 1], :2], axis=1)
        current = {}
        for i, j in pairs[d < CFG.robot_size_m * math.sqrt(2.0)]:
            overlap = robot_overlap_m(match._physics, i, j)
            current[i, j] = overlap
            worst_overlap = max(worst_overlap, overlap)
            # the smaller of two consecutive steps: an overlap that outlives one env step
            worst_lasting = max(worst_lasting, min(overlap, previous.get((i, j), 0.0)))
        previous = current
    assert result.truncated
    return {
        "balls": balls,
        "robots": robots.reshape(-1, 2),
        "finite": finite,
        "overlap": worst_overlap,
        "lasting_overlap": worst_lasting,
        "kinds": kinds,
        "score": result.score,
    }


def check_random_play(out: dict) -> None:
    assert out["finite"], "NaN or inf in the physics state"
    # every centre inside the field or a goal (robots: 5 mm for soft contacts against walls)
    assert in_field_or_goal(out["balls"]).all()
    assert in_field_or_goal(out["robots"], tol=0.005).all()
    # no tunnelling: the ball stays a radius clear of every wall face and a robot's centre half
    # a side clear (a square's faces are at least that far from its centre). As between robots
    # (below), Chipmunk finds a contact after moving the bodies, so a ball struck at up to
    # ~2.4 m/s sinks up to 12 mm into a wall at the end of that substep; the next substeps push
    # it out. So: at most 12 mm at an impact, and never over 5 mm for two steps running (a ball
    # squeezed into a wall by a robot at full drive). A tunnel shows as a clearance below zero.
    ball_clear = wall_clearance_m(out["balls"])
    robot_clear = wall_clearance_m(out["robots"])
    ball_lasting = np.maximum(ball_clear[1:], ball_clear[:-1])  # the larger of two steps
    print(
        f"random play: ball clearance {ball_clear.min():.5f} (over two steps "
        f"{ball_lasting.min():.5f}; radius {BALL_R}), robot clearance {robot_clear.min():.5f} "
        f"(half side {HALF_SIDE}), max robot overlap {out['overlap'] * 1e3:.3f} mm (over two "
        f"steps {out['lasting_overlap'] * 1e3:.3f} mm), score {out['score']}, "
        f"events {out['kinds']}"
    )
    assert ball_clear.min() > BALL_R - 0.012, ball_clear.min()
    assert ball_lasting.min() > BALL_R - 0.005, ball_lasting.min()
    assert robot_clear.min() > HALF_SIDE - 0.005, robot_clear.min()
    # the run exercised the rules: goals with kickoffs, and free balls
    kinds = out["kinds"]
    assert kinds.get("goal", 0) >= 1 and kinds.get("kickoff", 0) >= kinds["goal"]
    assert kinds.get("free_ball", 0) >= 1
    assert kinds.get("touch", 0) >= 10
    # Chipmunk finds contacts after it moves the bodies, so at the end of a substep in which two
    # robots meet they overlap by up to their closing speed x 5 ms: 2 x 1.198 m/s head-on plus
    # spinning corners (29.7 rad/s x 0.053 m) is at most ~28 mm, and 1.4 m/s, a typical
    # impact, is 7 mm. The next substeps push them apart (90 % of an overlap per substep).
    # So: no impact overlap beyond 15 mm, and none that outlives one env step by over a few mm
    # (5 mm: robots squeezed against each other and a wall by two drives at full force).
    assert out["overlap"] < 15e-3, f"robots overlapped by {out['overlap'] * 1e3:.2f} mm"
    lasting = out["lasting_overlap"]
    assert lasting < 5e-3, f"robots stayed overlapped by {lasting * 1e3:.2f} mm over two steps"


def test_random_play_5k_steps_stays_sane() -> None:
    check_random_play(random_play(5_000, seed=3))


def test_random_play_in_official_mode_plays_its_rules() -> None:
    out = random_play(6_000, seed=21, mode=Mode.OFFICIAL)
    check_random_play(out)
    kinds = out["kinds"]
    assert kinds.get("half_time") == 1
    assert kinds.get("penalty", 0) + kinds.get("goal_kick", 0) >= 1, kinds


@pytest.mark.slow
def test_random_play_100k_steps_stays_sane() -> None:
    check_random_play(random_play(100_000, seed=11))


def test_square_overlap_helper() -> None:
    assert square_overlap_m(np.array([0, 0, 0.0]), np.array([0.07, 0, 0.0])) == pytest.approx(0.005)
    assert square_overlap_m(np.array([0, 0, 0.0]), np.array([0.08, 0, 0.0])) == 0.0
    # a diamond whose corner pokes 2 mm into a face: sqrt(2) * half + half = d + 0.002
    d = CFG.robot_size_m / 2 * (1 + math.sqrt(2)) - 0.002
    got = square_overlap_m(np.array([0, 0, 0.0]), np.array([d, 0, math.pi / 4]))
    assert got == pytest.approx(0.002)


def test_wall_clearance_helper() -> None:
    pts = np.array([[0.0, 0.0], [0.74, 0.0], [0.80, 0.0], [0.0, 0.70], [0.66, 0.66]])
    got = wall_clearance_m(pts)
    np.testing.assert_allclose(got[:4], [0.65, 0.11, 0.05, -0.05], atol=1e-12)
    assert got[4] < 0  # beyond the 45° corner


def test_public_pymunk_fallback_matches_the_direct_c_calls(monkeypatch) -> None:
    # physics.py calls Chipmunk's setters directly when pymunk exposes them; the fallback through
    # pymunk's public properties must give the very same trajectory
    import arena.physics as physics_module

    def trajectory() -> np.ndarray:
        match = Match(ArenaConfig(mode=Mode.MATCH, match_steps=300))
        match.reset(seed=5)
        rng = np.random.default_rng(5)
        states = []
        for _ in range(300):
            result = match.step(rng.uniform(-1, 1, (3, 2)), rng.uniform(-1, 1, (3, 2)))
            states.append(np.concatenate([result.state.ball, result.state.robots.ravel()]))
        return np.array(states)

    direct = trajectory()
    monkeypatch.setattr(physics_module, "chipmunk_lib", lambda: None)
    fallback = physics_module.Physics(CFG)
    assert fallback.link is None  # pymunk's properties and Space.step, not C calls
    np.testing.assert_allclose(trajectory(), direct, rtol=0, atol=1e-12)
