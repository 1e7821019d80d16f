"""The pages' charts, returned as inline SVG strings.

Two ways of drawing, by how often a chart is drawn. The charts that a tournament or the
ladder redraws every few seconds, `ratings_chart` (the leaderboard and the ladder, on each new
board), `kpi_trend_chart` (an agent's page, each time the agent finishes a match) and
`rating_history_chart` (an agent's page, on each new ladder rating), are built directly as
SVG text, without a lock: a matplotlib figure holds the GIL (and the rc lock) for 50 ms to
over a second, and every request waiting meanwhile pays for it; the string builders take a
millisecond or two. The charts drawn once per finished match (`possession_timeline`,
`zones_heatmap`) stay matplotlib figures (Agg, no pyplot) drawn under `_styled` and turned
into inline SVG by `to_svg`, and are kept in an `SvgCache`.

Either way the result is one `<svg role="img" aria-label=... class="chart">` element with a
`<title>` first, no XML prologue and no metadata, text as `<text>` (no embedded fonts), and
ids (if any) prefixed with the chart's name, so several charts can share one page. It keeps
its natural size and a viewBox, so the stylesheet can let it shrink on narrow screens
(`max-width: 100%; height: auto`). Nothing here reads the database.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import io
import itertools
import math
import re
import threading
import unicodedata
from collections.abc import Callable, Hashable, Sequence
from html import escape
from typing import TYPE_CHECKING, Any

import matplotlib
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from analytics.kpis import RESTART_KINDS

if TYPE_CHECKING:
    import pandas as pd

BLUE = "#1f6feb"
YELLOW = "#d4a10b"
INK = "#1d2433"
MUTED = "#6b7385"
GRID = "#e3e7ee"
TEAM_COLOURS = {"blue": BLUE, "yellow": YELLOW}
_RC = {
    "svg.fonttype": "none",
    "svg.hashsalt": "vsss-league",  # stable ids: the same data gives the same SVG
    "font.family": "sans-serif",
    "font.sans-serif": ["DejaVu Sans"],  # matplotlib's own font: short CSS, known metrics
    "font.size": 9,
    "axes.edgecolor": MUTED,
    "axes.labelcolor": INK,
    "xtick.color": MUTED,
    "ytick.color": MUTED,
    "text.color": INK,
}
_RC_LOCK = threading.Lock()
_ID = re.compile(r'\sid="([^"]+)"')
_REF = re.compile(r'(?:href="|url\()#([^")]+)')


def _styled(chart: Callable[..., str]) -> Callable[..., str]:
    """Draw inside the house rc settings (artists read them when created, not when saved).
    rcParams are process-wide and pages render in a thread pool, so one chart at a time."""

    @functools.wraps(chart)
    def wrapper(*args, **kwargs) -> str:
        with _RC_LOCK, matplotlib.rc_context(_RC):
            return chart(*args, **kwargs)

    return wrapper


class SvgCache:
    """Drawn charts (or whole pages) by a key that fixes their data (a league version, a
    finished match): a matplotlib chart costs 0.1-0.3 s to draw (the direct SVG ones a few
    ms), a page view after the first nothing. Thread-safe (pages render in a thread pool);
    the least recently used entries go first. Concurrent first requests for one key build it
    once: the others wait for it."""

    def __init__(self, size: int = 256) -> None:
        self.size = size
        self._items: collections.OrderedDict[Hashable, Any] = collections.OrderedDict()
        self._lock = threading.Lock()
        self._building: dict[Hashable, threading.Lock] = {}  # key -> held while it is built

    def get(self, key: Hashable, build: Callable[[], Any] | None = None) -> Any:
        """The value kept under `key`; if there is none, `build()` is kept and returned (or
        None, without `build`). While one thread builds a key, others asking for it wait."""
        while True:
            with self._lock:
                if key in self._items:
                    self._items.move_to_end(key)
                    return self._items[key]
                if build is None:
                    return None
                busy = self._building.get(key)
                if busy is None:
                    busy = self._building[key] = threading.Lock()
                    busy.acquire()
                    break
            with busy:  # someone else is building it: wait, then look again
                pass
        try:
            value = build()
            self.put(key, value)
            return value
        finally:
            with self._lock:
                del self._building[key]
            busy.release()

    def put(self, key: Hashable, value: Any) -> None:
        with self._lock:
            self._items[key] = value
            self._items.move_to_end(key)
            while len(self._items) > self.size:
                self._items.popitem(last=False)


def possession_segments(events: pd.DataFrame, *, steps: int) -> list[tuple[str, int, int]]:
    """(team, first step, last step) ranges of ball control, replayed from a match's events
    (league.queries.events_frame) by analytics.kpis' rule: a `possession` event at step s
    starts a range at s, the next one ends it at its step - 1, a restart at r ends it at r;
    the ranges' lengths add up to `analytics.kpis.possession_steps`."""
    marks = events[(events["kind"] == "possession") | events["kind"].isin(RESTART_KINDS)]
    marks = marks.sort_values("step", kind="stable")
    segments: list[tuple[str, int, int]] = []
    holder, since = None, 0
    for step, kind, team in zip(marks["step"], marks["kind"], marks["team"], strict=True):
        step = min(int(step), steps + 1)
        if holder is not None:
            last = step - 1 if kind == "possession" else min(step, steps)
            segments.append((holder, since, last))
        holder, since = (team, step) if kind == "possession" else (None, step)
    if holder is not None:
        segments.append((holder, since, steps))
    return [(team, a, b) for team, a, b in segments if b >= a and team in TEAM_COLOURS]


