"""ScriptedTeam.act_batch plays exactly as act: matches are played one at a time with the
per-match code (`ScriptedTeam.act`, the plain-float implementation), every step's observation
and action recorded, and the same observations are then fed to one lockstep batch, whose rows
start and restart at different steps; every action must be the same float32, bit for bit, on
both of act_batch's paths (numpy's `ScriptedBatch`, and the plain-float rows of small batches).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from agents.base import RandomTeam, Team, TeamObservation, observe_team
from agents.play import Fixture, play_match, play_matches
from agents.scripted import ChaseTeam, ScriptedTeam
from agents.scripted.batch import ScriptedBatch
from agents.scripted.team import BATCH_MIN_ROWS
from arena.config import ArenaConfig, Mode
from arena.match import Match
from arena.state import Side, WorldState, other_team
from arena.variation import PROFILES

STEPS = 400
CFG = ArenaConfig(mode=Mode.MATCH, match_steps=STEPS, variation=PROFILES["standard"])
# (seed, scripted's side, opponent): both colours, against random, chase (whose kickoffs the
# wall must stop) and scripted itself (both of whose seats are recorded)
SCENES = [
    (0, "blue", "random"),
    (1, "yellow", "random"),
    (2, "blue", "chase"),
    (3, "yellow", "chase"),
    (4, "blue", "scripted"),
    (5, "blue", "scripted"),
]
NUMPY, ROWS = 1, 10**9  # batch_min_rows that take act_batch down each of its paths


@dataclasses.dataclass(frozen=True)
class Recorded:
    """One scripted seat of a match played with `act`: what it saw and did at every step."""

    observations: list[TeamObservation]
    actions: list[np.ndarray]


def opponent(kind: str) -> Team:
    return {"random": RandomTeam, "chase": ChaseTeam, "scripted": ScriptedTeam}[kind]()


def record(seed: int, side: Side, kind: str) -> list[Recorded]:
    """Play a match with `ScriptedTeam.act` for `side` (and for the other side too when the
    opponent is scripted) and record each scripted seat."""
    match = Match(CFG)
    result = match.reset(seed=seed)
    teams = {side: ScriptedTeam(), other_team(side): opponent(kind)}
    for i, team in enumerate(teams.values()):
        team.reset(seed + i)
    seats = {s: Recorded([], []) for s, team in teams.items() if isinstance(team, ScriptedTeam)}
    while not result.done:
        actions = {}
        for s, team in teams.items():
            observation = observe_team(result, s, privileged=team.privileged)
            actions[s] = team.act(observation)
            if s in seats:
                seats[s].observations.append(observation)
                seats[s].actions.append(actions[s])
        result = match.step(actions["blue"], actions["yellow"])
    return list(seats.values())


@pytest.fixture(scope="module")
def recorded() -> list[Recorded]:
    seats = [seat for scene in SCENES for seat in record(*scene)]
    assert len(seats) == 8 and all(len(s.actions) == STEPS for s in seats)
    return seats


def schedule(recorded: list[Recorded]) -> list[list[tuple[int, int]]]:
    """Each row's feed, (recorded seat, its step) per lockstep step: a first match cut short
    after a different number of steps in every row (0 for row 0), a whole match, then the
    start of another match until the longest row is done; each match from its step 0."""
    n = len(recorded)
    cuts = [37 * i for i in range(n)]
    length = max(cuts) + STEPS
    rows = []
    for i, cut in enumerate(cuts):
        feed = [((i + 3) % n, k) for k in range(cut)] + [(i, k) for k in range(STEPS)]
        feed += [((i + 5) % n, k) for k in range(length - len(feed))]
        rows.append(feed)
    return rows


@pytest.mark.parametrize("min_rows", [NUMPY, ROWS], ids=["numpy", "plain-rows"])
def test_act_batch_gives_acts_actions_bit_for_bit(recorded: list[Recorded], min_rows: int):
    rows = schedule(recorded)
    team = ScriptedTeam()
    team.batch_min_rows = min_rows
    team.reset_batch(list(range(len(rows))))
    assert (team.batch is not None) == (min_rows == NUMPY)
    mismatches = []
    for t in range(len(rows[0])):
        feed = [row[t] for row in rows]
        # a new match in a row is noticed from its step going back to 0; odd rows are also
        # told so explicitly, which must make no difference
        team.reset_rows([i for i, (_, k) in enumerate(feed) if k == 0 and t > 0 and i % 2])
        out = team.act_batch([recorded[seat].observations[k] for seat, k in feed])
        assert out.shape == (len(rows), 3, 2) and out.dtype == np.float32
        for i, (seat, k) in enumerate(feed):
            if not np.array_equal(out[i], recorded[seat].actions[k]):
                mismatches.append((t, i, seat, k))
    assert mismatches == [], f"{len(mismatches)} differ; (t, row, seat, step): {mismatches[:5]}"


def test_the_recorded_matches_reach_the_branches_that_matter(recorded: list[Recorded]) -> None:
    """The identity above covers the kickoff wall, the stuck guards' escapes and both roles
    of each field player (read back from a numpy batch replaying the recorded matches)."""
    batch = ScriptedBatch(len(recorded))
    walls = escapes = 0
    attackers = set()
    for k in range(STEPS):
        states = [r.observations[k].state for r in recorded]
        robots, ball = np.stack([s.robots for s in states]), np.stack([s.ball for s in states])
        batch.act(robots, ball, np.full(len(recorded), k))
        walls += int((batch.wall_steps >= 0).sum())
        escapes += int((batch.escape_left > 0).sum())
        attackers |= {(i, int(a)) for i, a in enumerate(batch.attacker)}
    assert walls > 50 and escapes > 20
    assert len(attackers) > len(recorded)  # some match saw both robots attack


def test_lockstep_matches_in_a_numpy_batch_play_as_alone() -> None:
    cfg = dataclasses.replace(CFG, match_steps=300)
    scripted = ScriptedTeam()
    scripted.batch_min_rows = NUMPY
    teams = [scripted, RandomTeam(), ChaseTeam()]
    fixtures = [Fixture(0, 1, 7), Fixture(1, 0, 8), Fixture(2, 0, 9), Fixture(0, 0, 10)]
    batched = play_matches(teams, fixtures, cfg=cfg, record=True)
    # one seat in each of the first three matches, both in the last
    assert scripted.batch is not None and len(scripted.batch) == 5
    for fixture, report in zip(fixtures, batched, strict=True):
        # fresh teams: a batch of one is played by the plain-float code
        blue, yellow = type(teams[fixture.blue])(), type(teams[fixture.yellow])()
        alone = play_match(blue, yellow, cfg=cfg, seed=fixture.seed, record=True)
        assert report.events == alone.events
        assert report.trajectory.to_bytes() == alone.trajectory.to_bytes()
        assert report.faults == {"blue": 0, "yellow": 0}


def random_states(rng: np.random.Generator, steps: int) -> list[TeamObservation]:
    """One row's observations: states drawn at random (each a step after the last), many of
    them set up for the branches that matches reach rarely: a ball at rest (on the centre
    spot with a striker behind it, or anywhere), in the own goal area with the keeper in its
    goal, rolling at the own goal off a side wall, against a side wall or a corner, a robot
    right on the ball, and runs of states that barely move (the stuck guards)."""
    out: list[TeamObservation] = []
    robots, ball = np.zeros((6, 6)), np.zeros(4)
    for step in range(steps):
        if out and rng.random() < 0.35:  # almost where it was: pushing without moving
            robots, ball = robots.copy(), ball.copy()
            robots[:, :2] += rng.normal(0.0, 5e-4, (6, 2))
        else:
            robots = np.column_stack(
                [
                    rng.uniform(-0.8, 0.8, 6),
                    rng.uniform(-0.7, 0.7, 6),
                    rng.uniform(-np.pi, np.pi, 6),
                    rng.normal(0.0, 0.5, (6, 2)),
                    rng.normal(0.0, 5.0, 6),
                ]
            )
            ball = np.array(
                [rng.uniform(-0.8, 0.8), rng.uniform(-0.7, 0.7), *rng.normal(0, 0.6, 2)]
            )
            scene = rng.integers(8)
            if scene == 0:  # the other team's kickoff placement
                ball = np.array([*rng.normal(0.0, 0.01, 2), 0.0, 0.0])
                robots[3, :2] = ball[:2] + [0.10, 0.0]
            elif scene == 1:  # at rest anywhere
                ball[2:] = 0.0
            elif scene == 2:  # the keeper's business: the ball in its area, it in its goal
                ball = np.array(
                    [rng.uniform(-0.76, -0.55), rng.uniform(-0.3, 0.3), *ball[2:] * 0.2]
                )
                robots[0, :2] = [rng.uniform(-0.8, -0.7), rng.uniform(-0.2, 0.2)]
            elif scene == 3:  # rolling at the own goal line, to bounce off a side wall first
                ball = np.array([rng.uniform(-0.3, 0.3), rng.choice([-0.6, 0.6]), -1.5, 0.0])
                ball[3] = -np.sign(ball[1]) * rng.uniform(1.0, 3.0) * 1.5
            elif scene == 4:  # against a side wall in the own third, or in a corner
                ball[:2] = [
                    rng.uniform(-0.74, -0.35),
                    rng.choice([-1, 1]) * rng.uniform(0.55, 0.64),
                ]
            elif scene == 5:  # a robot right on the ball
                robots[rng.integers(3), :2] = ball[:2]
        robots.setflags(write=False)
        ball.setflags(write=False)
        state = WorldState(step=step, sim_time_s=step * 0.025, ball=ball, robots=robots)
        out.append(TeamObservation(side="blue", step=step, obs=np.zeros((3, 40)), state=state))
    return out


def test_act_batch_gives_acts_actions_on_random_states() -> None:
    """States no match would reach (one after another at random) take the batch down the
    branches that recorded matches seldom do; every row must still be `act`'s."""
    rng = np.random.default_rng(19)
    rows = [random_states(rng, 150) for _ in range(12)]
    team = ScriptedTeam()
    team.batch_min_rows = NUMPY
    team.reset_batch(list(range(len(rows))))
    alone = [ScriptedTeam() for _ in rows]
    for k in range(len(rows[0])):
        out = team.act_batch([row[k] for row in rows])
        for i, (single, row) in enumerate(zip(alone, rows, strict=True)):
            assert np.array_equal(out[i], single.act(row[k])), f"row {i}, step {k}"


