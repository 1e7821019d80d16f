"""Replays from storage: re-simulation proves a stored match, and tampering is caught."""

from __future__ import annotations

import numpy as np
import pytest
from sqlalchemy import select, update
from typer.testing import CliRunner

from arena.config import DYNAMICS_VERSION
from arena.trajectory import Trajectory
from cli import app
from league.batch import play_batch
from league.db import open_database
from league.models import Match
from league.registration import resolve_participants
from league.replays import load_stored_match, verify_match
from league.schedule import TournamentConfig
from league.settings import get_settings
from league.store import claim_batch, create_tournament, job_for, record_outcome


@pytest.fixture
def recorded(league_env):
    """A database (the settings' default) with two finished 150-step matches."""
    db = open_database(get_settings().database)
    with db.session() as session:
        agents = resolve_participants(session, ["scripted", "random"])
        config = TournamentConfig(
            format="round-robin", agents=(agents[0].id, agents[1].id), matches_per_pair=2,
            match_steps=150,
        )  # fmt: skip
        tid = create_tournament(session, config).id
        jobs = [job_for(m) for m in claim_batch(session, tid, "r", size=2)]
    for outcome in play_batch(jobs):
        assert record_outcome(db, outcome, runner_id="r", data_dir=league_env)
    yield db, league_env
    db.dispose()


def _rewrite(db, data_dir, match_id, change) -> None:
    """Replace match `match_id`'s trajectory by `change(trajectory)`, checksum updated too."""
    stored = load_stored_match(db, match_id, data_dir=data_dir)
    arrays = {
        k: getattr(stored.trajectory, k).copy()
        for k in ("ball", "robots", "actions", "score", "swapped")
    }  # noqa: E501
    change(arrays)
    with db.session() as session:
        path = data_dir / session.get(Match, match_id).trajectory_path
        sha = Trajectory(**arrays).save(path)
        session.execute(update(Match).where(Match.id == match_id).values(trajectory_sha256=sha))


def test_a_stored_match_re_simulates_identically(recorded):
    db, data_dir = recorded
    for match_id in (1, 2):
        result = verify_match(db, match_id, data_dir=data_dir)
        assert result.ok and result.steps == 150, result.message
        assert "identical" in result.message


def test_a_damaged_file_is_caught_by_its_checksum(recorded):
    db, data_dir = recorded
    with db.session() as session:
        path = data_dir / session.get(Match, 1).trajectory_path
    data = bytearray(path.read_bytes())
    data[-40] ^= 0x01
    path.write_bytes(bytes(data))
    result = verify_match(db, 1, data_dir=data_dir)
    assert not result.ok and "does not match its recorded sha256" in result.message


def test_a_consistently_rewritten_trajectory_is_caught_by_re_simulation(recorded):
    db, data_dir = recorded

    def nudge(arrays):
        arrays["robots"][60, 2, 0] += 0.01  # blue_2 moved by a centimetre at step 60

    _rewrite(db, data_dir, 1, nudge)
    result = verify_match(db, 1, data_dir=data_dir)
    assert not result.ok and "differs from the trajectory at step 60 (robots)" in result.message

    def other_actions(arrays):
        arrays["actions"][30:] = np.clip(arrays["actions"][30:] + 0.5, -1, 1)

    _rewrite(db, data_dir, 2, other_actions)
    result = verify_match(db, 2, data_dir=data_dir)
    assert not result.ok and "differs from the trajectory at step" in result.message
    step = int(result.message.split("at step ")[1].split()[0])
    assert step > 30  # the new actions move the robots from step 31 on


def test_matches_without_a_replay_are_clear_errors(recorded):
    db, data_dir = recorded
    assert "no match with id 9" in verify_match(db, 9, data_dir=data_dir).message
    with db.session() as session:
        session.execute(update(Match).where(Match.id == 2).values(status="failed"))
    assert "has no replay: it is failed" in verify_match(db, 2, data_dir=data_dir).message


def _store_arena(db, match_id, change) -> None:
    """Rewrite match `match_id`'s stored arena config dict with `change(dict)`."""
    with db.session() as session:
        arena = dict(session.get(Match, match_id).arena)
        change(arena)
        session.execute(update(Match).where(Match.id == match_id).values(arena=arena))


