"""Match KPIs: replayed possession equals the detector's, counts equal the match report's, zones
and thirds follow each team's frame across a side swap, distance skips re-placements, and the
bootstrap summaries per agent."""

from __future__ import annotations

import functools
import math
import time

import numpy as np
import pandas as pd
import pytest

from agents.base import observe_team
from agents.play import MatchReport, team_summary
from agents.registry import make_builtin
from analytics.kpis import (
    EVENT_COLUMNS,
    ROBOT_KPIS,
    SUMMARY_KPIS,
    TEAM_KPIS,
    agent_kpi_summary,
    bootstrap_mean,
    events_frame,
    match_kpis,
    robot_kpis,
    team_kpis,
)
from arena.config import ArenaConfig, Mode
from arena.events import FreeBall, GoalKick, Kickoff, Pass, Possession, Touch
from arena.match import Match
from arena.trajectory import Trajectory, TrajectoryRecorder
from arena.zones import N_ZONES

CFG = ArenaConfig()
CONFIGS = {
    "rsoccer": ArenaConfig(mode=Mode.RSOCCER, match_steps=300),
    "match": ArenaConfig(mode=Mode.MATCH, match_steps=600),
    "official": ArenaConfig(mode=Mode.OFFICIAL, match_steps=600),  # half time at step 300
    "full": ArenaConfig(mode=Mode.MATCH),  # 2000 steps
}
PAIRS = [("scripted", "random"), ("random", "scripted"), ("scripted", "scripted")]
SHORT = ("rsoccer", "match", "official")
PLAYED = [(mode, pair, seed) for mode in SHORT for pair in PAIRS for seed in (0, 1)]
# the scripted team now pushes a ball off the side walls, so these rarely stall: one match that
# does (found by trying seeds 0..2 of these pairs), for a free ball among the restarts
PLAYED.append(("match", ("chase", "random"), 2))


@functools.cache
def play(mode: str, pair: tuple[str, str], seed: int) -> tuple[MatchReport, Trajectory]:
    """A recorded match between two built-in teams (play_match's loop, without its guards)."""
    cfg = CONFIGS[mode]
    teams = {"blue": make_builtin(pair[0]), "yellow": make_builtin(pair[1])}
    match, recorder = Match(cfg), TrajectoryRecorder(cfg.steps_per_match)
    started = time.perf_counter()
    result = match.reset(seed=seed)
    recorder.record_state(result.state)
    events = list(result.events)
    for i, team in enumerate(teams.values()):
        team.reset(seed + i)
    while not result.done:
        acts = [t.act(observe_team(result, s, privileged=t.privileged)) for s, t in teams.items()]
        recorder.record_actions(*acts)
        result = match.step(*acts)
        recorder.record_state(result.state)
        events.extend(result.events)
    report = MatchReport(
        seed=seed,
        cfg=cfg,
        steps=result.state.step,
        score=result.state.score,
        ended="full_time",
        forfeited=None,
        events=tuple(events),
        faults={"blue": 0, "yellow": 0},
        possession_steps=match.possession_steps,
        wall_s=time.perf_counter() - started,
    )
    return report, recorder.finish()


def kpis_of(mode: str, pair: tuple[str, str], seed: int):
    report, trajectory = play(mode, pair, seed)
    teams, robots = match_kpis(events_frame(report.events), trajectory, report.cfg)
    return report, trajectory, teams.set_index("side"), robots


def still_trajectory(ball_xy, swapped, robots=None) -> Trajectory:
    """A hand-built trajectory: the ball at `ball_xy[i]` after step i (row 0 the reset)."""
    ball = np.asarray(ball_xy, dtype=np.float32)
    n = ball.shape[0]
    return Trajectory(
        ball=ball,
        robots=np.zeros((n, 6, 3), np.float32) if robots is None else robots,
        actions=np.zeros((n - 1, 6, 2), np.float32),
        score=np.zeros((n, 2), np.int16),
        swapped=np.asarray(swapped, dtype=bool),
    )


# --- real matches -------------------------------------------------------------------------
@pytest.mark.parametrize(("mode", "pair", "seed"), PLAYED)
def test_possession_from_events_equals_the_detector(mode, pair, seed):
    report, trajectory, teams, _ = kpis_of(mode, pair, seed)
    assert trajectory.steps == report.steps
    for i, side in enumerate(("blue", "yellow")):
        assert teams.loc[side, "possession"] == report.possession_steps[i] / report.steps


def test_the_played_matches_cover_restarts_and_a_side_swap():
    kinds = {e.kind for args in PLAYED for e in play(*args)[0].events}
    assert {"kickoff", "free_ball", "penalty", "goal", "half_time"} <= kinds
    _, trajectory = play("official", PAIRS[0], 0)
    assert not trajectory.swapped[300 - 1] and trajectory.swapped[300:].all()


