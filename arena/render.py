"""Top-down RGB frames of a match, for Gymnasium's `render_mode="rgb_array"` and videos.

renderer = FieldRenderer(match.cfg)        # draws the static field, once
image = renderer.frame(match.state)        # (H, W, 3) uint8, a fresh array every call
image = render_match(match, renderer)      # the same, read from a Match

The image shows the world frame from above: x along the field to the right, y across it
upwards, the origin at the image centre, with the same margin (goal depth and wall) on all four
sides; the top margin holds the score, blue's goals in blue and yellow's in yellow. Robots are
squares of the robot size turned to their heading, in their team's colour, with a dark arrow
toward the front and their id (0-2) in the middle; the ball is an orange disc. Colours are the
Rerun replay's (`arena.replay`).

Pure numpy, anti-aliased by pixel coverage: the background is drawn once when the renderer is
built; a frame copies it and draws the bodies into small patches around them, about a
millisecond at the default 640 × 568 px.
"""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING

import numpy as np

from arena.config import ArenaConfig
from arena.physics import field_outline
from arena.replay import BALL_COLOUR, LINE_COLOUR, TEAM_COLOURS
from arena.state import R_THETA, R_X, R_Y, ROBOTS_PER_TEAM, TEAMS, WorldState

if TYPE_CHECKING:
    from arena.match import Match

DEFAULT_WIDTH = 640
RENDER_MODES: tuple[str, ...] = ("rgb_array",)  # what the envs' render_mode accepts (or None)
FIELD_COLOUR = (38, 120, 58)
GOAL_COLOUR = (30, 96, 46)  # the goals' floor, a shade darker than the field
SURROUND_COLOUR = (34, 34, 38)  # walls and everything outside them
MARK_COLOUR = (20, 20, 24)  # robot rims, heading arrows, ids, the ball's rim

# 3 × 5 pixel glyphs, scaled up by whole pixels: the digits, "-" and " "
_GLYPHS = {
    "0": "111101101101111", "1": "010110010010111", "2": "111001111100111",
    "3": "111001111001111", "4": "101101111001001", "5": "111100111001111",
    "6": "111100111101111", "7": "111001001001001", "8": "111101111101111",
    "9": "111101111001111", "-": "000000111000000", " ": "000000000000000",
}  # fmt: skip
# image rows and columns, and each pixel's offset (right, up) from a point, in px
_Patch = tuple[slice, slice, np.ndarray, np.ndarray]
_LINE_WIDTH_M = 0.005  # painted lines, but never thinner than 1.5 px


