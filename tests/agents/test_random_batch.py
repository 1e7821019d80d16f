"""RandomTeam.act_batch plays every match as `act` would alone, bit for bit (each match keeps
its own generator; the noise processes are stepped at once), and `observe_team` hands a
privileged team exactly `WorldState.in_frame`'s state."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from agents.base import NOISE_BLOCK_STEPS, RandomTeam, observe_team, state_in_frame
from agents.play import Fixture, play_match, play_matches
from arena.config import ArenaConfig
from arena.match import Match
from arena.state import WorldState

STEPS = 3 * NOISE_BLOCK_STEPS + 5  # across several blocks of drawn normals


def alone(seeds: list[int | None]) -> list[RandomTeam]:
    teams = [RandomTeam() for _ in seeds]
    for team, seed in zip(teams, seeds, strict=True):
        team.reset(seed)
    return teams


def test_act_batch_gives_acts_actions_bit_for_bit_across_reset_batch() -> None:
    team = RandomTeam()
    for seeds in ([7], [11, 12, 13], list(range(40, 50)), [5, 7]):
        team.reset_batch(seeds)
        singles = alone(seeds)
        for step in range(STEPS):
            out = team.act_batch([None] * len(seeds))
            expected = np.stack([single.act(None) for single in singles])
            assert out.shape == (len(seeds), 3, 2) and out.dtype == np.float32
            assert out.tobytes() == expected.tobytes(), f"seeds {seeds}, step {step}"


def test_act_batch_returns_fresh_arrays() -> None:
    team = RandomTeam()
    team.reset_batch([3, 4])
    first = team.act_batch([None, None])
    kept = first.copy()
    first[:] = 0.0
    team.act_batch([None, None])
    (single,) = alone([3])
    assert kept[0].tobytes() == single.act(None).tobytes()


def test_act_batch_refuses_what_it_cannot_play() -> None:
    team = RandomTeam()
    with pytest.raises(RuntimeError, match="reset_batch"):
        team.act_batch([None])
    team.reset_batch([1, 2])
    with pytest.raises(RuntimeError, match="reset_batch"):
        team.act_batch([None])
    team.reset_batch([])
    assert team.act_batch([]).shape == (0, 3, 2)


def test_random_matches_in_a_batch_play_as_alone() -> None:
    cfg = ArenaConfig(match_steps=200)
    teams = [RandomTeam(), RandomTeam()]
    fixtures = [Fixture(0, 1, 3), Fixture(1, 0, 4), Fixture(0, 0, 5)]
    batched = play_matches(teams, fixtures, cfg=cfg, record=True)
    for fixture, report in zip(fixtures, batched, strict=True):
        single = play_match(RandomTeam(), RandomTeam(), cfg=cfg, seed=fixture.seed, record=True)
        assert report.events == single.events
        assert report.trajectory.to_bytes() == single.trajectory.to_bytes()


def test_state_in_frame_is_in_frame_bit_for_bit() -> None:
    # state_in_frame builds the record field by field: a new WorldState field must be added there
    names = [f.name for f in dataclasses.fields(WorldState)]
    assert names == ["step", "sim_time_s", "ball", "robots", "score", "half", "swapped"]
    rng = np.random.default_rng(0)
    for trial in range(40):
        robots = rng.normal(size=(6, 6))
        robots[:, 2] = rng.uniform(-math.pi, math.pi, 6)
        robots[:3, 2] = [math.pi, -0.0, 0.0] if trial % 4 == 0 else robots[:3, 2]
        state = WorldState(
            step=trial,
            sim_time_s=0.025 * trial,
            ball=rng.normal(size=4),
            robots=robots,
            score=(1, 2),
            half=1 + trial % 2,
            swapped=trial % 3 == 0,
        )
        for side in ("blue", "yellow"):
            expected, got = state.in_frame(side), state_in_frame(state, side)
            for name in names:
                want, have = getattr(expected, name), getattr(got, name)
                if isinstance(want, np.ndarray):
                    assert have.dtype == want.dtype and have.shape == want.shape
                    assert have.tobytes() == want.tobytes(), (trial, side, name)
                    assert not have.flags.writeable and have.flags.c_contiguous
                    assert not np.shares_memory(have, getattr(state, name))
                else:
                    assert type(have) is type(want) and have == want, (trial, side, name)


def test_observe_team_gives_privileged_teams_the_state_in_their_frame() -> None:
    match = Match(ArenaConfig(match_steps=50))
    result = match.reset(seed=2)
    for _ in range(10):
        result = match.step(np.full((3, 2), 0.5), np.full((3, 2), -0.3))
    for side in ("blue", "yellow"):
        seen = observe_team(result, side, privileged=True)
        assert seen.state.robots.tobytes() == result.state.in_frame(side).robots.tobytes()
        assert seen.state.ball.tobytes() == result.state.in_frame(side).ball.tobytes()
        assert seen.obs is result.obs(side) and seen.step == result.state.step
        assert observe_team(result, side, privileged=False).state is None
