"""P-HRL's coach: Table I on constructed states, Eq. 1 on hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest

from agents.phrl.coach import (
    COND_DIM,
    DEFENSE,
    OFFENSE,
    Coach,
    SubtaskMachine,
    SubtaskReward,
    possession,
    subtask_reward,
    targets,
)
from arena.config import ArenaConfig
from arena.match import Match
from arena.observe import POS_NORM_M
from arena.zones import N_ZONES, zone_centroid


def _obs(ball: tuple[float, float], robots: list[tuple[float, float]]) -> np.ndarray:
    """A (3, 40) team observation with only the ball and own positions set (metres)."""
    obs = np.zeros((3, 40), dtype=np.float32)
    obs[:, 0:2] = np.array(ball) / POS_NORM_M
    for k, pos in enumerate(robots):
        obs[k, 4:6] = np.array(pos) / POS_NORM_M
    return obs


def test_possession_is_the_distance_to_the_ball_below_epsilon():
    obs = _obs((0.2, 0.1), [(0.2, 0.19), (0.31, 0.1), (-0.5, 0.0)])
    assert possession(obs).tolist() == [True, False, False]  # 0.09 m, 0.11 m, far
    assert possession(obs, epsilon_m=0.12).tolist() == [True, True, False]


def test_table_one_transitions():
    m = SubtaskMachine(t_p=3)
    yes, no = np.array([True, False, False]), np.zeros(3, dtype=bool)
    seen = [m.step(p) for p in (no, no, yes, yes, yes, yes, no, yes)]
    assert seen == [
        (DEFENSE, True),  # I(g^D): nobody has the ball
        (DEFENSE, False),
        (OFFENSE, True),  # beta(g^D) and I(g^A): a robot has it
        (OFFENSE, False),
        (OFFENSE, False),
        (OFFENSE, True),  # beta(g^A)(2): after T_p = 3 steps, restarted while still ours
        (DEFENSE, True),  # beta(g^A)(1): nobody has it
        (OFFENSE, True),
    ]
    m.reset()
    assert m.step(yes) == (OFFENSE, True)


def test_eq1_rewards_moving_toward_the_target():
    pos = np.zeros((3, 2))
    target = np.array([[1.0, 0.0], [3.0, 4.0], [0.0, 0.0]])
    toward = np.array([[1.0, 0.0], [0.6, 0.8], [1.0, 1.0]])
    # along the unit vector to the target: 1, 1; a robot on its target gets 0
    np.testing.assert_allclose(subtask_reward(pos, toward, target), [1.0, 1.0, 0.0])
    away = np.array([[-0.5, 0.0], [1.0, 0.0], [0.0, 0.0]])
    np.testing.assert_allclose(subtask_reward(pos, away, target), [-0.5, 0.6, 0.0])
    sideways = np.array([[0.0, 2.0], [-0.8, 0.6], [0.0, 0.0]])
    np.testing.assert_allclose(subtask_reward(pos, sideways, target), [0.0, 0.0, 0.0], atol=1e-12)


def test_eq1_targets_the_ball_or_the_predicted_zone():
    ball, zone = np.array([0.1, 0.2]), np.array([0.5, -0.3])
    have = np.array([False, True, False])
    off = targets(OFFENSE, have, ball, zone)
    np.testing.assert_allclose(off, [zone, ball, zone])
    np.testing.assert_allclose(targets(DEFENSE, have, ball, None), [ball, ball, ball])
    with pytest.raises(ValueError, match="centroid"):
        targets(OFFENSE, have, ball, None)


class _Counting:
    """A predictor that always names one zone and counts its calls."""

    def __init__(self, zone: int) -> None:
        self.zone, self.calls = zone, 0

    def __call__(self, obs_row: np.ndarray) -> np.ndarray:
        self.calls += 1
        out = np.zeros(N_ZONES)
        out[self.zone] = 1.0
        return out


def test_the_coach_predicts_when_an_offence_starts_and_holds_the_target():
    cfg = ArenaConfig()
    pred = _Counting(zone=20)
    coach = Coach(pred, t_p=2, cfg=cfg)
    far = _obs((0.0, 0.0), [(-0.5, 0.0), (0.4, 0.4), (0.4, -0.4)])
    near = _obs((0.0, 0.0), [(0.05, 0.0), (0.4, 0.4), (0.4, -0.4)])
    first = coach.step(far)
    assert first.subtask == DEFENSE and pred.calls == 0 and first.zone is None
    np.testing.assert_allclose(first.targets, np.zeros((3, 2)))
    states = [coach.step(near) for _ in range(3)]
    assert [s.subtask for s in states] == [OFFENSE] * 3
    assert [s.started for s in states] == [True, False, True]
    assert pred.calls == 2  # once per offensive subtask, not per step
    s = states[0]
    assert s.zone == 20 and s.possessed.tolist() == [True, False, False]
    centroid = zone_centroid(20, cfg)
    np.testing.assert_allclose(s.targets, [[0.0, 0.0], centroid, centroid])
    assert s.cond.shape == (3, COND_DIM)
    np.testing.assert_allclose(s.cond[:, :3], [[1, 0, 1], [1, 0, 0], [1, 0, 0]])
    np.testing.assert_allclose(s.cond[1, 3:], (centroid - [0.4, 0.4]) / POS_NORM_M, rtol=1e-6)
    assert s.subtasks == ["offense"] * 3


def test_a_bad_predictor_is_a_clear_error():
    coach = Coach(lambda row: np.ones(3))
    with pytest.raises(ValueError, match="36 finite probabilities"):
        coach.step(_obs((0.0, 0.0), [(0.0, 0.0), (0.5, 0.5), (-0.5, 0.5)]))


def test_the_reward_term_is_the_same_for_either_colour():
    """Targets are in the team's frame; the term maps them to the world for yellow."""
    match = Match(ArenaConfig())
    match.reset(seed=3)
    drive = np.array([[1.0, 0.6], [0.8, 1.0], [1.0, 1.0]])
    for _ in range(10):  # moving robots, so that the velocities are not zero
        state = match.step(drive, drive).state
    target = np.array([[0.3, 0.2], [-0.1, 0.0], [0.5, -0.4]])
    zeros = np.zeros((3, 2))
    for team in ("blue", "yellow"):
        term = SubtaskReward(team=team, targets=target)
        own = state.in_frame(team).robots[:3]  # the team's robots in its own frame
        expected = subtask_reward(own[:, 0:2], own[:, 3:5], target)
        assert np.abs(expected).min() > 1e-3
        np.testing.assert_allclose(term(None, state, team, zeros), expected, rtol=1e-12)
        other = "yellow" if team == "blue" else "blue"
        assert np.all(term(None, state, other, zeros) == 0)  # only its own team
