"""Log a match to Rerun: a live match frame by frame, or a recorded trajectory in one go.

Entity paths, on the timelines `step` (a sequence) and `sim_time` (step × dt_s, a duration):

- `field/*`, static: `boundary` (walls, 45° corners, goals), `halfway`, `centre_circle`,
  `goal_lines`, `goal_areas` (`penalty_areas` if the config has them), `marks`;
- `ball` (a point of the ball's radius), `ball/trail`;
- `robots/<team>/<i>`: a heading segment and the oriented square, labelled "blue 0";
  `robots/<team>/<i>/centre` (its centre point, so positions read back exactly) and `.../trail`;
- `score` (a text document at each change), `events` (one text-log line per event);
- `stats/possession/blue`, `stats/possession/yellow` (running clock-time share of the steps so
  far), `stats/ball_speed` (m/s between consecutive frames), `stats/goal_difference`;
- given coach data: `coach/<team>/<i>/subtask` (at each change) and `coach/<team>/zones`, the
  6 × 6 zone probabilities as a tensor, rows +y first, columns from the team's own goal.

Restarts (kickoff, free ball, penalty, goal kick) re-place the bodies: trails start afresh there
and the ball speed is left out at those steps. `record_trajectory` sends whole columns: a
2000-step match takes a fraction of a second, where a `log` call per entity and frame takes
several. Rerun is imported only when used, so the arena runs without the SDK.
"""

from __future__ import annotations

import collections
import math
import os
import tempfile
import types
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from arena.config import ArenaConfig
from arena.state import ROBOTS_PER_TEAM, TEAMS
from arena.trajectory import Trajectory
from arena.zones import ZONES_X, ZONES_Y

if TYPE_CHECKING:
    import rerun as rr

RESTART_KINDS = frozenset({"kickoff", "free_ball", "penalty", "goal_kick"})
TEAM_COLOURS = {"blue": (30, 110, 255), "yellow": (250, 205, 0)}
BALL_COLOUR = (255, 130, 0)
LINE_COLOUR = (235, 235, 235)
_LEVELS = {
    **dict.fromkeys(("goal", "penalty"), "WARN"),
    **dict.fromkeys(("agent_error", "timeout", "invalid_action"), "ERROR"),
    **dict.fromkeys(("touch", "possession"), "DEBUG"),
    "forfeit": "CRITICAL",
}
_COMMON = frozenset({"kind", "step", "sim_time_s", "team", "robot", "x", "y"})
_ROBOTS = [(team, i) for team in TEAMS for i in range(ROBOTS_PER_TEAM)]
Coach = Mapping[str, Mapping[str, Any]]  # {"blue": {"subtasks": [...], "zones": (36,)}}


def _import_rerun() -> Any:
    try:
        import rerun as rr
    except ImportError as err:
        raise ImportError("replays need the Rerun SDK: pip install rerun-sdk") from err
    return rr


def match_blueprint() -> Any:
    """The layout a replay opens in: the field top-down, large, on the left; the score, the
    event log and the ball-speed, possession and goal-difference series on the right; the
    viewer's side panels collapsed (a visitor came to watch the match)."""
    import rerun.blueprint as rrb

    series = [rrb.TimeSeriesView(name=name, origin=f"/stats/{path}")
              for name, path in (("ball speed", "ball_speed"), ("possession", "possession"),
                                 ("goal difference", "goal_difference"))]  # fmt: skip
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(name="field", origin="/",
                              contents=["/field/**", "/robots/**", "/ball/**", "/coach/**"]),
            rrb.Vertical(
                rrb.TextDocumentView(name="score", origin="/score"),
                rrb.TextLogView(name="events", origin="/events"),
                *series,
                row_shares=[1, 3, 2, 2, 2],
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )  # fmt: skip