class FieldRenderer:
    """Draws `WorldState`s of one arena as (height, width, 3) uint8 RGB images.

    `width` (default 640) and `height` (default: from the field's aspect ratio, goals and walls
    included) must be even, as video encoders need. The static field is drawn once, here;
    `frame` only draws the ball, the robots and the score over a copy of it.
    """

    def __init__(
        self,
        cfg: ArenaConfig | None = None,
        *,
        width: int = DEFAULT_WIDTH,
        height: int | None = None,
    ) -> None:
        self.cfg = cfg if cfg is not None else ArenaConfig()
        cfg = self.cfg
        margin = cfg.goal_depth_m + cfg.wall_thickness_m
        extent_x, extent_y = cfg.field_length_m + 2 * margin, cfg.field_width_m + 2 * margin
        _check_size("width", width)
        if height is None:
            height = 2 * max(1, math.ceil(width * extent_y / extent_x / 2))
        _check_size("height", height)
        self.width, self.height = int(width), int(height)
        self.scale_px_per_m = min(self.width / extent_x, self.height / extent_y)
        self._band_px = (self.height / 2) - cfg.half_width_m * self.scale_px_per_m
        self._robot_px = cfg.robot_size_m * self.scale_px_per_m / 2  # half the side
        self._id_scale = max(1, round(self._robot_px / 6))
        self._score_scale = max(1, int(self._band_px * 0.5 / 5))
        self._background = _draw_field(self)
        self._background.setflags(write=False)

    @property
    def background(self) -> np.ndarray:
        """The static field (read-only), drawn once; every frame starts as a copy of it."""
        return self._background

    def to_pixel(self, x_m: float, y_m: float) -> tuple[int, int]:
        """The (row, column) of the pixel holding world point (x_m, y_m)."""
        col, row = self._to_image(x_m, y_m)
        return math.floor(row + 0.5), math.floor(col + 0.5)

    def frame(self, state: WorldState, score: tuple[int, int] | None = None) -> np.ndarray:
        """A new (height, width, 3) uint8 image of `state`; `score` (blue, yellow) defaults to
        the state's own."""
        out = self._background.copy()
        ball = state.ball
        self._draw_ball(out, float(ball[0]), float(ball[1]))
        poses = state.robots[:, [R_X, R_Y, R_THETA]].tolist()
        for row, (x, y, theta) in enumerate(poses):
            team, robot_id = divmod(row, ROBOTS_PER_TEAM)
            self._draw_robot(out, x, y, theta, TEAM_COLOURS[TEAMS[team]], robot_id)
        self._draw_score(out, state.score if score is None else score)
        return out

    # --- drawing ------------------------------------------------------------------------
    def _to_image(self, x_m: float, y_m: float) -> tuple[float, float]:
        """Continuous (column, row) image coordinates, pixel centres at whole numbers."""
        s = self.scale_px_per_m
        return self.width / 2 + x_m * s - 0.5, self.height / 2 - y_m * s - 0.5

    def _patch(self, col: float, row: float, radius: float) -> _Patch | None:
        """The image slices within `radius` px of (col, row), and each pixel's offset from it
        (right, up), or None when none of it is inside the image (or the point is not finite)."""
        if not (math.isfinite(col) and math.isfinite(row)):
            return None
        r0, r1 = max(0, math.floor(row - radius)), min(self.height, math.ceil(row + radius) + 1)
        c0, c1 = max(0, math.floor(col - radius)), min(self.width, math.ceil(col + radius) + 1)
        if r0 >= r1 or c0 >= c1:
            return None
        dx = np.arange(c0, c1, dtype=np.float32) - np.float32(col)
        dy = np.float32(row) - np.arange(r0, r1, dtype=np.float32)
        return slice(r0, r1), slice(c0, c1), dx[None, :], dy[:, None]

    def _draw_ball(self, out: np.ndarray, x: float, y: float) -> None:
        radius = self.cfg.ball_radius_m * self.scale_px_per_m
        patch = self._patch(*self._to_image(x, y), radius + 1)
        if patch is None:
            return
        rows, cols, dx, dy = patch
        dist = np.sqrt(dx * dx + dy * dy) - radius
        body = np.clip(0.5 - dist, 0.0, 1.0)
        inner = np.clip(0.5 - (dist + 1.0), 0.0, 1.0)  # a 1 px dark rim
        _blend(out[rows, cols], body, _mix(MARK_COLOUR, BALL_COLOUR, inner))

    def _draw_robot(self, out: np.ndarray, x: float, y: float, theta: float,
                    colour: tuple[int, int, int], robot_id: int) -> None:  # fmt: skip
        half = self._robot_px
        col, row = self._to_image(x, y)
        patch = self._patch(col, row, half * math.sqrt(2.0) + 1)
        if patch is None:
            return
        rows, cols, dx, dy = patch
        c, s = np.float32(math.cos(theta)), np.float32(math.sin(theta))
        u, v = dx * c + dy * s, dy * c - dx * s  # the robot's frame: u forward, v to its left
        dist = np.maximum(np.abs(u), np.abs(v)) - half
        body = np.clip(0.5 - dist, 0.0, 1.0)
        inner = np.clip(0.5 - (dist + max(1.0, 0.08 * half)), 0.0, 1.0)
        # the heading arrow: a triangle in the front part, its apex at the front face
        tip, base, wing = 0.92 * half, 0.5 * half, 0.5 * half
        slope = wing / (tip - base)
        edge = ((tip - u) * slope - np.abs(v)) / math.hypot(1.0, slope)
        arrow = np.clip(0.5 + np.minimum(u - base, edge), 0.0, 1.0)
        fill = _mix(_mix(MARK_COLOUR, colour, inner), MARK_COLOUR, arrow)
        _blend(out[rows, cols], body, fill)
        self._draw_text(out, str(robot_id), col, row, self._id_scale, MARK_COLOUR)

    def _draw_score(self, out: np.ndarray, score: tuple[int, int]) -> None:
        blue, yellow = (str(int(n)) for n in score)
        k = self._score_scale
        row = self._band_px / 2 - 0.5
        centre = self.width / 2 - 0.5
        dash = _text_mask(" - ", k).shape[1]
        self._draw_text(out, " - ", centre, row, k, LINE_COLOUR)
        left = centre - dash / 2 - _text_mask(blue, k).shape[1] / 2
        right = centre + dash / 2 + _text_mask(yellow, k).shape[1] / 2
        self._draw_text(out, blue, left, row, k, TEAM_COLOURS["blue"])
        self._draw_text(out, yellow, right, row, k, TEAM_COLOURS["yellow"])

    def _draw_text(self, out: np.ndarray, text: str, col: float, row: float, scale: int,
                   colour: tuple[int, int, int]) -> None:  # fmt: skip
        """`text` in pixel glyphs, centred on (col, row), clipped to the image."""
        mask = _text_mask(text, scale)
        h, w = mask.shape
        r0, c0 = round(row - (h - 1) / 2), round(col - (w - 1) / 2)
        rs, cs = max(0, -r0), max(0, -c0)
        re, ce = min(h, self.height - r0), min(w, self.width - c0)
        if rs < re and cs < ce:
            region = out[r0 + rs : r0 + re, c0 + cs : c0 + ce]
            region[mask[rs:re, cs:ce]] = colour