# --- drawn directly as SVG: the charts a tournament redraws every few seconds -----------------
_WIDTH = 672  # px: the 7 in of the matplotlib charts at 96 px/in
_FONT_PX = 12  # the 9 pt of the matplotlib charts
_FONT_FAMILY = "system-ui, -apple-system, Segoe UI, Roboto, Helvetica, Arial, sans-serif"


def ratings_chart(
    labels: Sequence[str],
    elo: Sequence[float],
    *,
    low: Sequence[float | None],
    high: Sequence[float | None],
) -> str:
    """Each agent's Elo as a dot with its 95 % interval as a horizontal bar, best at the top.
    Intervals that are missing (None or NaN) are drawn as the dot alone."""
    rows = list(zip(labels, elo, low, high, strict=True))
    names = [_short(str(label)) for label in labels]
    row_px = 26
    left = 18 + math.ceil(max(map(_text_px, names), default=_FONT_PX))
    box = _Box(left, 10, _WIDTH - 24, 10 + row_px * max(len(rows), 1))
    values = [0.0, *(float(v) for row in rows for v in row[1:] if _finite(v))]  # 0: its line
    ticks = nice_ticks(min(values), max(values), target=8, integer=True)
    x = _scale(ticks[0], ticks[-1], box.x0, box.x1)
    ys = [box.y0 + (i + 0.5) * row_px for i in range(len(rows))]
    out = _x_axis(box, ticks, x, labels=True, grid=True)
    out.append(_path(f"M{x(0):.1f} {box.y0:.1f}V{box.y1:.1f}", MUTED, 1, 'stroke-opacity=".55"'))
    out.append(_path("".join(f"M{box.x0 - 4:.1f} {y:.1f}h4" for y in ys), MUTED, 0.8))
    out.append(
        _texts([(box.x0 - 7, y, name) for y, name in zip(ys, names, strict=True)], anchor="end")
    )
    bars, ends, dots = [], [], []
    for y, (label, value, lo, hi) in zip(ys, rows, strict=True):
        tip = f"{label}: {_number(value)}"
        if _finite(lo) and _finite(hi):
            a, b = sorted((x(float(lo)), x(float(hi))))
            bars.append(f'<rect x="{a:.1f}" y="{y - 2:.1f}" width="{b - a:.1f}" height="4"/>')
            ends.append(f"M{a:.1f} {y - 5:.1f}v10M{b:.1f} {y - 5:.1f}v10")
            tip += f" [{_number(lo)}, {_number(hi)}]"
        if _finite(value):
            dots.append(
                f'<circle cx="{x(float(value)):.1f}" cy="{y:.1f}" r="3.5">'
                f"<title>{escape(tip)}</title></circle>"
            )
    out.append(f'<g fill="{BLUE}" fill-opacity=".45">{"".join(bars)}</g>')
    out.append(_path("".join(ends), BLUE, 1))
    out.append(f'<g fill="{BLUE}">{"".join(dots)}</g>')
    out.append(_spines(box))
    xlabel = "Elo (Bradley–Terry–Davidson), 95 % interval"
    out.append(_texts([((box.x0 + box.x1) / 2, box.y1 + 40, xlabel)], anchor="middle"))
    return _svg("Elo ratings with 95 % intervals", box.y1 + 48, out)