def open_recording(
    target: str, *, application_id: str = "vsss-league", recording_id: str | None = None
) -> rr.RecordingStream:
    """A recording sent to a spawned viewer ("spawn"), a running one (a "rerun://" or
    "rerun+http(s)://" URL) or saved to a file (any other target, e.g. "match.rrd"), with
    the match layout (`match_blueprint`) as its default."""
    rr = _import_rerun()
    recording = rr.RecordingStream(application_id, recording_id=recording_id)
    # replays run on sim time; the wall-clock timeline would only add bytes and nondeterminism
    recording.set_log_time_enabled(False)
    if target == "spawn":
        recording.spawn()
        recording.send_blueprint(match_blueprint(), make_active=False)
    elif target.startswith(("rerun://", "rerun+http://", "rerun+https://")):
        recording.connect_grpc(target)
        recording.send_blueprint(match_blueprint(), make_active=False)
    else:
        Path(target).parent.mkdir(parents=True, exist_ok=True)
        recording.save(target, default_blueprint=match_blueprint())
    return recording


def _field_strips(cfg: ArenaConfig) -> dict[str, list[np.ndarray]]:
    hl, hw = cfg.half_length_m, cfg.half_width_m
    gw, gd = cfg.goal_width_m / 2.0, cfg.goal_depth_m
    # the +x half of the walls, top corner round the goal to the bottom corner
    top = [(cfg.corner_sum_m - hw, hw), (hl, cfg.corner_sum_m - hl), (hl, gw), (hl + gd, gw)]
    right = np.array(top + [(x, -y) for x, y in reversed(top)])
    angles = np.linspace(0.0, 2.0 * math.pi, 65)
    strips = {
        "boundary": [np.concatenate([right, right[::-1] * (-1.0, 1.0), right[:1]])],
        "halfway": [np.array([(0.0, -hw), (0.0, hw)])],
        "centre_circle": [cfg.centre_radius_m * np.stack([np.cos(angles), np.sin(angles)], -1)],
        "goal_lines": [np.array([(s * hl, -gw), (s * hl, gw)]) for s in (-1.0, 1.0)],
        "goal_areas": _areas(cfg.goal_area_depth_m, cfg.goal_area_width_m, hl),
    }
    depth = getattr(cfg, "penalty_area_depth_m", None)
    width = getattr(cfg, "penalty_area_width_m", None)
    if depth and width:
        strips["penalty_areas"] = _areas(depth, width, hl)
    return {name: [s.astype(np.float32) for s in lines] for name, lines in strips.items()}


def _areas(depth: float, width: float, half_length: float) -> list[np.ndarray]:
    w, inner = width / 2.0, half_length - depth
    box = np.array([(half_length, w), (inner, w), (inner, -w), (half_length, -w)])
    return [box, box * (-1.0, 1.0)]


def _field_marks(cfg: ArenaConfig) -> np.ndarray:
    px, fx, fy = cfg.penalty_mark_x_m, cfg.free_ball_mark_x_m, cfg.free_ball_mark_y_m
    marks = [(0.0, 0.0), (-px, 0.0), (px, 0.0), (fx, fy), (-fx, fy), (-fx, -fy), (fx, -fy)]
    return np.array(marks, dtype=np.float32)


def _styles(cfg: ArenaConfig) -> dict[str, tuple[str, dict[str, Any]]]:
    # what stays the same all match, logged once as static: archetype and fields by path
    def style(kind: str, colour: tuple, radius: float, order: float, **more: Any) -> tuple:
        return kind, {"colors": colour, "radii": radius, "draw_order": order, **more}

    styles = {
        "ball": style("Points2D", BALL_COLOUR, cfg.ball_radius_m, 30.0),
        "ball/trail": style("LineStrips2D", BALL_COLOUR, 0.002, 10.0),
    }
    for team, i in _ROBOTS:
        path, colour = f"robots/{team}/{i}", TEAM_COLOURS[team]
        styles[path] = style("LineStrips2D", colour, 0.004, 20.0, labels=f"{team} {i}")
        styles[f"{path}/centre"] = style("Points2D", colour, 0.005, 21.0)
        styles[f"{path}/trail"] = style("LineStrips2D", colour, 0.002, 10.0)
    return styles


def _robot_outlines(poses: np.ndarray, size_m: float) -> np.ndarray:
    """(..., 7, 2) one line strip per (..., 3) x, y, theta pose: from the centre to the middle
    of the front face (the heading), then round the square's four corners back to it."""
    poses = np.asarray(poses, dtype=np.float32)
    h = size_m / 2.0
    local = np.array([(0.0, 0.0), (h, 0.0), (h, h), (-h, h), (-h, -h), (h, -h), (h, 0.0)])
    cos, sin = np.cos(poses[..., 2:3]), np.sin(poses[..., 2:3])
    x, y = local[:, 0], local[:, 1]
    world = np.stack([cos * x - sin * y, sin * x + cos * y], axis=-1)
    return (world + poses[..., None, :2]).astype(np.float32)