def test_a_match_recorded_by_an_older_arena_is_no_mismatch(recorded):
    db, data_dir = recorded
    assert load_stored_match(db, 1, data_dir=data_dir).cfg.dynamics_version == DYNAMICS_VERSION
    _store_arena(db, 1, lambda arena: arena.pop("dynamics_version"))  # stored before it existed
    _store_arena(db, 2, lambda arena: arena.update(dynamics_version=1))
    for match_id in (1, 2):
        assert load_stored_match(db, match_id, data_dir=data_dir).cfg.dynamics_version == 1
        result = verify_match(db, match_id, data_dir=data_dir)
        assert not result.ok and result.outdated and result.steps == 0
        assert result.message == (
            f"match {match_id}: recorded by an older arena (dynamics version 1; this arena is "
            f"version {DYNAMICS_VERSION}): it cannot be re-simulated. Its stored trajectory (150 "
            "steps) matches its checksum and still replays."
        )
    # a damaged file is still caught first, as such
    with db.session() as session:
        path = data_dir / session.get(Match, 1).trajectory_path
    data = bytearray(path.read_bytes())
    data[-40] ^= 0x01
    path.write_bytes(bytes(data))
    result = verify_match(db, 1, data_dir=data_dir)
    assert not result.outdated and "does not match its recorded sha256" in result.message


def test_a_match_recorded_by_an_older_arena_still_replays(recorded, tmp_path):
    from rerun.chunk import RrdReader

    db, data_dir = recorded
    _store_arena(db, 1, lambda arena: arena.pop("dynamics_version"))
    out = tmp_path / "old.rrd"
    result = CliRunner().invoke(app, ["replay", "1", "-o", str(out)])
    assert result.exit_code == 0, result.output
    chunks = RrdReader(out).stream().to_chunks()
    assert sum(c.num_rows for c in chunks if c.entity_path == "/ball" and not c.is_static) == 151
    result = CliRunner().invoke(app, ["replay", "1", "--verify"])
    assert result.exit_code == 3, result.output  # neither verified (0) nor a mismatch (1)
    assert result.output.startswith("NOT RE-SIMULATED match 1: recorded by an older arena")
    assert "verified" not in result.output


def test_a_match_planned_before_a_physics_change_is_played_and_stored_by_this_arena(
    league_env,
):
    from league.store import played_arena

    db = open_database(get_settings().database)
    with db.session() as session:
        agents = resolve_participants(session, ["scripted", "random"])
        config = TournamentConfig(format="round-robin", agents=(agents[0].id, agents[1].id),
                                  matches_per_pair=2, match_steps=60)  # fmt: skip
        tid = create_tournament(session, config).id
        for match in session.scalars(select(Match).where(Match.tournament_id == tid)):
            arena = dict(match.arena)
            arena.pop("dynamics_version")  # as planned by the arena before version 2
            match.arena = arena
    with db.session() as session:
        jobs = [job_for(m) for m in claim_batch(session, tid, "r", size=2)]
    assert {j.arena["dynamics_version"] for j in jobs} == {DYNAMICS_VERSION}
    for outcome in play_batch(jobs):
        assert record_outcome(db, outcome, runner_id="r", data_dir=league_env)
    for job in jobs:
        assert verify_match(db, job.match_id, data_dir=league_env).ok
    assert played_arena({"dynamics_version": DYNAMICS_VERSION}) == {
        "dynamics_version": DYNAMICS_VERSION
    }
    db.dispose()


def test_a_stored_arena_from_a_newer_arena_does_not_read(recorded):
    db, data_dir = recorded
    _store_arena(db, 1, lambda arena: arena.update(dynamics_version=DYNAMICS_VERSION + 1))
    result = verify_match(db, 1, data_dir=data_dir)
    assert not result.ok and not result.outdated
    assert "its stored arena config does not read: dynamics_version must be" in result.message


def test_replay_verify_from_the_command_line(recorded):
    result = CliRunner().invoke(app, ["replay", "1", "--verify"])
    assert result.exit_code == 0 and "verified" in result.output, result.output
    result = CliRunner().invoke(app, ["replay", "7", "--verify"])
    assert result.exit_code == 1 and "no match with id 7" in result.output
    result = CliRunner().invoke(app, ["replay", "1", "--spawn", "--out", "x.rrd"])
    assert result.exit_code != 0 and "at most one of" in result.output