def kpi_trend_chart(
    goals_for: Sequence[int], goals_against: Sequence[int], *, possession: Sequence[float]
) -> str:
    """Goals for and against (top) and possession % (bottom) per match, in the order played;
    the x axis counts the agent's matches 1..n."""
    n = len(goals_for)
    if not len(goals_against) == len(possession) == n:
        raise ValueError("goals_for, goals_against and possession differ in length")
    goals, share = _Box(58, 30, _WIDTH - 16, 150), _Box(58, 172, _WIDTH - 16, 282)
    x = _scale(0.5, max(n, 1) + 0.5, goals.x0, goals.x1)
    xs = [x(i) for i in range(1, n + 1)]
    ticks = nice_ticks(1, max(n, 1), target=10, integer=True)  # 10 labels at most
    xticks = [t for t in ticks if 1 <= t <= max(n, 1)]
    dot = min(5.0, max(2.0, 0.6 * (goals.x1 - goals.x0) / max(n, 1)))  # marker size, px
    # goals: integer ticks, 0 to the most scored + 0.5
    most = max([1, *goals_for, *goals_against])
    gy = _scale(0, most + 0.5, goals.y1, goals.y0)
    out = _y_axis(goals, [t for t in nice_ticks(0, most, integer=True) if t <= most], gy)
    out += _x_axis(goals, xticks, x, labels=False)
    for series, style in ((goals_against, _AGAINST), (goals_for, _FOR)):
        out += _series(list(zip(xs, map(gy, series), strict=True)), style, size=dot)
    out += _legend(goals.x0 + 8, goals.y0 - 16)
    out.append(_spines(goals))
    # possession: 0-100 %, a light area under the line, a dotted line at 50
    py = _scale(0, 100, share.y1, share.y0)
    pct = [min(max(100.0 * float(p), 0.0), 100.0) if _finite(p) else 0.0 for p in possession]
    points = list(zip(xs, map(py, pct), strict=True))
    out += _y_axis(share, nice_ticks(0, 100), py)
    out += _x_axis(share, xticks, x, labels=True)
    if points:
        area = [(points[0][0], share.y1), *points, (points[-1][0], share.y1)]
        out.append(f'<polygon points="{_points(area)}" fill="{BLUE}" fill-opacity=".15"/>')
    fifty = f"M{share.x0:.1f} {py(50):.1f}H{share.x1:.1f}"
    out.append(_path(fifty, MUTED, 0.9, 'stroke-dasharray="1.5 2.5"'))
    out += _series(points, _FOR, size=dot)
    out.append(_spines(share))
    for box, label in ((goals, "goals"), (share, "possession %")):
        out.append(_texts([(16, (box.y0 + box.y1) / 2, label)], anchor="middle", rotate=True))
    xlabel = "match (in the order played)"
    out.append(_texts([((share.x0 + share.x1) / 2, share.y1 + 40, xlabel)], anchor="middle"))
    return _svg("Goals and possession per match", share.y1 + 48, out)