def _trails(xy: np.ndarray, restarts: np.ndarray, length: int) -> list[np.ndarray]:
    """Row r's trail: rows max(r - length + 1, the last restart at or before r) to r."""
    rows = np.arange(xy.shape[0])
    start = np.maximum(rows - length + 1, np.maximum.accumulate(np.where(restarts, rows, 0)))
    lengths = rows - start + 1
    ends = np.cumsum(lengths)
    flat = np.repeat(start - (ends - lengths), lengths) + np.arange(ends[-1])
    return np.split(xy[flat], ends[:-1])


def _as_dict(event: Any) -> dict[str, Any]:
    return event.to_dict() if hasattr(event, "to_dict") else dict(event)


def _event_line(event: Mapping[str, Any]) -> tuple[str, str]:
    """An event's text-log line, "step 12 goal blue 0 own_goal=False ... ball (x, y)", and level."""
    words = [f"step {event['step']}", event["kind"]]
    for key in ("team", "robot"):
        value = event.get(key)
        if value is not None and value == value:  # events read back through pandas: NaN, 1.0
            words.append(str(int(value)) if isinstance(value, float) else str(value))
    for key, value in event.items():
        if key not in _COMMON:
            words.append(f"{key}={value:.3f}" if isinstance(value, float) else f"{key}={value}")
    words.append(f"ball ({event.get('x', 0.0):.3f}, {event.get('y', 0.0):.3f})")
    return " ".join(words), _LEVELS.get(event["kind"], "INFO")


def _score_text(score: Sequence[int]) -> str:
    return f"blue {int(score[0])} : {int(score[1])} yellow"


def _zone_grid(zones: Sequence[float] | np.ndarray) -> np.ndarray:
    # zone index = column * 6 + row; shown as an image: +y row at the top, own goal at the left
    values = np.asarray(zones, dtype=np.float32).reshape(ZONES_X, ZONES_Y)
    return np.ascontiguousarray(values.T[::-1])


class _PossessionClock:
    """Steps each team has held the ball, replayed from the events as the detector counts
    them: a `possession` event's team holds from its step; a restart ends the hold once its
    own step is counted (the rules clear the holder after the detector has run)."""

    def __init__(self) -> None:
        self.holder: int | None = None
        self.held = [0, 0]

    def advance(self, step: int, events: Sequence[Mapping[str, Any]]) -> tuple[float, float]:
        """Count `step` (whose events these are) and return each team's share so far."""
        counted = step <= 0  # row 0, the reset, is not a step
        for event in events:
            if event["kind"] == "possession" and event.get("team") in TEAMS:
                self.holder = TEAMS.index(event["team"])
            elif event["kind"] in RESTART_KINDS:
                if not counted and self.holder is not None:
                    self.held[self.holder] += 1
                counted, self.holder = True, None
        if not counted and self.holder is not None:
            self.held[self.holder] += 1
        return (self.held[0] / step, self.held[1] / step) if step > 0 else (0.0, 0.0)


