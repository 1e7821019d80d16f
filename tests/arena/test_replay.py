"""Rerun replays: what a recorded match's .rrd holds, read back with the SDK's own reader."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.play import Fixture, play_matches
from agents.registry import make_builtin
from arena.config import ArenaConfig
from arena.replay import ReplayLogger, open_recording, write_rrd

pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402

CFG = ArenaConfig(match_steps=120)
ROBOT_PATHS = [f"robots/{team}/{i}" for team in ("blue", "yellow") for i in range(3)]
REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def played():
    teams = [make_builtin("scripted"), make_builtin("random")]
    (report,) = play_matches(teams, [Fixture(0, 1, 5)], cfg=CFG, record=True)
    return report


@pytest.fixture(scope="module")
def chunks(played, tmp_path_factory):
    path = write_rrd(
        tmp_path_factory.mktemp("rrd") / "match.rrd", played.trajectory, played.events, CFG
    )
    return RrdReader(path).stream().to_chunks()


def temporal(chunks, entity: str, component: str) -> tuple[np.ndarray, list]:
    """(steps, values) of one component of an entity on the step timeline, in step order."""
    steps, values = [], []
    for chunk in chunks:
        if chunk.entity_path.lstrip("/") == entity and "step" in chunk.timeline_names:
            batch = chunk.to_record_batch()
            if component in batch.schema.names:
                steps += batch.column("step").to_pylist()
                values += batch.column(component).to_pylist()
    order = np.argsort(steps, kind="stable")
    return np.asarray(steps)[order], [values[i] for i in order]


def entities(chunks) -> set[str]:
    return {chunk.entity_path.lstrip("/") for chunk in chunks}


def test_the_replay_holds_the_field_the_bodies_the_events_and_the_stats(chunks):
    expected = {"ball", "ball/trail", "events", "score", "stats/ball_speed"}
    expected |= {"stats/possession/blue", "stats/possession/yellow", "stats/goal_difference"}
    expected |= {"field/boundary", "field/halfway", "field/centre_circle", "field/goal_areas"}
    for path in ROBOT_PATHS:
        expected |= {path, f"{path}/centre", f"{path}/trail"}
    assert expected <= entities(chunks)


def test_the_replay_opens_in_the_match_layout(played, tmp_path):
    path = write_rrd(tmp_path / "match.rrd", played.trajectory, played.events, CFG)
    reader = RrdReader(path)
    (recording,) = reader.recordings()
    # a default blueprint of the same application: the viewer opens on it, not its own guess
    assert [(b.kind, b.application_id) for b in reader.blueprints()] == [
        ("blueprint", recording.application_id)
    ]


def test_the_field_is_static_and_the_bodies_are_on_both_timelines(chunks):
    field = [c for c in chunks if c.entity_path.startswith("/field/")]
    assert len(field) >= 5
    assert all(c.is_static and c.timeline_names == [] for c in field)
    ball = [c for c in chunks if c.entity_path == "/ball" and not c.is_static]
    assert all(set(c.timeline_names) == {"step", "sim_time"} for c in ball)


def test_every_trajectory_row_is_a_ball_frame_at_its_step_and_sim_time(chunks, played):
    steps, positions = temporal(chunks, "ball", "Points2D:positions")
    rows = played.trajectory.ball.shape[0]
    assert rows == played.steps + 1 == 121
    np.testing.assert_array_equal(steps, np.arange(rows))
    np.testing.assert_array_equal(np.array(positions)[:, 0], played.trajectory.ball)
    batch = next(c for c in chunks if c.entity_path == "/ball" and c.num_rows == rows)
    sim_ns = np.asarray(batch.to_record_batch().column("sim_time").cast("int64"))
    np.testing.assert_allclose(sim_ns / 1e9, np.arange(rows) * CFG.dt_s)


def test_robot_centres_read_back_exactly(chunks, played):
    for row, path in [(0, "robots/blue/0"), (4, "robots/yellow/1")]:
        steps, centres = temporal(chunks, f"{path}/centre", "Points2D:positions")
        got = np.array(centres, dtype=np.float32)[:, 0]
        np.testing.assert_array_equal(got, played.trajectory.robots[:, row, :2])


def test_the_robot_outline_is_an_oriented_square_round_the_centre(chunks, played):
    _, strips = temporal(chunks, "robots/yellow/2", "LineStrips2D:strips")
    pose = played.trajectory.robots[-1, 5]
    outline = np.array(strips[-1][0])
    assert outline.shape == (7, 2)
    np.testing.assert_allclose(outline[0], pose[:2], atol=1e-6)  # the heading starts there
    front = pose[:2] + CFG.robot_size_m / 2 * np.array([np.cos(pose[2]), np.sin(pose[2])])
    np.testing.assert_allclose(outline[1], front, atol=1e-6)
    corner_dist = np.hypot(*(outline[2:6] - pose[:2]).T)
    np.testing.assert_allclose(corner_dist, CFG.robot_size_m / np.sqrt(2), atol=1e-6)


def test_one_text_log_line_per_event_at_its_step(chunks, played):
    steps, texts = temporal(chunks, "events", "TextLog:text")
    assert len(texts) == len(played.events)
    for event, text in zip(played.events, texts, strict=True):
        assert text[0].startswith(f"step {event.step} {event.kind} {event.team}")
    assert list(steps) == [e.step for e in played.events]
    _, levels = temporal(chunks, "events", "TextLog:level")
    kinds = {e.kind: level[0] for e, level in zip(played.events, levels, strict=True)}
    assert kinds["kickoff"] == "INFO" and kinds["possession"] == "DEBUG"


def test_the_stats_end_on_the_match_figures(chunks, played):
    steps = played.steps
    for k, team in enumerate(("blue", "yellow")):
        _, share = temporal(chunks, f"stats/possession/{team}", "Scalars:scalars")
        assert len(share) == steps + 1 and share[0] == [0.0]
        assert share[-1] == [played.possession_steps[k] / steps]
    _, diff = temporal(chunks, "stats/goal_difference", "Scalars:scalars")
    assert diff[-1] == [played.score[0] - played.score[1]]
    speed_steps, speed = temporal(chunks, "stats/ball_speed", "Scalars:scalars")
    ball = played.trajectory.ball.astype(np.float64)
    expected = np.hypot(*(ball[1:] - ball[:-1]).T) / CFG.dt_s
    np.testing.assert_array_equal(speed_steps, np.arange(1, steps + 1))
    np.testing.assert_allclose(np.array(speed)[:, 0], expected, rtol=1e-12)
    score_steps, score = temporal(chunks, "score", "TextDocument:text")
    assert list(score_steps) == [0] and score == [["blue 0 : 0 yellow"]]


def test_a_restart_starts_the_trails_afresh_and_skips_the_teleport_speed(played, tmp_path):
    events = [*played.events, {"kind": "free_ball", "step": 60, "sim_time_s": 1.5, "quadrant": 1}]
    path = write_rrd(tmp_path / "restart.rrd", played.trajectory, events, CFG, trail_steps=10)
    chunks = RrdReader(path).stream().to_chunks()
    steps, trails = temporal(chunks, "robots/blue/1/trail", "LineStrips2D:strips")
    lengths = [len(t[0]) for t in trails]
    assert lengths[:3] == [1, 2, 3] and lengths[50] == 10
    assert lengths[60:63] == [1, 2, 3] and lengths[-1] == 10
    np.testing.assert_array_equal(trails[62][0], played.trajectory.robots[60:63, 1, :2])
    speed_steps, _ = temporal(chunks, "stats/ball_speed", "Scalars:scalars")
    assert 60 not in speed_steps and len(speed_steps) == played.steps - 1
    _, texts = temporal(chunks, "events", "TextLog:text")
    assert "step 60 free_ball quadrant=1 ball (0.000, 0.000)" in [t[0] for t in texts]


def fake_coach(rows: int) -> list[dict | None]:
    zones = np.zeros(36)
    zones[5 * 6 + 2] = 1.0  # column 5 (next to the opponent's goal), row 2
    plan = {"blue": {"subtasks": ["attack", "defend", "attack"], "zones": zones}}
    later = {"blue": {"subtasks": ["defend", "defend", "attack"], "zones": zones}}
    return [plan if r < 50 else later if r % 2 == 0 else None for r in range(rows)]


def test_the_coach_hook_logs_subtasks_when_they_change_and_the_zone_heat_map(played, tmp_path):
    coach = fake_coach(played.trajectory.ball.shape[0])
    path = write_rrd(tmp_path / "coach.rrd", played.trajectory, played.events, CFG, coach=coach)
    chunks = RrdReader(path).stream().to_chunks()
    steps, subtasks = temporal(chunks, "coach/blue/0/subtask", "TextDocument:text")
    assert list(steps) == [0, 50] and [s[0] for s in subtasks] == ["attack", "defend"]
    steps, _ = temporal(chunks, "coach/blue/2/subtask", "TextDocument:text")
    assert list(steps) == [0]
    steps, tensors = temporal(chunks, "coach/blue/zones", "Tensor:data")
    assert len(steps) == sum(plan is not None for plan in coach)
    assert steps[-1] == 120
    tensor = tensors[0][0]
    assert tensor["shape"] == [6, 6] and tensor["names"] == ["y", "x"]
    grid = np.array(tensor["buffer"]).reshape(6, 6)
    assert grid[3, 5] == 1.0 and grid.sum() == 1.0  # row 2 from -y is image row 3 from +y


def test_logging_frame_by_frame_gives_what_the_columnar_writer_gives(played, tmp_path):
    traj, path = played.trajectory, tmp_path / "live.rrd"
    coach = fake_coach(traj.ball.shape[0])
    columnar = write_rrd(tmp_path / "columns.rrd", traj, played.events, CFG, coach=coach)
    chunks = RrdReader(columnar).stream().to_chunks()
    recording = open_recording(str(path))
    logger = ReplayLogger(recording, CFG)
    by_step: dict[int, list] = {}
    for event in played.events:
        by_step.setdefault(event.step, []).append(event)
    for row in range(traj.ball.shape[0]):
        logger.log_frame(
            row,
            ball_xy=traj.ball[row],
            robots=traj.robots[row],
            score=traj.score[row],
            events=by_step.get(row, ()),
            coach=coach[row],
        )
    recording.flush()
    recording.disconnect()
    live = RrdReader(path).stream().to_chunks()
    assert entities(live) == entities(chunks)
    checks = [
        ("robots/yellow/0/centre", "Points2D:positions"),
        ("events", "TextLog:text"),
        ("robots/blue/2/trail", "LineStrips2D:strips"),
        ("score", "TextDocument:text"),
        ("stats/possession/blue", "Scalars:scalars"),
        ("stats/ball_speed", "Scalars:scalars"),
        ("stats/goal_difference", "Scalars:scalars"),
        ("coach/blue/0/subtask", "TextDocument:text"),
        ("coach/blue/zones", "Tensor:data"),
    ]
    for entity, component in checks:
        live_steps, live_values = temporal(live, entity, component)
        steps, values = temporal(chunks, entity, component)
        np.testing.assert_array_equal(live_steps, steps, err_msg=entity)
        assert live_values == values, entity
    _, live_outline = temporal(live, "robots/blue/0", "LineStrips2D:strips")
    _, outline = temporal(chunks, "robots/blue/0", "LineStrips2D:strips")
    np.testing.assert_allclose(np.array(live_outline), np.array(outline), atol=1e-6)


def test_write_rrd_leaves_a_complete_file_and_nothing_else(played, tmp_path):
    path = write_rrd(tmp_path / "sub" / "m.rrd", played.trajectory, played.events, CFG)
    assert [p.name for p in path.parent.iterdir()] == ["m.rrd"]
    assert RrdReader(path).store() is not None  # needs the footer that only a closed file has


def test_open_recording_with_a_file_path_writes_the_file(tmp_path):
    import rerun as rr

    path = tmp_path / "plain.rrd"
    recording = open_recording(str(path), recording_id="test")
    recording.log("hello", rr.TextLog("hi"))
    recording.flush()
    recording.disconnect()
    assert path.stat().st_size > 0
    assert "hello" in entities(RrdReader(path).stream().to_chunks())


def test_without_the_sdk_opening_a_recording_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "rerun", None)  # makes `import rerun` fail
    with pytest.raises(ImportError, match="pip install rerun-sdk"):
        open_recording("unused.rrd")


def test_importing_the_module_does_not_import_rerun():
    code = "import sys, arena.replay; assert 'rerun' not in sys.modules, 'rerun imported'"
    result = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=False
    )
    assert result.returncode == 0, result.stderr


def test_a_failed_write_leaves_no_file(played, tmp_path):
    with pytest.raises(ValueError, match="coach has 3 entries for 121 trajectory rows"):
        write_rrd(tmp_path / "bad.rrd", played.trajectory, played.events, CFG, coach=[None] * 3)
    assert list(tmp_path.iterdir()) == []
