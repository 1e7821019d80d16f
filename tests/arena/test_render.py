"""rgb_array frames: the field drawn once, the bodies and the score drawn where they are."""

from __future__ import annotations

import math

import numpy as np
import pytest

from arena.config import ArenaConfig
from arena.match import Match
from arena.render import (
    FIELD_COLOUR,
    GOAL_COLOUR,
    MARK_COLOUR,
    SURROUND_COLOUR,
    FieldRenderer,
    render_match,
)
from arena.replay import BALL_COLOUR, LINE_COLOUR, TEAM_COLOURS
from arena.state import TEAMS, WorldState

CFG = ArenaConfig()
# world rows blue_0..2, yellow_0..2: x, y, theta; apart from each other and from the ball
POSES = np.array(
    [
        [-0.50, 0.00, 0.0],
        [-0.25, 0.30, 0.0],
        [-0.25, -0.30, 0.0],
        [0.50, 0.00, math.pi],
        [0.25, 0.30, math.pi],
        [0.25, -0.30, math.pi],
    ]
)
BALL = (0.0, 0.40)


@pytest.fixture(scope="module")
def renderer() -> FieldRenderer:
    return FieldRenderer(CFG)


def world(poses: np.ndarray = POSES, ball: tuple[float, float] = BALL,
          score: tuple[int, int] = (0, 0)) -> WorldState:  # fmt: skip
    robots = np.zeros((6, 6))
    robots[:, :3] = poses
    return WorldState(step=0, sim_time_s=0.0, ball=np.array([*ball, 0.0, 0.0]), robots=robots,
                      score=score)  # fmt: skip


def colour_at(image: np.ndarray, renderer: FieldRenderer, x: float, y: float) -> tuple:
    return tuple(int(c) for c in image[renderer.to_pixel(x, y)])


def is_line(colour: tuple) -> bool:
    """White-ish: a line's pixel, anti-aliased (a line between two pixel centres covers ~90 %
    of each)."""
    return all(abs(c - line) <= 25 for c, line in zip(colour, LINE_COLOUR, strict=True))


def near_bodies(renderer: FieldRenderer, *states: WorldState) -> np.ndarray:
    """Pixels within reach of any robot or the ball of `states`."""
    rows, cols = np.mgrid[: renderer.height, : renderer.width]
    mask = np.zeros((renderer.height, renderer.width), dtype=bool)
    reach = (CFG.robot_size_m * math.sqrt(0.5)) * renderer.scale_px_per_m + 2
    for state in states:
        for x, y in [state.ball[:2], *state.robots[:, :2]]:
            r, c = renderer.to_pixel(float(x), float(y))
            mask |= (rows - r) ** 2 + (cols - c) ** 2 <= reach**2
    return mask


def test_frame_is_an_even_sized_rgb_image_in_the_fields_proportions(renderer):
    image = renderer.frame(world())
    assert image.dtype == np.uint8
    assert image.shape == (renderer.height, renderer.width, 3) == (568, 640, 3)
    # goals and walls included: 1.50 + 2 * 0.125 m across, 1.30 + 2 * 0.125 m high
    assert renderer.scale_px_per_m == pytest.approx(640 / 1.75)
    tall = FieldRenderer(CFG, width=320)
    assert (tall.height, tall.width) == (284, 320)
    assert tall.frame(world()).shape == (284, 320, 3)


def test_the_world_frame_maps_x_right_y_up_origin_at_the_centre(renderer):
    # 640 / 1.75 px per metre; pixel centres at half-integers from the image's top left
    assert renderer.to_pixel(0.0, 0.0) == (284, 320)
    assert renderer.to_pixel(0.75, 0.65) == (46, 594)  # the +x, +y field corner
    assert renderer.to_pixel(-0.75, -0.65) == (521, 45)  # the mirror image: 639 - 594, 567 - 46
    poses = POSES.copy()
    poses[0] = (0.5, 0.4, 0.0)  # blue_0 to the upper right
    image = renderer.frame(world(poses))
    # its centre at column 320 + 0.5 * 365.7 - 0.5 = 502.4, row 284 - 0.4 * 365.7 - 0.5 = 137.2
    assert (image[130:145, 495:510] == TEAM_COLOURS["blue"]).all(axis=-1).sum() > 100


def test_the_field_goals_and_corners_are_where_the_config_puts_them(renderer):
    bg = renderer.background
    assert colour_at(bg, renderer, 0.4, 0.2) == FIELD_COLOUR
    for sx in (-1.0, 1.0):
        assert colour_at(bg, renderer, sx * 0.8, 0.0) == GOAL_COLOUR  # inside each goal
        assert colour_at(bg, renderer, sx * 0.8, 0.3) == SURROUND_COLOUR  # beside it
        assert colour_at(bg, renderer, sx * 0.73, 0.63) == SURROUND_COLOUR  # a 45° corner
        assert is_line(colour_at(bg, renderer, sx * 0.75, 0.5))  # the side of the field
        assert is_line(colour_at(bg, renderer, sx * 0.6, 0.1))  # the goal area's front
        assert is_line(colour_at(bg, renderer, sx * 0.75, 0.1))  # the goal line
    assert is_line(colour_at(bg, renderer, 0.0, 0.5))  # the halfway line
    assert is_line(colour_at(bg, renderer, 0.2, 0.0))  # the centre circle
    assert not is_line(colour_at(bg, renderer, 0.3, 0.0))


