"""The two charts drawn as SVG text (no matplotlib): well-formed, escaped, and drawn where the
data says; and the tick helper they share."""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET

import pytest

from web import charts

SVG = "{http://www.w3.org/2000/svg}"


def parse(svg: str) -> ET.Element:
    """The chart as XML, after the checks every inline chart must pass."""
    assert svg.startswith("<svg ") and svg.endswith("</svg>")
    root = ET.fromstring(svg)
    assert root.tag == f"{SVG}svg"
    assert root.get("role") == "img" and root.get("class") == "chart"
    assert root[0].tag == f"{SVG}title" and root[0].text == root.get("aria-label")
    width, height = float(root.get("width")), float(root.get("height"))
    assert root.get("viewBox") == f"0 0 {width:g} {height:g}"
    assert not re.search(r"\sid=", svg)
    return root


def texts(root: ET.Element) -> list[str]:
    return [t.text for t in root.iter(f"{SVG}text")]


def tick_value(label: str) -> float:
    return float(label.replace("−", "-").replace(",", ""))


def ratings(n: int) -> str:
    """n agents, best first, evenly spread over -300..300, each with a 100-point interval."""
    elo = [300.0 - 600.0 * i / max(n - 1, 1) for i in range(n)]
    labels = [f"agent-{i}" for i in range(n)]
    return charts.ratings_chart(labels, elo, low=[e - 50 for e in elo], high=[e + 50 for e in elo])


def trend(n: int) -> str:
    return charts.kpi_trend_chart(
        [i % 4 for i in range(n)], [(i * 7) % 3 for i in range(n)],
        possession=[(i % 10) / 10 for i in range(n)],
    )  # fmt: skip


@pytest.mark.parametrize("n", [0, 1, 2, 50])
def test_the_ratings_chart_is_well_formed_svg(n):
    root = parse(ratings(n))
    assert root.get("aria-label") == "Elo ratings with 95 % intervals"
    assert len(root.findall(f".//{SVG}circle")) == n
    assert len(root.findall(f".//{SVG}rect")) == n
    shown = texts(root)
    assert "Elo (Bradley–Terry–Davidson), 95 % interval" in shown
    assert all(f"agent-{i}" in shown for i in range(n))


@pytest.mark.parametrize("n", [0, 1, 2, 200])
def test_the_kpi_trend_chart_is_well_formed_svg(n):
    root = parse(trend(n))
    assert root.get("aria-label") == "Goals and possession per match"
    shown = texts(root)
    for label in ("goals for", "against", "goals", "possession %", "match (in the order played)"):
        assert label in shown
    lines = [p.get("points").split() for p in root.iter(f"{SVG}polyline")]
    assert sorted(map(len, lines)) == sorted([2, 2, n, n, n])  # 2 legend samples, 3 series


def test_labels_are_escaped_and_long_ones_shortened():
    odd = '<b>Tom & "Jerry\'s"</b>'
    long = "a-very-long-agent-name-that-goes-on-and-on"
    svg = charts.ratings_chart([odd, long], [10.0, -10.0], low=[None, None], high=[None, None])
    assert "<b>" not in svg
    root = parse(svg)
    shown = texts(root)
    assert odd in shown  # back to the original text once parsed
    assert long[:27] + "…" in shown and long not in shown
    tips = [c.find(f"{SVG}title").text for c in root.iter(f"{SVG}circle")]
    assert tips[0].startswith(odd + ": ") and tips[1].startswith(long + ": ")  # in full


def test_a_dot_sits_further_right_the_higher_its_elo():
    elo = [250.0, 40.0, 39.0, 0.0, -3.5, -180.0, -600.0]
    svg = charts.ratings_chart([f"a{i}" for i in range(7)], elo, low=[None] * 7, high=[None] * 7)
    cx = [float(c.get("cx")) for c in parse(svg).iter(f"{SVG}circle")]
    assert cx == sorted(cx, reverse=True) and len(set(cx)) == len(cx)
    # and in any order given, by value (the chart keeps the given order top to bottom)
    shuffled = [elo[i] for i in (3, 0, 6, 1, 5, 2, 4)]
    svg = charts.ratings_chart(
        [f"a{i}" for i in range(7)], shuffled, low=[None] * 7, high=[None] * 7
    )
    cx = [float(c.get("cx")) for c in parse(svg).iter(f"{SVG}circle")]
    assert [e for _, e in sorted(zip(cx, shuffled, strict=True))] == sorted(shuffled)


def test_missing_bounds_draw_the_dot_alone():
    nan = float("nan")
    svg = charts.ratings_chart(
        ["both", "none", "nan", "low only", "high only"], [40.0, 20.0, 0.0, -20.0, -40.0],
        low=[10.0, None, nan, -30.0, None], high=[70.0, None, nan, None, -10.0],
    )  # fmt: skip
    root = parse(svg)
    assert len(root.findall(f".//{SVG}circle")) == 5
    (bar,) = root.findall(f".//{SVG}rect")  # only the row with both bounds
    dots = {c.find(f"{SVG}title").text.split(":")[0]: c for c in root.iter(f"{SVG}circle")}
    assert float(bar.get("y")) < float(dots["both"].get("cy")) < float(bar.get("y")) + 4
    x0, x1 = float(bar.get("x")), float(bar.get("x")) + float(bar.get("width"))
    assert x0 < float(dots["both"].get("cx")) < x1