def rating_history_chart(
    matches_seen: Sequence[int],
    rating: Sequence[float],
    *,
    low: Sequence[float | None],
    high: Sequence[float | None],
) -> str:
    """An agent's ladder rating as it was computed over time (the agent page's chart): its Elo
    at each snapshot as a line with dots, its 95 % interval as a light band, against the
    ladder's recorded matches when the snapshot was taken (oldest first). A snapshot with a
    missing bound has no band; one alone between two such draws a bar."""
    n = len(matches_seen)
    if not len(rating) == len(low) == len(high) == n:
        raise ValueError("matches_seen, rating, low and high differ in length")
    box = _Box(64, 14, _WIDTH - 16, 214)
    seen = [float(s) for s in matches_seen]
    xticks = nice_ticks(min(seen, default=0.0), max(seen, default=1.0), target=8, integer=True)
    x = _scale(xticks[0], xticks[-1], box.x0, box.x1)
    values = [float(v) for v in (*rating, *low, *high) if _finite(v)] or [0.0]
    yticks = nice_ticks(min(values), max(values), target=6, integer=True)
    y = _scale(yticks[0], yticks[-1], box.y1, box.y0)
    out = _y_axis(box, yticks, y) + _x_axis(box, xticks, x, labels=True)
    # the band, one polygon per run of snapshots with both bounds
    run: list[tuple[float, float, float]] = []
    for i in range(n + 1):
        if i < n and _finite(low[i]) and _finite(high[i]):
            run.append((x(seen[i]), y(float(low[i])), y(float(high[i]))))
            continue
        if len(run) > 1:
            edge = [(a, hi) for a, _, hi in run] + [(a, lo) for a, lo, _ in reversed(run)]
            out.append(f'<polygon points="{_points(edge)}" fill="{BLUE}" fill-opacity=".15"/>')
        elif run:
            a, lo, hi = run[0]
            out.append(_path(f"M{a:.1f} {lo:.1f}V{hi:.1f}", BLUE, 1.2, 'stroke-opacity=".5"'))
        run = []
    points = [(x(s), y(float(r))) for s, r in zip(seen, rating, strict=True) if _finite(r)]
    dot = min(5.0, max(2.5, 0.6 * (box.x1 - box.x0) / max(n, 1)))
    out += _series(points, _FOR, size=dot)
    out.append(_spines(box))
    out.append(_texts([(18, (box.y0 + box.y1) / 2, "Elo")], anchor="middle", rotate=True))
    xlabel = "ladder matches recorded when the rating was computed"
    out.append(_texts([((box.x0 + box.x1) / 2, box.y1 + 40, xlabel)], anchor="middle"))
    return _svg("Ladder rating over time, with 95 % intervals", box.y1 + 48, out)