@pytest.mark.parametrize("size", [{"width": 641}, {"width": 0}, {"height": 101}, {"width": 2.0}])
def test_an_odd_or_bad_size_is_refused(size):
    with pytest.raises(ValueError, match="even"):
        FieldRenderer(CFG, **size)


def test_the_background_is_drawn_once_and_each_frame_changes_only_near_the_bodies(renderer):
    background = renderer.background
    assert not background.flags.writeable
    a, b = world(), world(POSES + [0.1, -0.05, 1.0], ball=(-0.3, -0.2))
    frame_a, frame_b = renderer.frame(a), renderer.frame(b)
    assert renderer.background is background  # the same array, never redrawn
    assert frame_a is not background and not np.shares_memory(frame_a, background)
    changed = (frame_a != frame_b).any(axis=-1)
    assert changed.any()
    assert not (changed & ~near_bodies(renderer, a, b)).any()
    # away from the bodies and the score, a frame is the background itself
    band = int(renderer.height / 2 - CFG.half_width_m * renderer.scale_px_per_m)
    still = ~near_bodies(renderer, a)
    still[:band] = False
    assert (frame_a[still] == background[still]).all()


@pytest.mark.parametrize("row", range(6))
def test_a_robot_shows_its_team_colour_where_it_is(renderer, row):
    poses = POSES.copy()
    poses[row, :2] = (0.31, -0.37)  # moved clear of the others
    team = TEAMS[row // 3]
    image = renderer.frame(world(poses))
    quarter = CFG.robot_size_m / 4  # a rear quarter: no arrow, no id digit there
    sign = 1.0 if poses[row, 2] == 0.0 else -1.0
    assert colour_at(image, renderer, 0.31 - sign * quarter, -0.37 + quarter) == TEAM_COLOURS[team]
    assert (
        colour_at(renderer.background, renderer, 0.31 - quarter, -0.37 + quarter)
        != (TEAM_COLOURS[team])
    )


def test_bodies_off_the_image_or_not_finite_are_left_out(renderer):
    poses = POSES.copy()
    poses[0, :2] = (5.0, 0.0)
    poses[1, :2] = (np.nan, 0.0)
    image = renderer.frame(world(poses, ball=(-0.74, 3.0)))
    assert image.shape == (renderer.height, renderer.width, 3)


def test_the_ball_is_orange_where_it_is(renderer):
    image = renderer.frame(world(ball=(-0.41, 0.27)))
    assert colour_at(image, renderer, -0.41, 0.27) == BALL_COLOUR
    assert colour_at(image, renderer, *BALL) != BALL_COLOUR


@pytest.mark.parametrize(
    ("theta", "ahead"), [(0.0, (1, 0)), (math.pi, (-1, 0)), (math.pi / 2, (0, 1))]
)
def test_the_heading_mark_is_in_front_of_the_robot(renderer, theta, ahead):
    poses = POSES.copy()
    poses[1] = (0.0, -0.2, theta)  # blue_1
    image = renderer.frame(world(poses))
    reach = 0.35 * CFG.robot_size_m
    front = (ahead[0] * reach, -0.2 + ahead[1] * reach)
    back = (-ahead[0] * reach, -0.2 - ahead[1] * reach)
    assert colour_at(image, renderer, *front) == MARK_COLOUR
    assert colour_at(image, renderer, *back) == TEAM_COLOURS["blue"]


def test_the_score_is_drawn_at_the_top_and_defaults_to_the_states(renderer):
    band = int(renderer.height / 2 - CFG.half_width_m * renderer.scale_px_per_m)
    nil, two_one = renderer.frame(world()), renderer.frame(world(), score=(2, 1))
    changed = (nil != two_one).any(axis=-1)
    assert changed[:band].any()
    assert not changed[band:].any()
    assert (renderer.frame(world(score=(2, 1))) == two_one).all()
    assert (renderer.frame(world(), score=(12, 0)) != two_one)[:band].any()


def test_a_real_match_renders(renderer):
    match = Match(ArenaConfig(match_steps=50))
    match.reset(seed=11)
    rng = np.random.default_rng(11)
    for _ in range(5):
        match.step(rng.uniform(-1, 1, (3, 2)), rng.uniform(-1, 1, (3, 2)))
    image = render_match(match, renderer)
    assert image.shape == (renderer.height, renderer.width, 3)
    assert (image == renderer.frame(match.state)).all()
    x, y = match.state.ball[:2].tolist()
    assert colour_at(image, renderer, x, y) == BALL_COLOUR