class ReplayLogger:
    """Logs a match to a recording: `log_frame` for a live match (it keeps the trails and
    running stats between calls), `log_trajectory` for a recorded one."""

    def __init__(self, recording: rr.RecordingStream, cfg: ArenaConfig, *, trail_steps: int = 40):
        if trail_steps < 1:
            raise ValueError(f"trail_steps must be at least 1, got {trail_steps}")
        self._rr = _import_rerun()
        self.recording, self.cfg, self.trail_steps = recording, cfg, trail_steps
        self._field_logged = False
        self._trails = [collections.deque(maxlen=trail_steps) for _ in range(7)]  # ball first
        self._clock = _PossessionClock()
        self._last_ball: np.ndarray | None = None
        self._last_score: tuple[int, int] | None = None
        self._last_subtasks: dict[str, str] = {}

    def log_field(self) -> None:
        """Log the static parts, once: field lines and marks, each body's colour and label."""
        if self._field_logged:
            return
        rr, log = self._rr, self.recording.log
        for name, strips in _field_strips(self.cfg).items():
            lines = rr.LineStrips2D(strips, colors=LINE_COLOUR, radii=0.004, draw_order=0.0)
            log(f"field/{name}", lines, static=True)
        marks = rr.Points2D(_field_marks(self.cfg), colors=LINE_COLOUR, radii=0.006)
        log("field/marks", marks, static=True)
        for path, (archetype, fields) in _styles(self.cfg).items():
            log(path, getattr(rr, archetype).from_fields(**fields), static=True)
        self._field_logged = True

    def log_frame(
        self,
        step: int,
        *,
        ball_xy: Sequence[float] | np.ndarray,
        robots: np.ndarray,
        score: Sequence[int],
        events: Sequence[Any] = (),
        coach: Coach | None = None,
    ) -> None:
        """Log the state after `step` (0: after the reset). `robots` is (6, 3) world x, y,
        theta, rows blue_0..yellow_2; `events` are that step's, typed or as dicts."""
        self.log_field()
        rr, rec = self._rr, self.recording
        rec.set_time("step", sequence=step)
        rec.set_time("sim_time", duration=step * self.cfg.dt_s)
        ball = np.asarray(ball_xy, dtype=np.float32)[:2]
        poses = np.asarray(robots, dtype=np.float32)[:, :3]
        dicts = [_as_dict(e) for e in events]
        restart = any(e["kind"] in RESTART_KINDS for e in dicts)
        for trail, xy in zip(self._trails, [ball, *poses[:, :2]], strict=True):
            if restart:
                trail.clear()
            trail.append(xy.copy())
        rec.log("ball", rr.Points2D([ball]))
        rec.log("ball/trail", rr.LineStrips2D([np.array(self._trails[0])]))
        outlines = _robot_outlines(poses, self.cfg.robot_size_m)
        for row, (team, i) in enumerate(_ROBOTS):
            path = f"robots/{team}/{i}"
            rec.log(path, rr.LineStrips2D([outlines[row]]))
            rec.log(f"{path}/centre", rr.Points2D(poses[row : row + 1, :2]))
            rec.log(f"{path}/trail", rr.LineStrips2D([np.array(self._trails[row + 1])]))
        for event in dicts:
            text, level = _event_line(event)
            rec.log("events", rr.TextLog(text, level=level))
        self._log_stats(step, ball, score=score, events=dicts, restart=restart)
        if coach:
            self._log_coach(coach)

    def _log_stats(
        self, step: int, ball: np.ndarray, *, score: Sequence[int], events: list, restart: bool
    ) -> None:
        rr, log = self._rr, self.recording.log
        current = (int(score[0]), int(score[1]))
        if current != self._last_score:
            log("score", rr.TextDocument(_score_text(current)))
            self._last_score = current
        for team, share in zip(TEAMS, self._clock.advance(step, events), strict=True):
            log(f"stats/possession/{team}", rr.Scalars(share))
        ball = ball.astype(np.float64)
        if self._last_ball is not None and not restart:
            speed = np.hypot(*(ball - self._last_ball)) / self.cfg.dt_s
            log("stats/ball_speed", rr.Scalars(float(speed)))
        self._last_ball = ball
        log("stats/goal_difference", rr.Scalars(float(current[0] - current[1])))

    def _log_coach(self, coach: Coach) -> None:
        rr, log = self._rr, self.recording.log
        for team, plan in coach.items():
            for i, subtask in enumerate(plan.get("subtasks") or ()):
                path = f"coach/{team}/{i}/subtask"
                if self._last_subtasks.get(path) != str(subtask):
                    self._last_subtasks[path] = str(subtask)
                    log(path, rr.TextDocument(str(subtask)))
            if plan.get("zones") is not None:
                grid = _zone_grid(plan["zones"])
                log(f"coach/{team}/zones", rr.Tensor(grid, dim_names=("y", "x")))

    def log_trajectory(
        self,
        trajectory: Trajectory,
        events: Sequence[Any],
        *,
        coach: Sequence[Coach | None] | None = None,
    ) -> None:
        """Log every trajectory row (row i: the state after step i) with its step's events:
        the entities and values of one `log_frame` per row, sent as whole columns."""
        self.log_field()
        n = trajectory.ball.shape[0]
        if coach is not None and len(coach) != n:
            raise ValueError(f"coach has {len(coach)} entries for {n} trajectory rows")
        dicts = sorted((_as_dict(e) for e in events), key=lambda e: e["step"])  # stable
        by_step: dict[int, list[dict[str, Any]]] = collections.defaultdict(list)
        restarts = np.zeros(n, dtype=bool)
        for event in dicts:
            step = int(event["step"])
            by_step[step].append(event)
            if event["kind"] in RESTART_KINDS and 0 <= step < n:
                restarts[step] = True
        self._send_bodies(trajectory, restarts)
        if dicts:
            lines = [_event_line(e) for e in dicts]
            texts, levels = [t for t, _ in lines], [lv for _, lv in lines]
            steps = np.array([e["step"] for e in dicts])
            self._send("events", steps, self._rr.TextLog.columns(text=texts, level=levels))
        self._send_stats(trajectory, by_step, restarts)
        if coach is not None:
            self._send_coach(coach)

    def _send(self, path: str, steps: np.ndarray, columns: Any) -> None:
        steps = np.asarray(steps, dtype=np.int64)
        index = [
            self._rr.TimeColumn("step", sequence=steps),
            self._rr.TimeColumn("sim_time", duration=steps * self.cfg.dt_s),
        ]
        self.recording.send_columns(path, index, columns, strict=True)

    def _send_bodies(self, trajectory: Trajectory, restarts: np.ndarray) -> None:
        rr, rows = self._rr, np.arange(trajectory.ball.shape[0])
        strips, points = rr.LineStrips2D.columns, rr.Points2D.columns
        self._send("ball", rows, points(positions=trajectory.ball))
        self._send("ball/trail", rows, strips(strips=self._trails_of(trajectory.ball, restarts)))
        outlines = _robot_outlines(trajectory.robots, self.cfg.robot_size_m)
        for row, (team, i) in enumerate(_ROBOTS):
            path, xy = f"robots/{team}/{i}", np.ascontiguousarray(trajectory.robots[:, row, :2])
            self._send(path, rows, strips(strips=list(outlines[:, row])))
            self._send(f"{path}/centre", rows, points(positions=xy))
            self._send(f"{path}/trail", rows, strips(strips=self._trails_of(xy, restarts)))

    def _trails_of(self, xy: np.ndarray, restarts: np.ndarray) -> list[np.ndarray]:
        return _trails(xy, restarts, self.trail_steps)

    def _send_stats(
        self, trajectory: Trajectory, by_step: Mapping[int, list], restarts: np.ndarray
    ) -> None:
        rr, rows = self._rr, np.arange(trajectory.ball.shape[0])
        score = trajectory.score.astype(np.int64)
        changed = np.flatnonzero(np.r_[True, np.any(score[1:] != score[:-1], axis=1)])
        texts = [_score_text(score[r]) for r in changed]
        self._send("score", changed, rr.TextDocument.columns(text=texts))
        clock = _PossessionClock()
        shares = np.array([clock.advance(int(r), by_step.get(r, ())) for r in rows])
        for k, team in enumerate(TEAMS):
            self._send(f"stats/possession/{team}", rows, rr.Scalars.columns(scalars=shares[:, k]))
        ball = trajectory.ball.astype(np.float64)
        speed = np.hypot(*np.moveaxis(ball[1:] - ball[:-1], -1, 0)) / self.cfg.dt_s
        keep = ~restarts[1:]
        self._send("stats/ball_speed", rows[1:][keep], rr.Scalars.columns(scalars=speed[keep]))
        diff = (score[:, 0] - score[:, 1]).astype(np.float64)
        self._send("stats/goal_difference", rows, rr.Scalars.columns(scalars=diff))

    def _send_coach(self, coach: Sequence[Coach | None]) -> None:
        subtasks: dict[str, tuple[list, list]] = collections.defaultdict(lambda: ([], []))
        zones: dict[str, tuple[list, list]] = collections.defaultdict(lambda: ([], []))
        for step, plan in enumerate(coach):
            for team, team_plan in (plan or {}).items():
                for i, subtask in enumerate(team_plan.get("subtasks") or ()):
                    steps, texts = subtasks[f"coach/{team}/{i}/subtask"]
                    if not texts or texts[-1] != str(subtask):  # only the changes
                        steps.append(step)
                        texts.append(str(subtask))
                if team_plan.get("zones") is not None:
                    zones[team][0].append(step)
                    zones[team][1].append(_zone_grid(team_plan["zones"]))
        for path, (steps, texts) in subtasks.items():
            self._send(path, np.array(steps), self._rr.TextDocument.columns(text=texts))
        for team, (steps, grids) in zones.items():
            column = _tensor_column(self._rr, np.stack(grids), ("y", "x"))
            self._send(f"coach/{team}/zones", np.array(steps), [column])


