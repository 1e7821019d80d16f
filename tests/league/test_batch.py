"""league.batch: batches in, outcomes out, never an exception."""

from __future__ import annotations

import shutil
from pathlib import Path

from agents.bundle import load_bundle
from arena.config import ArenaConfig
from arena.trajectory import Trajectory
from league.batch import play_batch
from league.jobs import AgentSpec, MatchJob

ARENA = ArenaConfig(match_steps=50).to_dict()
RANDOM, STILL = AgentSpec(1, "random", "random"), AgentSpec(2, "still", "still")


def job(match_id: int, blue: AgentSpec = RANDOM, yellow: AgentSpec = STILL, **kw) -> MatchJob:
    return MatchJob(match_id=match_id, blue=blue, yellow=yellow, seed=match_id, arena=ARENA, **kw)


def test_a_batch_gives_one_complete_outcome_per_job_in_order():
    outcomes = play_batch([job(3), job(1, STILL, RANDOM), job(2)])
    assert [o.match_id for o in outcomes] == [3, 1, 2]
    for o in outcomes:
        assert o.ended == "full_time" and o.steps == 50 and o.error is None
        assert o.events[0]["kind"] == "kickoff"
        assert [r["side"] for r in o.team_kpis] == ["blue", "yellow"]
        assert len(o.robot_kpis) == 6
        assert Trajectory.from_bytes(o.trajectory).steps == 50
        assert o.cpu_s > 0


def test_a_bundle_changed_since_registration_is_refused_and_the_rest_play(tmp_path):
    bundle = tmp_path / "b"
    shutil.copytree(Path("agents/bundles/scripted-v1"), bundle)
    sha = load_bundle(bundle).sha256
    good = AgentSpec(3, "b", str(bundle), sha)
    stale = AgentSpec(4, "b-old", str(bundle), "0" * 64)
    outcomes = play_batch([job(1, good, STILL), job(2, stale, STILL)])
    assert outcomes[0].ended == "full_time"
    assert outcomes[1].ended == "failed" and "changed since it was registered" in outcomes[1].error


def test_unknown_teams_and_bad_settings_become_failed_outcomes():
    ghost = AgentSpec(9, "ghost", "/no/such/bundle", "f" * 64)
    nameless = AgentSpec(8, "nameless", "no-such-builtin")
    bad_arena = MatchJob(5, RANDOM, STILL, 5, {"mode": "hockey"})
    outcomes = play_batch([job(1, ghost), job(2, nameless), bad_arena, job(3)])
    assert [o.ended for o in outcomes] == ["failed", "failed", "failed", "full_time"]
    assert "cannot load /no/such/bundle" in outcomes[0].error
    assert "unknown built-in team 'no-such-builtin'" in outcomes[1].error
    assert "bad arena config" in outcomes[2].error
