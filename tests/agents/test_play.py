"""Robust match play: faults stop a team's wheels for the step, are recorded, and forfeit."""

from __future__ import annotations

import time

import numpy as np
import pytest

from agents.base import BaseTeam, RandomTeam, StillTeam, TeamObservation
from agents.play import MatchReport, play_match, team_summary
from arena.config import ArenaConfig, Mode

SHORT = ArenaConfig(mode=Mode.MATCH, match_steps=60)


class Raising(BaseTeam):
    name = "raising"

    def act(self, observation: TeamObservation) -> np.ndarray:
        raise RuntimeError("boom")


class NaNTeam(BaseTeam):
    name = "nan"

    def act(self, observation: TeamObservation) -> np.ndarray:
        return np.full((3, 2), np.nan)


class WrongShape(BaseTeam):
    name = "wrong-shape"

    def act(self, observation: TeamObservation) -> np.ndarray:
        return np.zeros(4)


class Sleepy(BaseTeam):
    """Over the budget on every other step."""

    name = "sleepy"

    def __init__(self) -> None:
        self.calls = 0

    def act(self, observation: TeamObservation) -> np.ndarray:
        self.calls += 1
        if self.calls % 2 == 0:
            time.sleep(0.08)
        return np.ones((3, 2), dtype=np.float32)


def kinds(report: MatchReport, side: str) -> list[str]:
    return [e.kind for e in report.events if e.team == side]


@pytest.mark.parametrize(
    ("team", "kind", "message"),
    [
        (Raising(), "agent_error", "act raised RuntimeError: boom"),
        (NaNTeam(), "agent_error", "NaN or infinite"),
        (WrongShape(), "agent_error", "shape (4,), not (3, 2)"),
    ],
)
def test_a_faulty_team_gets_its_faults_recorded_and_the_match_completes(team, kind, message):
    report = play_match(team, RandomTeam(), cfg=SHORT, seed=1, max_faults=1000)
    assert report.ended == "full_time" and report.steps == 60
    faults = [e for e in report.events if e.kind == kind and e.team == "blue"]
    assert len(faults) == 60 == report.faults["blue"]  # one per step
    assert message in faults[0].message
    assert report.faults["yellow"] == 0


def test_faulty_team_wheels_are_stopped():
    report = play_match(Raising(), StillTeam(), cfg=SHORT, seed=2, max_faults=1000)
    # a kickoff formation left alone stays put: nobody touches the ball
    assert not [e for e in report.events if e.kind == "touch"]


def test_a_team_over_the_time_budget_times_out_on_those_steps_only():
    sleepy = Sleepy()
    report = play_match(StillTeam(), sleepy, cfg=SHORT, seed=3, step_budget_s=0.05)
    timeouts = [e for e in report.events if e.kind == "timeout"]
    assert len(timeouts) == 20  # every other step until the 20th fault forfeits
    assert all(e.team == "yellow" and "over the 50 ms budget" in e.message for e in timeouts)
    assert report.ended == "forfeit" and report.forfeited == "yellow"
    assert report.winner == "blue"
    assert report.events[-1].kind == "forfeit" and report.events[-1].team == "yellow"
    assert report.steps == 39  # the 40th call was the 20th fault: the match ends before step 40


def test_forfeit_after_max_faults_ends_the_match_with_the_other_side_winning():
    report = play_match(RandomTeam(), Raising(), cfg=SHORT, seed=4, max_faults=5)
    assert report.ended == "forfeit" and report.forfeited == "yellow"
    assert report.winner == "blue"
    assert report.faults["yellow"] == 5
    assert report.steps == 4  # faults on the calls for steps 1..5: the fifth ends it
    assert kinds(report, "yellow").count("agent_error") == 5


def test_a_reset_that_raises_is_a_fault_not_a_crash():
    class BadReset(StillTeam):
        def reset(self, seed=None):
            raise ValueError("no")

    report = play_match(BadReset(), StillTeam(), cfg=SHORT, seed=5)
    assert report.faults["blue"] == 1 and report.ended == "full_time"
    (error,) = [e for e in report.events if e.kind == "agent_error"]
    assert error.team == "blue" and "reset raised ValueError: no" in error.message


def test_summary_counts_from_the_event_stream():
    report = play_match(RandomTeam(), RandomTeam(), cfg=ArenaConfig(match_steps=400), seed=6)
    summary = team_summary(report)
    for i, side in enumerate(("blue", "yellow")):
        assert summary[side]["goals"] == report.score[i]
        touches = sum(1 for e in report.events if e.kind == "touch" and e.team == side)
        assert summary[side]["touches"] == touches
    total = summary["blue"]["possession"] + summary["yellow"]["possession"]
    assert 0.0 <= total <= 1.0


def test_bad_play_settings_are_clear_errors():
    with pytest.raises(ValueError, match="step_budget_s must be positive"):
        play_match(StillTeam(), StillTeam(), cfg=SHORT, step_budget_s=0)
    with pytest.raises(ValueError, match="max_faults at least 1"):
        play_match(StillTeam(), StillTeam(), cfg=SHORT, max_faults=0)


def test_same_seed_same_match():
    a = play_match(RandomTeam(), RandomTeam(), cfg=ArenaConfig(match_steps=300), seed=9)
    b = play_match(RandomTeam(), RandomTeam(), cfg=ArenaConfig(match_steps=300), seed=9)
    assert a.score == b.score
    assert [e.to_dict() for e in a.events] == [e.to_dict() for e in b.events]


def _stream(report: MatchReport) -> list[dict]:
    return [e.to_dict() for e in report.events]


def test_a_match_in_a_lockstep_batch_is_the_same_match_as_alone():
    from agents.play import Fixture, play_matches
    from agents.scripted import ScriptedTeam

    cfg = ArenaConfig(match_steps=200)
    scripted, noise = ScriptedTeam(), RandomTeam()
    fixtures = [Fixture(0, 1, 11), Fixture(1, 0, 11), Fixture(0, 1, 12), Fixture(0, 0, 13)]
    batch = play_matches([scripted, noise], fixtures, cfg=cfg)
    for f, report in zip(fixtures, batch, strict=True):
        teams = [ScriptedTeam(), RandomTeam()]
        (alone,) = play_matches(teams, [f], cfg=cfg)
        assert _stream(alone) == _stream(report) and alone.score == report.score


def test_in_a_batch_a_fault_is_charged_to_each_seat_it_touches():
    from agents.play import Fixture, play_matches

    class NaNInSecond(BaseTeam):
        name = "nan-in-second"

        def act_batch(self, observations):
            out = np.zeros((len(observations), 3, 2), dtype=np.float32)
            out[1] = np.nan
            return out

    reports = play_matches(
        [NaNInSecond(), StillTeam()], [Fixture(0, 1, 1), Fixture(0, 1, 2)], cfg=SHORT
    )
    assert reports[0].faults == {"blue": 0, "yellow": 0}
    assert reports[1].faults["blue"] == 20 and reports[1].ended == "forfeit"
    fixtures = [Fixture(0, 1, 1), Fixture(1, 0, 2)]
    raising = play_matches([Raising(), StillTeam()], fixtures, cfg=SHORT)
    assert [r.forfeited for r in raising] == ["blue", "yellow"]  # both seats of the team


def test_a_fixture_naming_a_missing_team_is_refused():
    from agents.play import Fixture, play_matches

    with pytest.raises(ValueError, match="outside the 1 given"):
        play_matches([StillTeam()], [Fixture(0, 1, 0)], cfg=SHORT)