@pytest.mark.parametrize("seed", [3, 4])
def test_full_length_match_possession(seed):
    report, trajectory, teams, _ = kpis_of("full", PAIRS[1], seed)
    assert trajectory.steps == 2000
    assert tuple(teams["possession"] * 2000) == pytest.approx(report.possession_steps, abs=1e-9)
    assert teams.loc["blue", "possession"] == report.possession_steps[0] / 2000


@pytest.mark.parametrize(("mode", "pair", "seed"), PLAYED)
def test_counts_equal_the_match_report(mode, pair, seed):
    report, trajectory, teams, robots = kpis_of(mode, pair, seed)
    summary = team_summary(report)
    for side in ("blue", "yellow"):
        for kpi in ("goals", "passes", "interceptions", "shots", "touches", "faults"):
            assert teams.loc[side, kpi] == summary[side][kpi], (side, kpi)
    assert tuple(teams["goals"]) == tuple(trajectory.score[-1]) == report.score
    assert tuple(teams["goals_against"]) == report.score[::-1]
    per_side = robots.groupby("side")[["touches", "passes", "interceptions", "receptions"]].sum()
    for side in ("blue", "yellow"):
        assert per_side.loc[side, "touches"] == teams.loc[side, "touches"]
        assert per_side.loc[side, "passes"] == teams.loc[side, "passes"]
        assert per_side.loc[side, "receptions"] == teams.loc[side, "passes"]
        assert per_side.loc[side, "interceptions"] == teams.loc[side, "interceptions"]


@pytest.mark.parametrize("mode", SHORT)
def test_frames_have_the_documented_shape(mode):
    report, _, teams, robots = kpis_of(mode, PAIRS[0], 0)
    assert tuple(teams.reset_index().columns) == TEAM_KPIS
    assert tuple(robots.columns) == ROBOT_KPIS
    assert list(robots["side"]) == ["blue"] * 3 + ["yellow"] * 3
    assert list(robots["robot"]) == [0, 1, 2] * 2
    assert (robots["distance_m"] > 0).any()
    for side in ("blue", "yellow"):
        zones = teams.loc[side, "zones"]
        assert len(zones) == N_ZONES and math.isclose(sum(zones), 1.0)
        thirds = teams.loc[side, ["ball_defensive", "ball_middle", "ball_attacking"]]
        assert math.isclose(thirds.sum(), 1.0)
    # each team's defensive third is the other's attacking third
    assert teams.loc["blue", "ball_defensive"] == teams.loc["yellow", "ball_attacking"]


def test_events_frame_columns_and_details():
    report, _ = play("match", PAIRS[0], 0)
    frame = events_frame(report.events)
    assert tuple(frame.columns) == EVENT_COLUMNS and len(frame) == len(report.events)
    assert list(frame["kind"]) == [e.kind for e in report.events]
    row = frame[frame["kind"] == "goal"].iloc[0]
    assert set(row["details"]) == {"own_goal", "score_blue", "score_yellow"}
    kickoff = frame.iloc[0]
    assert kickoff["kind"] == "kickoff" and kickoff["step"] == 0 and pd.isna(kickoff["robot"])
    assert tuple(events_frame([]).columns) == EVENT_COLUMNS


# --- hand-built possession ----------------------------------------------------------------
def test_possession_step_arithmetic():
    t = {"sim_time_s": 0.0}
    events = [
        Kickoff(step=0, team="blue", **t),
        Possession(step=2, team="blue", robot=0, **t),
        Possession(step=6, team="yellow", robot=1, from_team="blue", from_robot=0, **t),
        FreeBall(step=8, quadrant=1, **t),  # yellow holds 6..8, nobody from 9
        Possession(step=10, team="blue", robot=2, **t),
        GoalKick(step=10, team="yellow", **t),  # counted for blue at 10, then cleared
        Possession(step=11, team="blue", robot=2, **t),  # blue from 11 to the end (12)
    ]
    trajectory = still_trajectory(np.zeros((13, 2)), np.zeros(13))
    teams = team_kpis(events_frame(events), trajectory, CFG).set_index("side")
    assert teams.loc["blue", "possession"] == (4 + 1 + 2) / 12
    assert teams.loc["yellow", "possession"] == 3 / 12


