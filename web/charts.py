"""The pages' charts: matplotlib figures (Agg, no pyplot) returned as inline SVG strings.

Each chart is drawn on its own `Figure`, saved as SVG with text as `<text>` (no embedded
fonts), stripped of its XML prologue and metadata, and given ids prefixed with the chart's
name, so several charts can share one page. The SVG keeps its natural size in pt and its
viewBox, so the stylesheet can let it shrink on narrow screens (`max-width: 100%; height:
auto`); it carries a `<title>` for screen readers. Nothing here reads the database.
"""

from __future__ import annotations

import collections
import functools
import io
import math
import re
import threading
from collections.abc import Callable, Hashable, Sequence
from html import escape
from typing import TYPE_CHECKING, Any

import matplotlib
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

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
    finished match): drawing costs 0.1-0.3 s of matplotlib per chart, a page view after the
    first none. Thread-safe (pages render in a thread pool); the least recently used entries
    go first. Concurrent first requests for one key build it once: the others wait for it."""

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


@_styled
def ratings_chart(
    labels: Sequence[str],
    elo: Sequence[float],
    *,
    low: Sequence[float | None],
    high: Sequence[float | None],
) -> str:
    """Each agent's Elo as a dot with its 95 % interval as a horizontal bar, best at the top.
    Intervals that are missing (None or NaN) are drawn as the dot alone."""
    n = len(labels)
    fig = _figure(height_in=0.9 + 0.32 * max(n, 1))
    ax = fig.add_subplot()
    ys = list(range(n))[::-1]
    for y, value, lo, hi in zip(ys, elo, low, high, strict=True):
        if _finite(lo) and _finite(hi):
            ax.plot([lo, hi], [y, y], color=BLUE, linewidth=2.2, solid_capstyle="butt", alpha=0.45)
            ax.plot([lo, lo], [y - 0.18, y + 0.18], color=BLUE, linewidth=1)
            ax.plot([hi, hi], [y - 0.18, y + 0.18], color=BLUE, linewidth=1)
        ax.plot([value], [y], "o", color=BLUE, markersize=5)
    ax.set_yticks(ys, [_short(label) for label in labels])
    ax.set_ylim(-0.7, n - 0.3)
    ax.set_xlabel("Elo (Bradley–Terry–Davidson), 95 % interval")
    ax.axvline(0, color=GRID, linewidth=1, zorder=0)
    _tidy(ax, grid_axis="x")
    return to_svg(fig, name="ratings", title="Elo ratings with 95 % intervals")


@_styled
def kpi_trend_chart(
    goals_for: Sequence[int], goals_against: Sequence[int], *, possession: Sequence[float]
) -> str:
    """Goals for and against (top) and possession % (bottom) per match, in the order played;
    the x axis counts the agent's matches 1..n."""
    xs = list(range(1, len(goals_for) + 1))
    fig = _figure(height_in=3.4)
    top, bottom = fig.subplots(2, 1, sharex=True)
    top.plot(xs, goals_for, "o-", color=BLUE, markersize=3, linewidth=1.2, label="goals for")
    top.plot(xs, goals_against, "s--", color=MUTED, markersize=3, linewidth=1, label="against")
    top.set_ylabel("goals")
    top.set_ylim(bottom=0, top=max([1, *goals_for, *goals_against]) + 0.5)
    top.legend(loc="upper left", frameon=False, ncols=2, fontsize=8)
    pct = [100.0 * p for p in possession]
    bottom.fill_between(xs, pct, color=BLUE, alpha=0.15, linewidth=0)
    bottom.plot(xs, pct, "o-", color=BLUE, markersize=3, linewidth=1.2)
    bottom.axhline(50, color=MUTED, linewidth=0.8, linestyle=":")
    bottom.set_ylim(0, 100)
    bottom.set_ylabel("possession %")
    bottom.set_xlabel("match (in the order played)")
    if xs:
        bottom.set_xlim(0.5, len(xs) + 0.5)
    bottom.xaxis.set_major_locator(MaxNLocator(integer=True))
    for ax in (top, bottom):
        _tidy(ax, grid_axis="y")
    return to_svg(fig, name="kpi-trend", title="Goals and possession per match")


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