def test_batches_from_batch_min_rows_on_are_played_in_numpy() -> None:
    team = ScriptedTeam()
    team.reset_batch([None] * (BATCH_MIN_ROWS - 1))
    assert team.batch is None
    team.reset_batch([None] * BATCH_MIN_ROWS)
    assert isinstance(team.batch, ScriptedBatch) and len(team.batch) == BATCH_MIN_ROWS


@pytest.mark.parametrize("min_rows", [NUMPY, ROWS], ids=["numpy", "plain-rows"])
def test_act_batch_refuses_what_it_cannot_play(recorded: list[Recorded], min_rows: int):
    team = ScriptedTeam()
    team.batch_min_rows = min_rows
    observation = recorded[0].observations[0]
    with pytest.raises(RuntimeError, match="reset_batch"):
        team.act_batch([observation])
    team.reset_batch([0, 1])
    with pytest.raises(RuntimeError, match="reset_batch"):
        team.act_batch([observation])
    blind = dataclasses.replace(observation, state=None)
    with pytest.raises(ValueError, match="privileged"):
        team.act_batch([observation, blind])
    team.reset_batch([])
    assert team.act_batch([]).shape == (0, 3, 2)


def test_reset_rows_forgets_only_those_rows(recorded: list[Recorded]) -> None:
    batch = ScriptedBatch(2)
    for k in range(60):
        states = [recorded[0].observations[k].state] * 2
        batch.act(np.stack([s.robots for s in states]), np.stack([s.ball for s in states]), [k, k])
    assert (batch.last_step == 59).all() and (batch.guard_count > 0).all()
    batch.reset([1])
    assert batch.last_step.tolist() == [59, -1] and batch.guard_count[1].tolist() == [0, 0, 0]
    assert batch.attacker[1] == 2 and batch.aim_y[1] == 0.0 and batch.guard_count[0].any()
    with pytest.raises(ValueError, match="robots"):
        batch.act(np.zeros((3, 6, 6)), np.zeros((3, 4)), np.zeros(3))