# --- zones and thirds ---------------------------------------------------------------------
def test_zones_and_thirds_follow_each_teams_frame_across_a_swap():
    # world (0.6, -0.6): blue attacks +x, so it is blue's attacking corner at -y (column 5,
    # row 0, zone 30) and yellow's own corner (zone 0); once swapped, the other way round.
    # World (0.0, 0.3) is column 3 for the team attacking +x: row floor(0.95 / 1.3 * 6) = 4.
    ball = [(0.0, 0.0), (0.6, -0.6), (0.6, -0.6), (0.6, -0.6), (0.0, 0.3), (0.6, -0.6)]
    swapped = [False, False, False, True, True, True]
    teams = team_kpis(events_frame([]), still_trajectory(ball, swapped), CFG).set_index("side")
    blue, yellow = teams.loc["blue"], teams.loc["yellow"]
    assert blue["zones"][30] == 2 / 5 and blue["zones"][0] == 2 / 5
    assert yellow["zones"][0] == 2 / 5 and yellow["zones"][30] == 2 / 5
    # (0, 0.3) is x = -0 in the mirrored frame: column 3 for both (the centre line's +x side)
    assert blue["zones"][3 * 6 + 4] == 1 / 5 and yellow["zones"][3 * 6 + 4] == 1 / 5
    assert (blue["ball_defensive"], blue["ball_middle"], blue["ball_attacking"]) == (
        2 / 5,
        1 / 5,
        2 / 5,
    )
    one_side = team_kpis(events_frame([]), still_trajectory(ball[:3], swapped[:3]), CFG)
    one_side = one_side.set_index("side")
    assert one_side.loc["blue", "ball_attacking"] == 1.0
    assert one_side.loc["yellow", "ball_defensive"] == 1.0
    assert one_side.loc["blue", "zones"][30] == 1.0 and one_side.loc["yellow", "zones"][0] == 1.0


def test_no_steps_gives_zero_fractions():
    teams = team_kpis(events_frame([]), still_trajectory([(0.0, 0.0)], [False]), CFG)
    assert (teams["possession"] == 0).all() and (teams["ball_middle"] == 0).all()
    assert all(sum(z) == 0 for z in teams["zones"])
    assert (teams["goals"] == 0).all()


# --- distance -----------------------------------------------------------------------------
def test_distance_counts_moves_and_skips_teleports_and_restarts():
    n = 10
    robots = np.zeros((n, 6, 3), np.float32)
    x = [0.0, 0.02, 0.04, 0.06, 0.08, 0.10, 0.60, 0.61, 0.62, 0.64]  # a 0.5 m jump at step 6
    robots[:, 0, 0] = x
    robots[:, 4, 1] = np.arange(n) * 0.03  # yellow_1 moves 0.03 m along y every step
    robots[:, 4, 2] = np.linspace(0, 3, n)  # turning is not distance
    trajectory = still_trajectory(np.zeros((n, 2)), np.zeros(n), robots=robots)
    robots_only = robot_kpis(events_frame([]), trajectory, CFG)
    distance = robots_only["distance_m"].to_numpy()
    assert distance[0] == pytest.approx(0.10 + 0.04, abs=1e-6)
    assert distance[4] == pytest.approx(0.27, abs=1e-6)
    assert distance[[1, 2, 3, 5]].tolist() == [0.0] * 4
    # a restart at step 8 re-placed the bodies: that step's displacement is not a move
    kickoff = Kickoff(step=8, sim_time_s=0.2, team="blue")
    with_restart = robot_kpis(events_frame([kickoff]), trajectory, CFG)["distance_m"]
    assert with_restart[0] == pytest.approx(0.10 + 0.03, abs=1e-6)
    assert with_restart[4] == pytest.approx(0.24, abs=1e-6)


def test_robot_counts_from_hand_built_events():
    t = {"sim_time_s": 0.0}
    events = [
        Touch(step=1, team="yellow", robot=2, **t),
        Touch(step=3, team="yellow", robot=2, **t),
        Pass(step=4, team="yellow", robot=2, to_robot=0, distance_m=0.3, **t),
        Pass(step=5, team="yellow", robot=0, to_robot=2, distance_m=0.3, **t),
    ]
    trajectory = still_trajectory(np.zeros((6, 2)), np.zeros(6))
    robots = robot_kpis(events_frame(events), trajectory, CFG).set_index(["side", "robot"])
    assert robots.loc[("yellow", 2), ["touches", "passes", "receptions"]].tolist() == [2, 1, 1]
    assert robots.loc[("yellow", 0), ["touches", "passes", "receptions"]].tolist() == [0, 1, 1]
    assert robots.loc["blue"].drop(columns="distance_m").to_numpy().sum() == 0


# --- validation ---------------------------------------------------------------------------
def test_missing_event_columns_are_named():
    trajectory = still_trajectory(np.zeros((3, 2)), np.zeros(3))
    frame = events_frame([]).drop(columns=["details", "team"])
    with pytest.raises(ValueError, match="team, details"):
        team_kpis(frame, trajectory, CFG)
    with pytest.raises(ValueError, match="details"):
        robot_kpis(frame, trajectory, CFG)


