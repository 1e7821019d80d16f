"""ScriptedTeam, compiled, decides as the plain-float implementation did: the states of 8
match seats and of 12 rows of random states, with the actions that implementation took in
them (`scripted_golden`: recorded before the team was compiled), are played again with `act`
and with lockstep batches whose rows start and restart at different steps; every action must
be the same float32, bit for bit. ChaseTeam, which shares the drive control, is held to its
recorded actions too.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from agents.base import RandomTeam, TeamObservation
from agents.play import Fixture, play_match, play_matches
from agents.scripted import ChaseTeam, ScriptedTeam
from agents.scripted.geometry import hypot
from agents.scripted.team import Memory
from arena.config import ArenaConfig, Mode
from arena.variation import PROFILES
from tests.agents import scripted_golden as golden

STEPS = golden.STEPS


@dataclasses.dataclass(frozen=True)
class Recorded:
    """One seat: what the plain-float team saw and did at every step (and chase's actions)."""

    observations: list[TeamObservation]
    actions: np.ndarray
    chase: np.ndarray


@pytest.fixture(scope="module")
def recorded() -> list[Recorded]:
    data = np.load(golden.PATH)
    seats = [
        Recorded(golden.observations(robots, ball), actions, chase)
        for robots, ball, actions, chase in zip(
            data["robots"], data["ball"], data["scripted"], data["chase"], strict=True
        )
    ]
    assert len(seats) == 8 and all(len(s.observations) == STEPS for s in seats)
    return seats


@pytest.fixture(scope="module")
def random_rows() -> list[Recorded]:
    data = np.load(golden.PATH)
    rows = golden.random_rows()
    return [
        Recorded(row, actions, chase)
        for row, actions, chase in zip(
            rows, data["random_scripted"], data["random_chase"], strict=True
        )
    ]


def first_mismatch(team_type: type, seat: Recorded, expected: np.ndarray) -> int | None:
    """The first step at which a fresh team's `act` differs from `expected`, else None."""
    team = team_type()
    for k, observation in enumerate(seat.observations):
        if not np.array_equal(team.act(observation), expected[k]):
            return k
    return None


def test_act_decides_as_the_plain_float_team_in_recorded_matches(recorded) -> None:
    assert [first_mismatch(ScriptedTeam, s, s.actions) for s in recorded] == [None] * 8
    assert [first_mismatch(ChaseTeam, s, s.chase) for s in recorded] == [None] * 8


def test_act_decides_as_the_plain_float_team_on_random_states(random_rows) -> None:
    """States no match would reach (one after another at random) take the team down the
    branches that recorded matches seldom do."""
    assert [first_mismatch(ScriptedTeam, r, r.actions) for r in random_rows] == [None] * 12
    assert [first_mismatch(ChaseTeam, r, r.chase) for r in random_rows] == [None] * 12


def schedule(n: int) -> list[list[tuple[int, int]]]:
    """Each row's feed, (recorded seat, its step) per lockstep step: a first match cut short
    after a different number of steps in every row (0 for row 0), a whole match, then the
    start of another match until the longest row is done; each match from its step 0."""
    cuts = [(STEPS // n) * i for i in range(n)]
    length = max(cuts) + STEPS
    rows = []
    for i, cut in enumerate(cuts):
        feed = [((i + 3) % n, k) for k in range(cut)] + [(i, k) for k in range(STEPS)]
        feed += [((i + 5) % n, k) for k in range(length - len(feed))]
        rows.append(feed)
    return rows


def test_act_batch_decides_as_the_plain_float_team(recorded, random_rows) -> None:
    seats = recorded + random_rows[:4]
    # the random rows are shorter: replay each of their steps within STEPS
    rows = schedule(len(seats))
    team = ScriptedTeam()
    team.reset_batch(list(range(len(rows))))
    mismatches = []
    for t in range(len(rows[0])):
        feed = [
            (seat, k if seat < len(recorded) else k % golden.RANDOM_STEPS)
            for seat, k in (row[t] for row in rows)
        ]
        # a new match in a row is noticed from its step going back to 0; odd rows are also
        # told so explicitly, which must make no difference
        team.reset_rows([i for i, (_, k) in enumerate(feed) if k == 0 and t > 0 and i % 2])
        out = team.act_batch([seats[seat].observations[k] for seat, k in feed])
        assert out.shape == (len(rows), 3, 2) and out.dtype == np.float32
        for i, (seat, k) in enumerate(feed):
            if not np.array_equal(out[i], seats[seat].actions[k]):
                mismatches.append((t, i, seat, k))
    assert mismatches == [], f"{len(mismatches)} differ; (t, row, seat, step): {mismatches[:5]}"


def test_the_recorded_matches_reach_the_branches_that_matter(recorded) -> None:
    """The identity above covers the kickoff wall, the stuck guards' escapes and both roles
    of each field player (read back from the memory of a batch replaying the matches)."""
    team = ScriptedTeam()
    team.reset_batch(list(range(len(recorded))))
    walls = escapes = 0
    attackers = set()
    for k in range(STEPS):
        team.act_batch([r.observations[k] for r in recorded])
        memory = team.batch
        walls += int(memory.wall_active.sum())
        escapes += int(memory.escaping.sum())
        attackers |= {(i, int(a)) for i, a in enumerate(memory.attacker)}
    assert walls > 50 and escapes > 20
    assert len(attackers) > len(recorded)  # some match saw both robots attack


def test_lockstep_matches_in_a_batch_play_as_alone() -> None:
    cfg = ArenaConfig(mode=Mode.MATCH, match_steps=300, variation=PROFILES["standard"])
    scripted = ScriptedTeam()
    teams = [scripted, RandomTeam(), ChaseTeam()]
    fixtures = [Fixture(0, 1, 7), Fixture(1, 0, 8), Fixture(2, 0, 9), Fixture(0, 0, 10)]
    batched = play_matches(teams, fixtures, cfg=cfg, record=True)
    # one seat in each of the first three matches, both in the last
    assert scripted.batch is not None and len(scripted.batch) == 5
    for fixture, report in zip(fixtures, batched, strict=True):
        blue, yellow = type(teams[fixture.blue])(), type(teams[fixture.yellow])()
        alone = play_match(blue, yellow, cfg=cfg, seed=fixture.seed, record=True)
        assert report.events == alone.events
        assert report.trajectory.to_bytes() == alone.trajectory.to_bytes()
        assert report.faults == {"blue": 0, "yellow": 0}


def test_act_batch_refuses_what_it_cannot_play(recorded) -> None:
    team = ScriptedTeam()
    observation = recorded[0].observations[0]
    with pytest.raises(RuntimeError, match="reset_batch"):
        team.act_batch([observation])
    team.reset_batch([0, 1])
    with pytest.raises(RuntimeError, match="reset_batch"):
        team.act_batch([observation])
    blind = dataclasses.replace(observation, state=None)
    with pytest.raises(ValueError, match="privileged"):
        team.act_batch([observation, blind])
    with pytest.raises(ValueError, match="privileged"):
        team.act(blind)
    team.reset_batch([])
    assert team.act_batch([]).shape == (0, 3, 2)
    with pytest.raises(RuntimeError, match="reset_batch"):
        ScriptedTeam().reset_rows([0])
    with pytest.raises(ValueError, match="rows"):
        Memory(-1)


def test_reset_rows_forgets_only_those_rows(recorded) -> None:
    team = ScriptedTeam()
    team.reset_batch([0, 1])
    for k in range(60):
        team.act_batch([recorded[0].observations[k]] * 2)
    memory = team.batch
    assert (memory.counters[:, 1] == 59).all() and (memory.guard_counts[:, :, 0] > 0).all()
    team.reset_rows([1])
    assert memory.counters[:, 1].tolist() == [59, -1]
    assert memory.guard_counts[1, :, 0].tolist() == [0, 0, 0] and memory.guard_counts[0].any()
    assert memory.attacker[1] == 2 and memory.aim_y[1] == 0.0
    # and a reset team plays a match again from its start as a fresh one does
    team.reset()
    assert first_mismatch(ScriptedTeam, recorded[2], recorded[2].actions) is None


def test_hypot_is_cpythons() -> None:
    """`geometry.hypot` against `math.hypot` where the C library's differs from it."""
    import math

    rng = np.random.default_rng(0)
    values = np.concatenate(
        [rng.uniform(-2, 2, (20000, 2)), rng.uniform(-1e-7, 1e-7, (2000, 2)), [[0.0, 0.0]]]
    )
    values = np.concatenate([values, [[3.0, 4.0], [5e-324, 1e-310], [-0.0, 2.0]]])
    assert all(hypot(a, b) == math.hypot(a, b) for a, b in values.tolist())
    assert hypot(math.inf, math.nan) == math.inf and math.isnan(hypot(math.nan, 1.0))
    differs = sum(float(np.hypot(a, b)) != math.hypot(a, b) for a, b in values.tolist())
    assert differs > 20  # the test would find a plain hypot out
