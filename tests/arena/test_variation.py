"""Seeded variation: perturbed (re)starts that keep the rules, wheel and vision noise, all
drawn from the match seed so that a match re-simulates exactly."""

from __future__ import annotations

import math

import numpy as np
import pytest

from arena import rules
from arena.config import ArenaConfig, Mode
from arena.match import Match
from arena.variation import (
    PROFILES,
    ROBOT_GAP_M,
    TRUNCATE_SIGMAS,
    Restart,
    Variation,
    perturb,
    profile,
    profile_name,
)

STANDARD = PROFILES["standard"]
NOISY = PROFILES["noisy"]


def kickoff_start(variation: Variation, seed: int) -> tuple[np.ndarray, np.ndarray, str]:
    """(ball xy, robots (6, 3), kicking team) of a match's first kickoff."""
    result = Match(ArenaConfig(mode=Mode.MATCH, variation=variation)).reset(seed=seed)
    (kickoff,) = [e for e in result.events if e.kind == "kickoff"]
    return result.state.ball[:2].copy(), result.state.robots[:, :3].copy(), kickoff.team


def test_deterministic_starts_from_the_nominal_kickoff():
    for seed in range(4):
        ball, robots, kicking = kickoff_start(PROFILES["deterministic"], seed)
        nominal = rules.kickoff_placement(kicking, ArenaConfig())
        np.testing.assert_array_equal(ball, nominal.ball_xy)
        np.testing.assert_allclose(robots, nominal.robots, atol=1e-12)


def test_standard_perturbs_every_kickoff_within_its_truncated_scales():
    starts = {kickoff_start(STANDARD, seed)[1].tobytes() for seed in range(20)}
    assert len(starts) == 20  # a different opening each seed
    for seed in range(50):
        ball, robots, kicking = kickoff_start(STANDARD, seed)
        nominal = rules.kickoff_placement(kicking, ArenaConfig())
        assert np.abs(ball - nominal.ball_xy).max() <= TRUNCATE_SIGMAS * STANDARD.ball_xy_m
        moved = np.abs(robots[:, :2] - nominal.robots[:, :2]).max()
        assert 0 < moved <= TRUNCATE_SIGMAS * STANDARD.robot_xy_m + 1e-12
        turn = robots[:, 2] - nominal.robots[:, 2]
        turned = np.abs(np.remainder(turn + math.pi, 2 * math.pi) - math.pi).max()
        assert 0 < turned <= TRUNCATE_SIGMAS * STANDARD.robot_heading_rad + 1e-12


@pytest.mark.parametrize("seed", range(200))
def test_a_perturbed_kickoff_keeps_the_rules(seed):
    cfg = ArenaConfig()
    ball, robots, kicking = kickoff_start(STANDARD, seed)
    for row, (x, y, _) in enumerate(robots):
        blue = row < 3
        assert (x < -0.0375) if blue else (x > 0.0375), (row, x)  # the whole body in its half
        assert abs(y) < cfg.half_width_m - 0.05
        if ("blue" if blue else "yellow") != kicking:  # outside the centre circle
            assert math.hypot(x, y) >= cfg.centre_radius_m + 0.053
        assert math.dist((x, y), ball) >= 0.065
    gaps = [math.dist(a[:2], b[:2]) for i, a in enumerate(robots) for b in robots[i + 1 :]]
    assert min(gaps) >= ROBOT_GAP_M


def test_a_robot_whose_nominal_spot_breaks_a_check_keeps_it():
    cfg = ArenaConfig()
    nominal = rules.kickoff_placement("blue", cfg)
    robots = np.array(nominal.robots)
    robots[4, :2] = (0.0, 0.05)  # a yellow robot placed inside the centre circle
    restart = Restart.of(cfg, attack_sign=1.0, kicking="blue")
    _, out = perturb(nominal.ball_xy, robots, STANDARD, np.random.default_rng(0), restart)
    np.testing.assert_array_equal(out[4, :2], robots[4, :2])
    assert out[4, 2] != robots[4, 2]  # it still turns