def test_replay_writes_the_stored_match_as_an_rrd(recorded, tmp_path):
    from rerun.chunk import RrdReader

    out = tmp_path / "one.rrd"
    result = CliRunner().invoke(app, ["replay", "1", "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert f"rerun {out}" in result.output
    rows = {}
    for chunk in RrdReader(out).stream().to_chunks():
        if not chunk.is_static:  # frames only, not the static styling
            rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    assert rows["/ball"] == 151 and rows["/robots/yellow/2/centre"] == 151


def test_a_match_streams_live_to_a_recording(league_env, tmp_path):
    from rerun.chunk import RrdReader

    out = tmp_path / "live.rrd"
    args = ["match", "scripted", "random", "--steps", "60", "--rerun", str(out)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    rows = {}
    for chunk in RrdReader(out).stream().to_chunks():
        if not chunk.is_static:  # frames only, not the static styling
            rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    assert rows["/ball"] == 61  # the kickoff state and 60 steps
    assert "/events" in rows and "/stats/ball_speed" in rows


def _phrl_bundle(tmp_path):
    from agents.marl.algo import AlgoConfig, Learner
    from agents.phrl.bundle import export_phrl_bundle
    from agents.phrl.coach import COND_DIM
    from agents.phrl.sppn import SPPN, predictor_state

    layers = Learner(AlgoConfig(hidden=8, cond_dim=COND_DIM), seed=0).actor.numpy_layers()
    return export_phrl_bundle(tmp_path / "p", layers, coach="sppn",
                              predictor_state=predictor_state(SPPN(0)), name="p",
                              version="1.0.0", description="test")  # fmt: skip


def _entity_paths(rrd) -> set[str]:
    from rerun.chunk import RrdReader

    return {c.entity_path for c in RrdReader(rrd).stream().to_chunks() if not c.is_static}


def test_a_phrl_team_streams_its_coach_live(league_env, tmp_path):
    out = tmp_path / "live.rrd"
    args = ["match", str(_phrl_bundle(tmp_path)), "scripted", "--steps", "80", "--rerun", str(out)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    paths = _entity_paths(out)
    assert {"/coach/blue/0/subtask", "/coach/blue/2/subtask"} <= paths
    assert not any(p.startswith("/coach/yellow") for p in paths)  # scripted has no coach


def test_a_stored_phrl_match_replays_with_its_coach_re_run(league_env, tmp_path):
    from agents.base import TeamObservation
    from agents.registry import make_team
    from league.replays import coach_track

    bundle = _phrl_bundle(tmp_path)
    db = open_database(get_settings().database)
    with db.session() as session:
        agents = resolve_participants(session, ["scripted", str(bundle)])
        config = TournamentConfig(format="round-robin", agents=(agents[0].id, agents[1].id),
                                  matches_per_pair=2, match_steps=90)  # fmt: skip
        tid = create_tournament(session, config).id
        jobs = [job_for(m) for m in claim_batch(session, tid, "r", size=2)]
    for outcome in play_batch(jobs):
        assert record_outcome(db, outcome, runner_id="r", data_dir=league_env)
    stored = load_stored_match(db, 1, data_dir=league_env)
    side = next(iter(stored.coach_sources))
    track = coach_track(stored)
    assert track is not None and len(track) == 91 and track[-1] is None
    assert set(track[0]) == {side} and len(track[0][side]["subtasks"]) == 3
    # the first decision is the coach's on the stored match's first observation
    team = make_team(bundle)
    team.reset(stored.seed + (0 if side == "blue" else 1))
    from arena.match import Match as ArenaMatch

    first = ArenaMatch(stored.cfg).reset(seed=stored.seed)
    team.act(TeamObservation(side=side, step=0, obs=first.obs(side)))
    assert track[0][side]["subtasks"] == team.coach_state.subtasks
    out = tmp_path / "m1.rrd"
    result = CliRunner().invoke(app, ["replay", "1", "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert f"/coach/{side}/0/subtask" in _entity_paths(out)
    db.dispose()