def test_the_elo_axis_covers_every_dot_and_bound():
    elo, low, high = [512.0, 3.0, -77.0], [380.0, -40.0, -1234.0], [650.0, 44.0, None]
    root = parse(charts.ratings_chart(["a", "b", "c"], elo, low=low, high=high))
    ticks = [tick_value(t) for t in texts(root) if re.fullmatch(r"−?[\d,]+", t)]
    assert ticks[0] <= -1234 and ticks[-1] >= 650 and 0 in ticks
    assert len(ticks) <= 9


@pytest.mark.parametrize(
    ("elo", "low", "high"),
    [([0.0], [None], [None]), ([5.0, 5.0, 5.0], [5.0, 5.0, 5.0], [5.0, 5.0, 5.0])],
)
def test_all_equal_ratings_still_make_an_axis(elo, low, high):
    root = parse(charts.ratings_chart(["x"] * len(elo), elo, low=low, high=high))
    ticks = [tick_value(t) for t in texts(root) if re.fullmatch(r"−?[\d,.]+", t)]
    assert len(ticks) >= 2 and ticks[0] <= min(0, elo[0]) and ticks[-1] >= elo[0]
    assert len({c.get("cx") for c in root.iter(f"{SVG}circle")}) == 1


def x_labels(root: ET.Element) -> list[str]:
    """The x axis's tick labels: the centred group of numbers."""
    groups = [list(g) for g in root.iter(f"{SVG}g") if g.get("text-anchor") == "middle"]
    (labels,) = [[t.text for t in g] for g in groups if g and all(t.text[0].isdigit() for t in g)]
    return labels


def test_the_trend_axes_count_matches_and_goals_in_whole_numbers():
    root = parse(charts.kpi_trend_chart([0, 3, 1], [2, 0, 0], possession=[0.5, 0.25, 1.0]))
    numbers = [t for t in texts(root) if re.fullmatch(r"[\d.]+", t)]
    assert numbers == ["0", "1", "2", "3", "0", "20", "40", "60", "80", "100", "1", "2", "3"]
    assert x_labels(root) == ["1", "2", "3"]
    for n in (7, 10, 11, 150, 199, 200):  # whole, evenly spaced match numbers, ~10 at most
        matches = [int(t) for t in x_labels(parse(trend(n)))]
        assert 3 <= len(matches) <= 11 and matches[0] >= 1 and matches[-1] <= n
        assert len({b - a for a, b in zip(matches, matches[1:], strict=False)}) == 1


def test_a_trend_of_zeros_and_of_one_match():
    root = parse(charts.kpi_trend_chart([0], [0], possession=[0.0]))
    numbers = [t for t in texts(root) if t.isdigit()]
    assert numbers == ["0", "1", "0", "20", "40", "60", "80", "100", "1"]
    for polyline in root.iter(f"{SVG}polyline"):
        assert all(map(math.isfinite, map(float, re.split(r"[ ,]", polyline.get("points")))))


def test_series_of_different_lengths_are_refused():
    with pytest.raises(ValueError):
        charts.kpi_trend_chart([1, 2], [0], possession=[0.5, 0.5])
    with pytest.raises(ValueError):
        charts.ratings_chart(["a", "b"], [1.0], low=[None], high=[None])


@pytest.mark.parametrize(
    ("lo", "hi", "target", "integer"),
    [
        (0, 1, 5, False), (0, 100, 5, False), (-312, 287, 8, True), (0.3, 0.7, 5, False),
        (1e-5, 3.3e-5, 5, False), (1, 200, 10, True), (-1234, 5678, 8, True), (7, 7, 5, False),
        (0, 0, 5, True), (-0.004, 0.0031, 4, False), (1, 2, 10, True), (123456, 123789, 5, False),
    ],
)  # fmt: skip
def test_nice_ticks_cover_the_range_in_1_2_5_steps(lo, hi, target, integer):
    ticks = charts.nice_ticks(lo, hi, target=target, integer=integer)
    assert ticks[0] <= lo and ticks[-1] >= hi
    assert 2 <= len(ticks) <= target + 1
    steps = [b - a for a, b in zip(ticks, ticks[1:], strict=False)]
    step = steps[0]
    assert all(math.isclose(s, step, rel_tol=1e-9) for s in steps)
    mantissa = step / 10 ** math.floor(math.log10(step))
    assert min(abs(mantissa - m) for m in (1, 2, 5)) < 1e-9
    assert all(math.isclose(t / step, round(t / step), abs_tol=1e-9) for t in ticks)  # round
    if integer:
        assert step >= 1 and all(t == int(t) for t in ticks)


def test_nice_ticks_examples():
    assert charts.nice_ticks(0, 100) == [0, 20, 40, 60, 80, 100]
    assert charts.nice_ticks(-312, 287, target=8, integer=True) == list(range(-400, 301, 100))
    assert charts.nice_ticks(0.3, 0.7) == [0.3, 0.4, 0.5, 0.6, 0.7]
    assert charts.nice_ticks(0, 0, integer=True) == [-1, 0, 1]
    assert charts.nice_ticks(0.2, 0.1) == charts.nice_ticks(0.1, 0.2)
    with pytest.raises(ValueError):
        charts.nice_ticks(0, math.nan)