def test_free_balls_and_restarts_are_perturbed_too():
    cfg = ArenaConfig(mode=Mode.MATCH, variation=STANDARD)
    match = Match(cfg)
    match.reset(seed=1)
    still = np.zeros((3, 2))
    free_balls = []
    for _ in range(round(cfg.free_ball_time_s / cfg.dt_s) + 2):
        result = match.step(still, still)
        free_balls += [e for e in result.events if e.kind == "free_ball"]
        if free_balls:
            break
    assert free_balls, "nobody moved: the ball stood still for 5 s"
    mark = (cfg.free_ball_mark_x_m, cfg.free_ball_mark_y_m)
    ball = np.abs(result.state.ball[:2])
    assert 0 < np.abs(ball - mark).max() <= TRUNCATE_SIGMAS * STANDARD.ball_xy_m


def run(cfg: ArenaConfig, seed: int, steps: int) -> list:
    """Every step's state and observations under fixed random actions."""
    match = Match(cfg)
    result = match.reset(seed=seed)
    rng = np.random.default_rng(99)
    out = []
    for _ in range(steps):
        result = match.step(rng.uniform(-1, 1, (3, 2)), rng.uniform(-1, 1, (3, 2)))
        out.append(result)
    return out


@pytest.mark.parametrize("name", list(PROFILES))
def test_every_profile_replays_exactly_from_its_seed(name):
    cfg = ArenaConfig(match_steps=300, variation=PROFILES[name])
    first, second = run(cfg, 5, 300), run(cfg, 5, 300)
    for a, b in zip(first, second, strict=True):
        np.testing.assert_array_equal(a.state.robots, b.state.robots)
        np.testing.assert_array_equal(a.obs_blue, b.obs_blue)
        np.testing.assert_array_equal(a.wheel_mps, b.wheel_mps)


def test_wheel_noise_changes_the_applied_command_within_the_wheels_range():
    quiet = run(ArenaConfig(match_steps=50, variation=STANDARD), 3, 50)
    noisy = run(ArenaConfig(match_steps=50, variation=NOISY), 3, 50)
    diff = np.stack([n.wheel_mps - q.wheel_mps for n, q in zip(noisy, quiet, strict=True)])
    assert abs(float(diff[0].std()) - NOISY.wheel_noise_mps) < NOISY.wheel_noise_mps  # same step
    cfg = ArenaConfig()
    assert np.abs(np.stack([n.wheel_mps for n in noisy])).max() <= cfg.max_speed_mps + 1e-12


def test_vision_noise_blurs_what_each_team_sees_and_not_the_world():
    (result,) = run(ArenaConfig(match_steps=1, variation=NOISY), 4, 1)
    blue, yellow = result.view("blue"), result.view("yellow")
    for view in (blue, yellow):
        error = view.robots[:, :2] - result.state.robots[:, :2]
        assert 0 < np.abs(error).max() < 6 * NOISY.vision_xy_m
        np.testing.assert_array_equal(view.robots[:, 3:], result.state.robots[:, 3:])
    assert not np.array_equal(blue.robots, yellow.robots)  # a camera each
    (plain,) = run(ArenaConfig(match_steps=1, variation=STANDARD), 4, 1)
    assert plain.view("blue") is plain.state
    assert not np.array_equal(result.obs_blue, plain.obs_blue)


def test_rsoccer_mode_keeps_its_own_random_placement():
    for seed in range(3):
        plain = Match(ArenaConfig(mode=Mode.RSOCCER)).reset(seed=seed)
        varied = Match(ArenaConfig(mode=Mode.RSOCCER, variation=STANDARD)).reset(seed=seed)
        np.testing.assert_array_equal(plain.state.robots, varied.state.robots)


def test_the_variation_is_stored_with_the_arena_config_and_old_configs_read_as_none():
    cfg = ArenaConfig(variation=NOISY)
    assert ArenaConfig.from_dict(cfg.to_dict()) == cfg
    old = ArenaConfig().to_dict()
    del old["variation"]
    assert ArenaConfig.from_dict(old).variation == PROFILES["deterministic"]
    with pytest.raises(ValueError, match="unknown variation fields: spin"):
        ArenaConfig.from_dict({**cfg.to_dict(), "variation": {"spin": 1.0}})
    with pytest.raises(ValueError, match="robot_xy_m must be finite and >= 0"):
        Variation(robot_xy_m=-0.01)


def test_profiles_by_name():
    assert profile("noisy") is NOISY and profile_name(STANDARD) == "standard"
    assert profile_name(Variation(robot_xy_m=0.5)) is None
    with pytest.raises(ValueError, match="unknown variation profile 'wild'"):
        profile("wild")