def _tensor_column(rr: Any, grids: np.ndarray, names: Sequence[str]) -> Any:
    """A column of one float32 tensor per row. `rr.Tensor.columns` refuses more than one
    tensor, and building each row's tensor in Python costs as much as logging it (~0.3 ms);
    so the arrow array is assembled here, its type taken from the SDK's own encoding."""
    import pyarrow as pa

    sample = rr.components.TensorDataBatch(rr.encodings.TensorData(array=grids[0], dim_names=names))
    struct = sample.as_arrow_array().type
    shape_t, names_t, buffer_t = (field.type for field in struct)
    n = grids.shape[0]

    def lists(values: Any, per_row: int, list_type: Any) -> Any:
        offsets = pa.array(np.arange(n + 1, dtype=np.int32) * per_row)
        return pa.ListArray.from_arrays(offsets, values, type=list_type)

    f32 = [field.name for field in buffer_t].index("F32")
    children = [pa.array([], type=field.type) for field in buffer_t]
    children[f32] = lists(pa.array(grids.reshape(-1)), grids[0].size, buffer_t[f32].type)
    type_ids = pa.py_buffer(np.full(n, buffer_t.type_codes[f32], dtype=np.int8).tobytes())
    offsets = pa.py_buffer(np.arange(n, dtype=np.int32).tobytes())
    buffer = pa.Array.from_buffers(buffer_t, n, [None, type_ids, offsets], children=children)
    shape = lists(
        pa.array(np.tile(np.array(grids.shape[1:], np.uint64), n)), grids.ndim - 1, shape_t
    )
    dims = lists(pa.array(list(names) * n), len(names), names_t)
    array = pa.StructArray.from_arrays([shape, dims, buffer], fields=list(struct))
    batch = types.SimpleNamespace(as_arrow_array=lambda: array)  # what ComponentColumn reads
    return rr.ComponentColumn(rr.Tensor.descriptor_data(), batch)


