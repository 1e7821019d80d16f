"""ScriptedTeam: the keeper blocks, the attacker pushes toward the opponent goal, both frames
work, actions are valid, no own goals, stuck robots get free, the other team's kickoff meets a
wall, a ball on the side wall is pushed along it, and it beats random and chase (ChaseTeam)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.base import RandomTeam, StillTeam, Team, observe_team
from agents.play import Fixture, play_match, play_matches
from agents.registry import BUILTINS, make_builtin
from agents.scripted import ChaseTeam, ScriptedTeam, kickoff
from agents.scripted.control import StuckGuard
from agents.scripted.geometry import BALL_RADIUS_M, HALF_WIDTH_M, ROBOT_HALF_M
from arena.config import ArenaConfig, Mode
from arena.events import Goal, Kickoff
from arena.match import Match, StepResult
from arena.state import Side, other_team
from arena.variation import PROFILES

ZERO = np.zeros((3, 2), dtype=np.float32)
# team-frame poses of the robots a scene does not care about: clear of the ball paths used
KEEPER = (-0.70, 0.0, math.pi / 2)
PARKED_OWN = [(-0.30, -0.55, 0.0), (0.05, -0.55, 0.0)]
PARKED_OPP = [(0.70, 0.0, math.pi / 2), (0.40, -0.55, math.pi), (0.40, 0.55, math.pi)]  # ours


def to_world(side: Side, x: float, y: float, theta: float = 0.0) -> tuple[float, float, float]:
    """A team-frame pose in world coordinates (yellow attacks -x in match mode)."""
    if side == "blue":
        return x, y, theta
    return -x, y, math.pi - theta


def to_team(side: Side, x: float, y: float) -> tuple[float, float]:
    return (x, y) if side == "blue" else (-x, y)


def scene(side: Side, ball_xy, ball_v=(0.0, 0.0), own=None, opp=None) -> tuple[Match, StepResult]:
    """A match with the ball and all robots (own, then opponents) placed in `side`'s frame;
    the returned result has settled velocities (the bodies were placed, then two idle steps
    were taken)."""
    match = Match(ArenaConfig(mode=Mode.MATCH, match_steps=100_000))
    match.reset(seed=0)
    own = own or [KEEPER, *PARKED_OWN]
    opp = opp or PARKED_OPP
    rows = [to_world(side, *p) for p in own], [to_world(side, *p) for p in opp]
    blue, yellow = rows if side == "blue" else rows[::-1]
    bx, by = to_team(side, *ball_xy)
    vx, vy = to_team(side, *ball_v)
    match._physics.place(np.array([bx, by]), np.array(blue + yellow), ball_v=np.array([vx, vy]))
    match.detector.restart()
    # the first step's finite-difference velocities span the teleport; the second's are true
    for _ in range(2):
        result = match.step(ZERO, ZERO)
    return match, result


def play(match: Match, result: StepResult, side: Side, team: Team, steps: int, opponent=None):
    """Step `team` as `side` against `opponent` (still by default); yields each result."""
    opponent = opponent or StillTeam()
    for _ in range(steps):
        ours = team.act(observe_team(result, side, privileged=True))
        theirs = opponent.act(observe_team(result, other_team(side), privileged=False))
        blue, yellow = (ours, theirs) if side == "blue" else (theirs, ours)
        result = match.step(blue, yellow)
        yield result


def team_state(result: StepResult, side: Side):
    return result.state.in_frame(side)


def goals_against(result: StepResult, side: Side) -> int:
    return sum(isinstance(e, Goal) and e.team != side for e in result.events)


SIDES = ["blue", "yellow"]


@pytest.mark.parametrize("side", SIDES)
def test_keeper_blocks_a_ball_rolling_toward_its_goal(side: Side) -> None:
    # the ball would cross the goal line at y ~ +0.09; the keeper starts at y = -0.12
    own = [(-0.70, -0.12, math.pi / 2), (-0.10, -0.55, 0.0), (0.20, -0.55, 0.0)]
    match, first = scene(side, (-0.20, 0.25), (-0.9, -0.27), own=own)
    assert team_state(first, side).ball[2] < -0.5  # the ball is really heading for goal
    team = ScriptedTeam()
    keeper_ys, conceded = [], 0
    for result in play(match, first, side, team, 60):
        state = team_state(result, side)
        keeper_ys.append(float(state.robots[0, 1]))
        conceded += goals_against(result, side)
    assert conceded == 0
    assert max(keeper_ys) > 0.0  # it moved across to block
    assert team_state(result, side).ball[0] > -0.75


@pytest.mark.parametrize("side", SIDES)
def test_still_keeper_would_concede_the_same_ball(side: Side) -> None:
    """The scene of the test above is a real threat: a keeper that stays put concedes."""
    own = [(-0.70, -0.12, math.pi / 2), (-0.10, -0.55, 0.0), (0.20, -0.55, 0.0)]
    match, first = scene(side, (-0.20, 0.25), (-0.9, -0.27), own=own)
    assert sum(goals_against(r, side) for r in play(match, first, side, StillTeam(), 60)) == 1


@pytest.mark.parametrize("side", SIDES)
def test_attacker_goes_round_the_ball_and_pushes_it_forward(side: Side) -> None:
    # the attacker starts on the wrong side of the ball (between it and the opponent goal)
    own = [KEEPER, (-0.40, -0.45, 0.0), (0.30, 0.10, math.pi)]
    match, first = scene(side, (0.0, 0.20), own=own)
    team = ScriptedTeam()
    xs = [float(team_state(first, side).ball[0])]
    for result in play(match, first, side, team, 100):  # 2.5 s
        xs.append(float(team_state(result, side).ball[0]))
        if result.goal is not None:
            break
    assert min(xs) > -0.03  # never pushed back toward its own goal
    assert max(xs) > 0.30 or result.goal == side


@pytest.mark.parametrize("side", SIDES)
def test_attacker_behind_the_ball_scores(side: Side) -> None:
    own = [KEEPER, (-0.40, -0.45, 0.0), (-0.20, -0.10, 0.0)]
    match, first = scene(side, (0.10, 0.0), own=own)
    goals = [r.goal for r in play(match, first, side, ScriptedTeam(), 160) if r.goal]
    assert goals[:1] == [side]


@pytest.mark.parametrize("side", SIDES)
def test_mirrored_scenes_play_the_same(side: Side) -> None:
    """The team acts on its own frame only: the same scene as blue and as yellow gives the
    same team-frame trajectory."""
    own = [KEEPER, (-0.40, -0.45, 0.0), (0.30, 0.10, math.pi)]
    paths = {}
    for s in SIDES:
        match, first = scene(s, (0.0, 0.20), own=own)
        paths[s] = np.array(
            [team_state(r, s).ball[:2] for r in play(match, first, s, ScriptedTeam(), 40)]
        )
    np.testing.assert_allclose(paths["blue"], paths["yellow"], atol=0.02)


def test_actions_are_valid_and_deterministic() -> None:
    runs = []
    for _ in range(2):
        match = Match(ArenaConfig(mode=Mode.MATCH, match_steps=300))
        result = match.reset(seed=3)
        team, rnd = ScriptedTeam(), RandomTeam()
        team.reset(3)
        rnd.reset(3)
        actions = []
        while not result.done:
            a = team.act(observe_team(result, "yellow", privileged=True))
            assert a.shape == (3, 2) and a.dtype == np.float32
            assert np.isfinite(a).all() and np.abs(a).max() <= 1.0
            actions.append(a)
            result = match.step(rnd.act(observe_team(result, "blue", privileged=False)), a)
        runs.append(np.array(actions))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_registry_builds_the_scripted_team() -> None:
    team = make_builtin("scripted")
    assert isinstance(team, ScriptedTeam) and team.privileged and team.name == "scripted"


def play_vs_random(seed: int, steps: int | None = None) -> tuple[int, int, int]:
    """(scripted goals, random goals, own goals by scripted); scripted is blue on even seeds."""
    side: Side = "blue" if seed % 2 == 0 else "yellow"
    match = Match(ArenaConfig(mode=Mode.MATCH, match_steps=steps))
    result = match.reset(seed=seed)
    team, rnd = ScriptedTeam(), RandomTeam()
    team.reset(seed)
    rnd.reset(seed)
    own_goals = 0
    while not result.done:
        ours = team.act(observe_team(result, side, privileged=True))
        theirs = rnd.act(observe_team(result, other_team(side), privileged=False))
        result = match.step(*((ours, theirs) if side == "blue" else (theirs, ours)))
        own_goals += sum(
            isinstance(e, Goal) and e.own_goal and e.team != side for e in result.events
        )
    score = result.score if side == "blue" else result.score[::-1]
    return score[0], score[1], own_goals


def test_no_own_goals_in_short_matches_against_random() -> None:
    results = [play_vs_random(seed, steps=800) for seed in range(6)]
    assert sum(own for _, _, own in results) == 0
    assert sum(ours for ours, _, _ in results) > sum(theirs for _, theirs, _ in results)


@pytest.mark.parametrize("side", SIDES)
def test_gets_unstuck_from_a_robot_in_its_way(side: Side) -> None:
    # the attacker heads for the ball straight through a still opponent it cannot push away
    own = [KEEPER, (-0.40, -0.45, 0.0), (-0.30, 0.0, 0.0)]
    opp = [(0.70, 0.0, math.pi / 2), (-0.215, 0.0, 0.0), (0.40, 0.55, math.pi)]
    match, first = scene(side, (0.25, 0.0), own=own, opp=opp)
    team = ScriptedTeam()
    escaped, best_x = False, -1.0
    for result in play(match, first, side, team, 80):  # 2 s
        if result.goal is not None:  # it got round and scored: the kickoff moves everyone
            break
        escaped |= bool(team.memory.escaping[0, 2])
        best_x = max(best_x, float(team_state(result, side).robots[2, 0]))
    assert escaped
    assert best_x > -0.10 or result.goal == side  # it got past the blocker


@pytest.mark.parametrize("side", SIDES)
def test_moves_out_of_a_corner(side: Side) -> None:
    own = [KEEPER, (-0.40, -0.45, 0.0), (-0.62, 0.62, 3 * math.pi / 4)]  # facing the corner
    match, first = scene(side, (0.0, -0.2), own=own)
    start = team_state(first, side).robots[2, :2].copy()
    *_, last = play(match, first, side, ScriptedTeam(), 80)
    assert np.hypot(*(team_state(last, side).robots[2, :2] - start)) > 0.15


def test_stuck_guard_backs_off_a_robot_that_does_not_move() -> None:
    guard = StuckGuard(window=20, escape_steps=12)
    robot = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    out = [guard.filter(robot, (0.8, 0.8)) for _ in range(20)]
    assert out[:19] == [(0.8, 0.8)] * 19
    assert sum(out[19]) < 0  # backs away from where it was pushing
    assert all(guard.filter(robot, (0.8, 0.8)) == out[19] for _ in range(12))
    assert guard.filter(robot, (0.8, 0.8)) == (0.8, 0.8)  # back to the plan
    moving = StuckGuard()
    assert all(
        moving.filter([0.01 * i, 0.0, 0.0, 0.0, 0.0, 0.0], (0.8, 0.8)) == (0.8, 0.8)
        for i in range(60)
    )


@pytest.mark.slow
def test_beats_random_by_more_than_three_goals() -> None:
    results = [play_vs_random(seed) for seed in range(10)]
    diffs = [ours - theirs for ours, theirs, _ in results]
    assert sum(d > 0 for d in diffs) >= 9
    assert np.mean(diffs) > 3.0
    assert sum(own for _, _, own in results) == 0


# --- the other team's kickoff, a ball against the side wall, and the `chase` yardstick --------


def kickoff_against(kicker_team: Team, seed: int, *, steps: int, **tuning):
    """A deterministic match (no opening variation) whose first kickoff is `kicker_team`'s,
    against ScriptedTeam: (scripted's side, scripted, every result)."""
    match = Match(ArenaConfig(mode=Mode.MATCH, match_steps=steps))
    result = match.reset(seed=seed)
    (kicker,) = [e.team for e in result.events if isinstance(e, Kickoff)]
    side = other_team(kicker)
    team = ScriptedTeam(**tuning)
    results = []
    for _ in range(steps):
        ours = team.act(observe_team(result, side, privileged=True))
        theirs = kicker_team.act(observe_team(result, kicker, privileged=True))
        result = match.step(*((ours, theirs) if side == "blue" else (theirs, ours)))
        results.append(result)
    return side, team, results


def first_goal(results: list[StepResult]) -> tuple[int, Side] | None:
    """(step, scoring team) of the first goal, or None."""
    return next(((r.state.step, r.goal) for r in results if r.goal is not None), None)


def test_chase_is_registered_and_drives_at_the_ball() -> None:
    team = make_builtin("chase")
    assert isinstance(team, ChaseTeam) and team.privileged and team.name == "chase"
    assert "chase" in BUILTINS and BUILTINS["chase"][1]
    # every robot closes on a ball resting in the middle of its half
    match, first = scene("blue", (0.20, 0.10))
    start = team_state(first, "blue")
    gaps = np.hypot(*(start.robots[:3, :2] - start.ball[:2]).T)
    *_, last = play(match, first, "blue", team, 20)
    state = team_state(last, "blue")
    assert (np.hypot(*(state.robots[:3, :2] - state.ball[:2]).T) < gaps - 0.1).all()


def test_chase_plays_a_match_without_faults() -> None:
    cfg = ArenaConfig(mode=Mode.MATCH, match_steps=300)
    report = play_match(make_builtin("chase"), make_builtin("scripted"), cfg=cfg, seed=1)
    assert report.ended == "full_time" and report.steps == 300
    assert report.faults == {"blue": 0, "yellow": 0}


@pytest.mark.parametrize(
    "seed", [0, 1]
)  # the first kickoff is blue's on one, yellow's on the other
def test_kickoff_wall_closes_the_centre_and_stops_a_straight_kickoff(seed: int) -> None:
    """A striker that drives straight on from its kickoff spot scores at step 51 when the
    defending field players keep their ordinary roles (next test); the wall stops it."""
    side, _, results = kickoff_against(ChaseTeam(), seed, steps=150)
    state = team_state(results[13], side)  # step 14: the ball is 0.06 m from the wall
    (x1, y1), (x2, y2) = state.robots[1, :2], state.robots[2, :2]
    assert state.ball[0] > max(x1, x2) + 0.08  # the ball has not reached the wall yet
    assert -0.30 < x1 < -0.18 and -0.30 < x2 < -0.18
    assert y1 > 0.0 > y2  # one each side of the ball's line...
    assert y1 - y2 - 2 * ROBOT_HALF_M < 2 * BALL_RADIUS_M  # ...too close for the ball to pass
    assert first_goal(results) is None


@pytest.mark.parametrize("seed", [0, 1])
def test_without_the_wall_the_straight_kickoff_scores(seed: int) -> None:
    # the wall stands for the whistle only
    side, _, results = kickoff_against(ChaseTeam(), seed, steps=150, wall_window_steps=0)
    assert first_goal(results) == (51, other_team(side))


def test_kickoff_wall_stands_only_for_the_other_teams_played_kickoff() -> None:
    # a kicker that does not go for the ball: the wall comes down after the first look
    _, team, results = kickoff_against(StillTeam(), 0, steps=kickoff.LOOK_STEPS + 2)
    assert not team.memory.wall_active[0]
    # the wall never goes up at the team's own kickoff
    match = Match(ArenaConfig(mode=Mode.MATCH, match_steps=20))
    result = match.reset(seed=0)
    (kicker,) = [e.team for e in result.events if isinstance(e, Kickoff)]
    team = ScriptedTeam()
    for _ in range(20):
        ours = team.act(observe_team(result, kicker, privileged=True))
        assert not team.memory.wall_active[0]
        result = match.step(*((ours, ZERO) if kicker == "blue" else (ZERO, ours)))


def test_kickoff_kicker_reads_the_placement() -> None:
    ball = np.zeros(4)
    own = [[-0.675, 0.0], [-0.30, 0.15], [-0.30, -0.15]]
    striker = [[0.675, 0.0], [0.10, 0.0], [0.35, 0.20]]

    def rows(points: list[list[float]]) -> np.ndarray:
        return np.pad(np.array(points), ((0, 0), (0, 4)))  # (6, 6), at rest, heading 0

    assert kickoff.kickoff_kicker(rows(own + striker), ball) == kickoff.THEM
    mirrored = [[-x, y] for x, y in striker] + [[-x, y] for x, y in own]
    assert kickoff.kickoff_kicker(rows(mirrored), ball) == kickoff.US
    moving, off_spot = np.array([0.0, 0.0, -0.5, 0.0]), np.array([0.2, 0.0, 0.0, 0.0])
    assert kickoff.kickoff_kicker(rows(own + striker), moving) == kickoff.NOBODY
    assert kickoff.kickoff_kicker(rows(own + striker), off_spot) == kickoff.NOBODY


@pytest.mark.parametrize("side", SIDES)
def test_pushes_a_ball_along_the_side_wall_out_of_its_own_corner(side: Side) -> None:
    """The spot behind a ball resting on the side wall is beyond the wall: the attacker used to
    stop short of it and wait there until the free-ball rule restarted play."""
    own = [KEEPER, (-0.40, 0.0, 0.0), (-0.64, 0.58, 0.0)]
    match, first = scene(side, (-0.54, HALF_WIDTH_M - BALL_RADIUS_M - 0.001), own=own)
    xs = [float(team_state(r, side).ball[0]) for r in play(match, first, side, ScriptedTeam(), 80)]
    assert max(xs) > -0.35  # 0.19 m up the wall in 2 s


@pytest.mark.parametrize("side", SIDES)
def test_without_the_wall_push_the_attacker_waits_beside_the_ball(side: Side) -> None:
    own = [KEEPER, (-0.40, 0.0, 0.0), (-0.64, 0.58, 0.0)]
    match, first = scene(side, (-0.54, HALF_WIDTH_M - BALL_RADIUS_M - 0.001), own=own)
    team = ScriptedTeam(wall_push_max_x_m=-10.0)  # never pushed along the wall
    xs = [float(team_state(r, side).ball[0]) for r in play(match, first, side, team, 80)]
    assert max(xs) < -0.50


@pytest.mark.slow
def test_beats_chase_in_colour_swapped_pairs_with_perturbed_kickoffs() -> None:
    """Ten colour-swapped pairs, seeds 0..9, under the `standard` opening variation."""
    cfg = ArenaConfig(mode=Mode.MATCH, variation=PROFILES["standard"])
    fixtures = [Fixture(blue, 1 - blue, seed) for seed in range(10) for blue in (0, 1)]
    reports = play_matches([ScriptedTeam(), ChaseTeam()], fixtures, cfg=cfg)
    diff = 0
    for fixture, report in zip(fixtures, reports, strict=True):
        blue, yellow = report.score
        diff += blue - yellow if fixture.blue == 0 else yellow - blue
    assert diff > 0