def test_goals_that_disagree_with_the_score_are_refused():
    report, trajectory = play("match", PAIRS[1], 0)
    goals = [e for e in report.events if e.kind != "goal"]
    with pytest.raises(ValueError, match="final score"):
        team_kpis(events_frame(goals), trajectory, report.cfg)


# --- bootstrap ----------------------------------------------------------------------------
def test_bootstrap_on_known_data():
    rng = np.random.default_rng(0)
    assert bootstrap_mean(np.array([2.5]), rng=rng) == (2.5, 2.5, 2.5)
    assert all(math.isnan(v) for v in bootstrap_mean(np.array([]), rng=rng))
    assert bootstrap_mean(np.full(7, 3.0), rng=rng) == (3.0, 3.0, 3.0)
    # two values: resampled means are 0, 0.5 or 1 with probabilities 1/4, 1/2, 1/4
    assert bootstrap_mean(np.array([0.0, 1.0]), rng=rng, n_boot=4000) == (0.5, 0.0, 1.0)
    sample = np.random.default_rng(1).normal(10.0, 2.0, size=400)
    mean, low, high = bootstrap_mean(sample, rng=rng, n_boot=2000)
    half_width = 1.96 * sample.std(ddof=1) / math.sqrt(sample.size)  # the normal interval
    assert mean == pytest.approx(sample.mean())
    assert low < mean < high
    assert (high - low) / 2 == pytest.approx(half_width, rel=0.15)
    narrow = bootstrap_mean(sample, rng=np.random.default_rng(2), confidence=0.5)
    assert low < narrow[1] < narrow[2] < high


def test_bootstrap_is_reproducible_and_checks_arguments():
    values = np.arange(20, dtype=float)
    first = bootstrap_mean(values, rng=np.random.default_rng(5), n_boot=300)
    assert first == bootstrap_mean(values, rng=np.random.default_rng(5), n_boot=300)
    for bad in ({"n_boot": 0}, {"confidence": 1.0}, {"confidence": 0.0}):
        with pytest.raises(ValueError):
            bootstrap_mean(values, rng=np.random.default_rng(0), **bad)
    with pytest.raises(ValueError, match="one-dimensional"):
        bootstrap_mean(values.reshape(4, 5), rng=np.random.default_rng(0))


# --- per-agent summary --------------------------------------------------------------------
def test_agent_summary_from_played_matches():
    rows = []
    for args in PLAYED[6:12]:  # match mode
        report, trajectory = play(*args)
        teams = team_kpis(events_frame(report.events), trajectory, report.cfg)
        teams["agent"] = list(args[1])
        rows.append(teams)
    team_rows = pd.concat(rows, ignore_index=True)
    summary = agent_kpi_summary(team_rows, n_boot=200)
    assert list(summary.index) == ["random", "scripted"] and summary.index.name == "agent"
    expected = ["matches"] + [f"{k}{s}" for k in SUMMARY_KPIS for s in ("", "_low", "_high")]
    assert list(summary.columns) == expected
    assert summary.loc["random", "matches"] == 4 and summary.loc["scripted", "matches"] == 8
    for kpi in SUMMARY_KPIS:
        assert (summary[f"{kpi}_low"] <= summary[kpi]).all()
        assert (summary[kpi] <= summary[f"{kpi}_high"]).all()
        means = team_rows.groupby("agent")[kpi].mean()
        assert summary[kpi].to_numpy() == pytest.approx(means.to_numpy())
    again = agent_kpi_summary(team_rows, n_boot=200)
    pd.testing.assert_frame_equal(summary, again)


def test_agent_summary_selected_kpis_nan_and_validation():
    rows = pd.DataFrame(
        {"agent": ["a", "a", "a", "b"], "possession": [0.2, np.nan, 0.4, 0.5], "name": list("wxyz")}
    )
    summary = agent_kpi_summary(rows, kpis=["possession"], n_boot=100)
    assert list(summary.columns) == ["matches", "possession", "possession_low", "possession_high"]
    assert summary.loc["a", "matches"] == 3
    assert summary.loc["a", "possession"] == pytest.approx(0.3)
    assert tuple(summary.loc["b"]) == (1, 0.5, 0.5, 0.5)
    with pytest.raises(ValueError, match="goals, passes"):
        agent_kpi_summary(rows, kpis=["possession", "goals", "passes"])
    with pytest.raises(ValueError, match="agent"):
        agent_kpi_summary(rows.drop(columns="agent"), kpis=["possession"])
    with pytest.raises(ValueError, match="numeric: name"):
        agent_kpi_summary(rows, kpis=["name"])