def record_trajectory(
    recording: rr.RecordingStream,
    trajectory: Trajectory,
    events: Sequence[Any],
    cfg: ArenaConfig,
    *,
    coach: Sequence[Coach | None] | None = None,
    trail_steps: int = 40,
) -> None:
    """Log a recorded match: the field, then every trajectory row with its step's events.
    `coach`, if given, has one entry (a `log_frame` coach dict, or None) per row."""
    logger = ReplayLogger(recording, cfg, trail_steps=trail_steps)
    logger.log_field()
    logger.log_trajectory(trajectory, events, coach=coach)


def write_rrd(
    path: str | os.PathLike[str],
    trajectory: Trajectory,
    events: Sequence[Any],
    cfg: ArenaConfig,
    **kw: Any,
) -> Path:
    """Write a recorded match to an .rrd file, complete when this returns; its path.

    `kw`: `application_id` and `recording_id` for `open_recording`, `coach` and `trail_steps`
    for `record_trajectory`. The file is written beside `path` and renamed onto it, so a
    reader never sees part of a replay."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    opening = {k: kw.pop(k) for k in ("application_id", "recording_id") if k in kw}
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=target.name, suffix=".tmp")
    os.close(fd)
    recording = None
    try:
        recording = open_recording(tmp, **opening)
        record_trajectory(recording, trajectory, events, cfg, **kw)
        recording.flush()
        # flush leaves the file without its footer (the chunk manifest that random access and
        # `RrdReader.store()` need); disconnect closes the file sink, which writes it
        recording.disconnect()
        os.chmod(tmp, 0o644)  # mkstemp's 0600 would hide replays from a web server's user
        os.replace(tmp, target)
    except BaseException:
        if recording is not None:
            recording.disconnect()  # stop writing to the file before removing it
        Path(tmp).unlink(missing_ok=True)
        raise
    return target