def nice_ticks(lo: float, hi: float, *, target: int = 5, integer: bool = False) -> list[float]:
    """Evenly spaced round values covering [lo, hi] (the first <= lo, the last >= hi): the
    step is 1, 2 or 5 x 10^k (>= 1 with `integer`), the smallest that needs at most `target`
    intervals (2 at least). A range of one value is widened around it first."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"tick range must be finite, not [{lo}, {hi}]")
    lo, hi = min(lo, hi), max(lo, hi)
    if hi - lo <= 1e-12 * max(abs(lo), abs(hi), 1.0):
        pad = abs(lo) * 0.1 or 1.0
        lo, hi = lo - pad, hi + pad
    target = max(target, 2)
    exponent = math.floor(math.log10((hi - lo) / target))
    for step in (m * 10.0**e for e in itertools.count(exponent) for m in (1, 2, 5)):
        if integer and step < 1:
            continue
        # the tolerance: 0.3 / 0.1 is 2.9999999999999996
        first, last = math.floor(lo / step + 1e-9), math.ceil(hi / step - 1e-9)
        if last - first <= target:
            break
    digits = _decimals(step)
    ticks = [round(k * step, digits) for k in range(first, last + 1)]
    if ticks[0] > lo:  # what the tolerance let through: rounding, one ulp or so
        ticks.insert(0, round(ticks[0] - step, digits))
    if ticks[-1] < hi:
        ticks.append(round(ticks[-1] + step, digits))
    return ticks


@_styled
def possession_timeline(
    segments: Sequence[tuple[str, int, int]], *, steps: int, dt_s: float
) -> str:
    """Which team controlled the ball over the match: one bar per (team, first, last) step
    range (inclusive), on a sim-time axis; gaps are loose balls and restarts."""
    fig = _figure(height_in=1.5)
    ax = fig.add_subplot()
    for row, team in enumerate(("yellow", "blue")):
        spans = [((a - 1) * dt_s, (b - a + 1) * dt_s) for t, a, b in segments if t == team]
        ax.broken_barh(spans, (row - 0.35, 0.7), facecolors=TEAM_COLOURS[team])
    ax.set_yticks([0, 1], ["yellow", "blue"])
    ax.set_ylim(-0.6, 1.6)
    ax.set_xlim(0, max(steps, 1) * dt_s)
    ax.set_xlabel("sim time (s)")
    _tidy(ax, grid_axis="x")
    return to_svg(fig, name="possession", title="Ball possession over time, by team")


@_styled
def zones_heatmap(zones: Sequence[float], *, side: str, label: str) -> str:
    """Share of ball time in each of the 6 x 6 zones (arena.zones numbering: index = column
    * 6 + row, in the team's frame), drawn with the team's own goal on the left."""
    from arena.zones import ZONES_X, ZONES_Y

    grid = [[0.0] * ZONES_X for _ in range(ZONES_Y)]
    for index, value in enumerate(zones[: ZONES_X * ZONES_Y]):
        col, row = divmod(index, ZONES_Y)
        grid[row][col] = float(value)
    peak = max((v for line in grid for v in line), default=0.0) or 1.0
    fig = _figure(width_in=3.4, height_in=3.0)
    ax = fig.add_subplot()
    cmap = "Blues" if side == "blue" else "YlOrBr"
    ax.imshow(grid, origin="lower", cmap=cmap, vmin=0, vmax=peak, aspect="auto")
    for row in range(ZONES_Y):
        for col in range(ZONES_X):
            value = grid[row][col]
            colour = "white" if value > 0.6 * peak else INK
            ax.text(col, row, f"{100 * value:.0f}", ha="center", va="center", color=colour,
                    fontsize=7)  # fmt: skip
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_xlabel("own goal  →  opponent's goal")
    ax.set_title(f"{_short(label)} ({side}): ball time %", fontsize=9)
    for spine in ax.spines.values():
        spine.set_visible(False)
    return to_svg(fig, name=f"zones-{side}", title=f"Ball time per zone for {label} ({side})")


def score_colour(score: float | None) -> str:
    """A CSS background for a head-to-head cell: red (0, lost all) through a neutral grey
    (0.5) to green (1, won all); transparent when the pair never met."""
    if score is None or not _finite(score):
        return "transparent"
    score = min(max(float(score), 0.0), 1.0)
    hue = 120 * score  # 0 red, 60 amber, 120 green
    saturation = round(20 + 50 * abs(score - 0.5) * 2)
    return f"hsl({hue:.0f} {saturation}% 82%)"


def to_svg(fig: Figure, *, name: str, title: str) -> str:
    """The figure as an inline `<svg>` element (see the module docstring)."""
    buf = io.StringIO()
    with matplotlib.rc_context(_RC):
        fig.savefig(buf, format="svg", metadata={"Date": None}, bbox_inches="tight")
    svg = buf.getvalue()
    svg = svg[svg.index("<svg") :]
    svg = re.sub(r"<metadata>.*?</metadata>\s*", "", svg, flags=re.S)
    referenced = set(_REF.findall(svg))
    # ids nobody refers to are dropped; the rest get a per-chart prefix to stay unique
    svg = _ID.sub(lambda m: f' id="{name}-{m[1]}"' if m[1] in referenced else "", svg)
    svg = _REF.sub(lambda m: m[0].replace(f"#{m[1]}", f"#{name}-{m[1]}"), svg)
    head = f'<svg role="img" aria-label="{escape(title)}" class="chart"'
    return svg.replace("<svg", head, 1).replace(">", f"><title>{escape(title)}</title>", 1)


# --- internals ---------------------------------------------------------------------------------
def _figure(*, height_in: float, width_in: float = 7.0) -> Figure:
    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)  # the Agg canvas: no pyplot, no global figure manager
    return fig


def _tidy(ax, *, grid_axis: str) -> None:
    ax.spines[["top", "right"]].set_visible(False)
    ax.grid(axis=grid_axis, color=GRID, linewidth=0.8)
    ax.set_axisbelow(True)


def _finite(value: float | None) -> bool:
    return value is not None and math.isfinite(float(value))


def _short(label: str, limit: int = 28) -> str:
    return label if len(label) <= limit else label[: limit - 1] + "…"


# --- internals of the direct SVG ---------------------------------------------------------------
@dataclasses.dataclass(frozen=True, slots=True)
class _Box:
    """A plot area in px: x0 left, x1 right, y0 top, y1 bottom."""

    x0: float
    y0: float
    x1: float
    y1: float


@dataclasses.dataclass(frozen=True, slots=True)
class _Style:
    """How a series is drawn: its colour, line width and dashes, and its markers (the stroke's
    linecap: "round" draws dots, "square" squares)."""

    colour: str
    width: float
    dash: str | None
    marker: str


_FOR = _Style(BLUE, 1.6, None, "round")
_AGAINST = _Style(MUTED, 1.2, "4 3", "square")


def _svg(title: str, height: float, body: list[str]) -> str:
    t = escape(title)
    return (
        f'<svg xmlns="http://www.w3.org/2000/svg" role="img" aria-label="{t}" class="chart" '
        f'viewBox="0 0 {_WIDTH} {height:.0f}" width="{_WIDTH}" height="{height:.0f}" '
        f'font-family="{_FONT_FAMILY}" font-size="{_FONT_PX}"><title>{t}</title>'
        f"{''.join(body)}</svg>"
    )


def _scale(d0: float, d1: float, r0: float, r1: float) -> Callable[[float], float]:
    """The linear map of data [d0, d1] onto px [r0, r1]."""
    k = (r1 - r0) / ((d1 - d0) or 1.0)
    return lambda v: r0 + (v - d0) * k


def _x_axis(
    box: _Box, ticks: Sequence[float], x: Callable[[float], float], *, labels: bool,
    grid: bool = False,
) -> list[str]:  # fmt: skip
    """Tick marks under the box, with their labels and vertical grid lines if asked."""
    at = [f"M{x(t):.1f} " for t in ticks]
    out = [_path("".join(f"{m}{box.y0:.1f}V{box.y1:.1f}" for m in at), GRID, 0.8)] if grid else []
    out.append(_path("".join(f"{m}{box.y1:.1f}v4" for m in at), MUTED, 0.8))
    if labels:
        step = ticks[1] - ticks[0] if len(ticks) > 1 else 1.0
        items = [(x(t), box.y1 + 17, _tick(t, step)) for t in ticks]
        out.append(_texts(items, anchor="middle", fill=MUTED))
    return out


def _y_axis(box: _Box, ticks: Sequence[float], y: Callable[[float], float]) -> list[str]:
    """Horizontal grid lines, and tick marks with labels on the left edge."""
    step = ticks[1] - ticks[0] if len(ticks) > 1 else 1.0
    return [
        _path("".join(f"M{box.x0:.1f} {y(t):.1f}H{box.x1:.1f}" for t in ticks), GRID, 0.8),
        _path("".join(f"M{box.x0 - 4:.1f} {y(t):.1f}h4" for t in ticks), MUTED, 0.8),
        _texts([(box.x0 - 7, y(t), _tick(t, step)) for t in ticks], anchor="end", fill=MUTED),
    ]


def _spines(box: _Box) -> str:
    """The left and bottom edges (the top and right stay open)."""
    return _path(f"M{box.x0:.1f} {box.y0:.1f}V{box.y1:.1f}H{box.x1:.1f}", MUTED, 0.8)


def _series(points: Sequence[tuple[float, float]], style: _Style, *, size: float) -> list[str]:
    """A line through the points and a marker at each, the markers as one path of zero-length
    strokes: a few bytes a marker, for the agent page's 200 matches."""
    dash = f'stroke-dasharray="{style.dash}" ' if style.dash else ""
    line = (
        f'<polyline points="{_points(points)}" fill="none" stroke="{style.colour}" '
        f'stroke-width="{style.width}" {dash}stroke-linejoin="round"/>'
    )
    markers = "".join(f"M{x:.1f} {y:.1f}h0" for x, y in points)
    return [line, _path(markers, style.colour, size, f'stroke-linecap="{style.marker}"')]


def _legend(x: float, y: float) -> list[str]:
    out = []
    for dx, style, label in ((0, _FOR, "goals for"), (96, _AGAINST, "against")):
        out.append(_series([(x + dx, y), (x + dx + 22, y)], style, size=0)[0])
        out.append(_series([(x + dx + 11, y)], style, size=5)[1])
        out.append(_texts([(x + dx + 28, y, label)], anchor="start", size=11))
    return out


def _path(d: str, colour: str, width: float, extra: str = "") -> str:
    return (
        f'<path d="{d}" fill="none" stroke="{colour}" stroke-width="{width:.3g}"'
        f"{' ' + extra if extra else ''}/>"
    )


def _points(points: Sequence[tuple[float, float]]) -> str:
    return " ".join(f"{x:.1f},{y:.1f}" for x, y in points)


def _texts(
    items: Sequence[tuple[float, float, str]], *, anchor: str, fill: str = INK,
    rotate: bool = False, size: int | None = None,
) -> str:  # fmt: skip
    """A group of texts, each centred vertically on its (x, y) ("end" anchored: right
    aligned there); `rotate` turns each to read upwards about its point."""
    font = f' font-size="{size}"' if size else ""
    out = [f'<g text-anchor="{anchor}" fill="{fill}"{font}>']
    for x, y, text in items:
        turn = f' transform="rotate(-90 {x:.1f} {y:.1f})"' if rotate else ""
        out.append(f'<text x="{x:.1f}" y="{y:.1f}" dy=".35em"{turn}>{escape(text)}</text>')
    return "".join(out) + "</g>"


def _text_px(text: str) -> float:
    """A generous guess at the width of a label, without font metrics (em widths a little
    over DejaVu Sans', among the widest): m, w, their capitals and East Asian wide characters
    1, other capitals 0.8, the rest 0.62."""
    em = sum(
        1.0 if c in "mwMW@%" or unicodedata.east_asian_width(c) in "WF"
        else 0.8 if c.isupper() else 0.62
        for c in text
    )  # fmt: skip
    return _FONT_PX * em


def _decimals(step: float) -> int:
    return max(0, -math.floor(math.log10(step) + 1e-9))


def _tick(value: float, step: float) -> str:
    """A tick label with the decimals its step needs, thousands separated and a true minus
    sign (as matplotlib writes it)."""
    text = f"{abs(value):,.{_decimals(step)}f}"
    return ("−" if value < 0 and text.strip("0.,") else "") + text


def _number(value: float | None) -> str:
    return f"{float(value):,.0f}" if _finite(value) else "–"