def render_match(match: Match, renderer: FieldRenderer) -> np.ndarray:
    """A frame of `match`'s current state (its score included); `match.reset` must have run."""
    return renderer.frame(match.state)


def checked_render_mode(render_mode: str | None) -> str | None:
    """An env's `render_mode` argument, or a ValueError naming the modes there are."""
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ValueError(
            f"unknown render_mode {render_mode!r}: expected None or one of {list(RENDER_MODES)}"
        )
    return render_mode


# --- helpers --------------------------------------------------------------------------------
def _check_size(name: str, value: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 2:
        raise ValueError(f"{name} must be an even integer of at least 2 px, got {value!r}")
    if value % 2:
        raise ValueError(f"{name} must be even (video encoders need it), got {value}")


def _mix(a: tuple | np.ndarray, b: tuple | np.ndarray, t: np.ndarray) -> np.ndarray:
    """Per pixel, colour `a` where t is 0 and `b` where t is 1: shape t.shape + (3,)."""
    a, b = np.asarray(a, np.float32), np.asarray(b, np.float32)
    return a + (b - a) * t[..., None]


def _blend(region: np.ndarray, alpha: np.ndarray, colour: np.ndarray) -> None:
    """Paint `colour` over the uint8 `region` with per-pixel coverage `alpha`, in place."""
    a = alpha[..., None]
    region[...] = (region * (1.0 - a) + colour * a + 0.5).astype(np.uint8)


@functools.lru_cache(maxsize=256)
def _text_mask(text: str, scale: int) -> np.ndarray:
    """A boolean (5·scale, (4·len - 1)·scale) mask of `text`, a blank column between glyphs."""
    glyphs = []
    for i, char in enumerate(text):
        bits = _GLYPHS.get(char, _GLYPHS[" "])
        glyph = np.array([int(b) for b in bits], dtype=bool).reshape(5, 3)
        if i:
            glyphs.append(np.zeros((5, 1), dtype=bool))
        glyphs.append(glyph)
    mask = np.concatenate(glyphs, axis=1) if glyphs else np.zeros((5, 0), dtype=bool)
    mask = np.kron(mask, np.ones((scale, scale), dtype=bool))
    mask.setflags(write=False)
    return mask


def _draw_field(renderer: FieldRenderer) -> np.ndarray:
    """The static layer: surround, field and goal floors, white lines and marks."""
    cfg, s = renderer.cfg, renderer.scale_px_per_m
    h, w = renderer.height, renderer.width
    xs = (np.arange(w, dtype=np.float32) + 0.5 - w / 2) / s
    ys = (h / 2 - np.arange(h, dtype=np.float32) - 0.5) / s
    x, y = np.meshgrid(xs, ys)
    image = np.empty((h, w, 3), dtype=np.float32)
    image[...] = SURROUND_COLOUR
    outline = np.array(field_outline(cfg))
    inside = _in_polygon(x, y, outline)
    image[inside] = FIELD_COLOUR
    image[inside & (np.abs(x) > cfg.half_length_m)] = GOAL_COLOUR
    # the coverage of all lines and marks: the union (max) of each one's, in its bounding box
    half_px = max(0.75, _LINE_WIDTH_M * s / 2)
    cover = np.zeros((h, w), dtype=np.float32)
    for a, b in _field_segments(cfg, outline):
        _cover_segment(renderer, cover, a, b, half_px)
    r = cfg.centre_radius_m
    patch = renderer._patch(*renderer._to_image(0.0, 0.0), r * s + half_px + 1)
    if patch is not None:
        rows, cols, dx, dy = patch
        ring = np.abs(np.sqrt(dx * dx + dy * dy) - r * s) - half_px
        np.maximum(cover[rows, cols], np.clip(0.5 - ring, 0.0, 1.0), out=cover[rows, cols])
    for mx, my in _field_marks(cfg):
        patch = renderer._patch(*renderer._to_image(mx, my), 2.0 * half_px + 1)
        if patch is not None:
            rows, cols, dx, dy = patch
            dot = np.sqrt(dx * dx + dy * dy) - 2.0 * half_px
            np.maximum(cover[rows, cols], np.clip(0.5 - dot, 0.0, 1.0), out=cover[rows, cols])
    image += (np.asarray(LINE_COLOUR, np.float32) - image) * cover[..., None]
    return (image + 0.5).astype(np.uint8)


def _field_segments(cfg: ArenaConfig, outline: np.ndarray) -> list[tuple]:
    """The straight lines: the outline (goals, 45° corners), halfway, goal lines, areas."""
    hl, hw, gw = cfg.half_length_m, cfg.half_width_m, cfg.goal_width_m / 2
    segments = [(outline[i], outline[(i + 1) % len(outline)]) for i in range(len(outline))]
    segments.append(((0.0, -hw), (0.0, hw)))
    segments += [((sx * hl, -gw), (sx * hl, gw)) for sx in (-1.0, 1.0)]
    areas = [(cfg.goal_area_depth_m, cfg.goal_area_width_m)]
    # a config with penalty areas (as the Rerun replay draws them) gets them drawn too
    depth = getattr(cfg, "penalty_area_depth_m", None)
    width = getattr(cfg, "penalty_area_width_m", None)
    if depth and width:
        areas.append((depth, width))
    for depth, width in areas:
        inner, half = hl - depth, width / 2
        for sx in (-1.0, 1.0):
            corners = [(sx * hl, half), (sx * inner, half), (sx * inner, -half), (sx * hl, -half)]
            segments += list(zip(corners[:-1], corners[1:], strict=True))
    return segments


def _field_marks(cfg: ArenaConfig) -> list[tuple[float, float]]:
    px, fx, fy = cfg.penalty_mark_x_m, cfg.free_ball_mark_x_m, cfg.free_ball_mark_y_m
    return [(0.0, 0.0), (-px, 0.0), (px, 0.0), (fx, fy), (-fx, fy), (-fx, -fy), (fx, -fy)]


def _cover_segment(renderer: FieldRenderer, cover: np.ndarray, a: tuple, b: tuple,
                   half_px: float) -> None:  # fmt: skip
    """Max `cover` with the coverage of the segment a-b (metres), `half_px` thick."""
    (ca, ra), (cb, rb) = renderer._to_image(*a), renderer._to_image(*b)
    pad = half_px + 1
    r0, r1 = (
        max(0, math.floor(min(ra, rb) - pad)),
        min(cover.shape[0], math.ceil(max(ra, rb) + pad) + 1),
    )
    c0, c1 = (
        max(0, math.floor(min(ca, cb) - pad)),
        min(cover.shape[1], math.ceil(max(ca, cb) + pad) + 1),
    )
    if r0 >= r1 or c0 >= c1:
        return
    px = np.arange(c0, c1, dtype=np.float32)[None, :] - np.float32(ca)
    py = np.arange(r0, r1, dtype=np.float32)[:, None] - np.float32(ra)
    ex, ey = cb - ca, rb - ra
    t = np.clip((px * ex + py * ey) / max(ex * ex + ey * ey, 1e-12), 0.0, 1.0)
    dist = np.sqrt((px - t * ex) ** 2 + (py - t * ey) ** 2) - half_px
    region = cover[r0:r1, c0:c1]
    np.maximum(region, np.clip(0.5 - dist, 0.0, 1.0), out=region)


def _in_polygon(x: np.ndarray, y: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd point-in-polygon test, vectorised over the points."""
    inside = np.zeros(x.shape, dtype=bool)
    for (x0, y0), (x1, y1) in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        if y0 == y1:
            continue
        crosses = (y0 > y) != (y1 > y)
        x_at = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
        inside ^= crosses & (x < x_at)
    return inside
