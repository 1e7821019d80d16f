import math

import numpy as np
import pytest

from arena.config import ArenaConfig, Mode
from arena.opponent import OrnsteinUhlenbeck
from arena.state import WorldState


def test_mode_lengths_follow_the_spec() -> None:
    assert ArenaConfig(mode="rsoccer").steps_per_match == 1200
    assert ArenaConfig(mode="match").steps_per_match == 2000
    official = ArenaConfig(mode="official")
    assert official.steps_per_half == 12000  # 300 s / 0.025 s
    assert official.steps_per_match == 24000
    assert ArenaConfig(mode="match", match_steps=50).steps_per_match == 50


def test_rsoccer_speed_constants() -> None:
    cfg = ArenaConfig()
    assert cfg.max_wheel_radps == pytest.approx(46.077, abs=1e-3)
    assert cfg.max_speed_mps == pytest.approx(1.198, abs=1e-3)


def test_config_round_trips_through_a_dict() -> None:
    cfg = ArenaConfig(mode=Mode.OFFICIAL, match_steps=400)
    data = cfg.to_dict()
    assert data["mode"] == "official"
    assert ArenaConfig.from_dict(data) == cfg


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"mode": "basketball"}, "unknown mode 'basketball'"),
        ({"match_steps": 0}, "match_steps must be a positive integer"),
        ({"substeps": 0}, "dt_s and substeps must be positive"),
    ],
)
def test_bad_config_is_a_clear_error(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        ArenaConfig(**kwargs)


def test_unknown_config_keys_are_rejected() -> None:
    with pytest.raises(ValueError, match="unknown ArenaConfig fields: colour"):
        ArenaConfig.from_dict({"colour": "red"})


def test_in_frame_mirrors_yellow_and_lists_it_first() -> None:
    robots = np.arange(36, dtype=float).reshape(6, 6) / 40.0
    state = WorldState(
        step=3, sim_time_s=0.075, ball=np.array([0.1, 0.2, 0.3, 0.4]), robots=robots, score=(2, 1)
    )
    own = state.in_frame("yellow")
    np.testing.assert_allclose(own.ball, [-0.1, 0.2, -0.3, 0.4])
    first = own.robots[0]
    src = robots[3]
    np.testing.assert_allclose(first[[0, 1, 3, 4, 5]], [-src[0], src[1], -src[3], src[4], -src[5]])
    # theta -> pi - theta keeps sin and negates cos
    assert math.sin(first[2]) == pytest.approx(math.sin(src[2]))
    assert math.cos(first[2]) == pytest.approx(-math.cos(src[2]))
    assert own.score == (1, 2)
    np.testing.assert_array_equal(state.in_frame("blue").robots, robots)


def test_ou_noise_follows_rsoccer_parameters() -> None:
    noise = OrnsteinUhlenbeck(np.random.default_rng(0))
    samples = np.array([noise.sample() for _ in range(20000)])
    # stationary std of x' = x + 0.17 (0 - x) 0.025 + 0.5 sqrt(0.025) N: 0.079 / sqrt(1 - a^2)
    a = 1 - 0.17 * 0.025
    expected = 0.5 * math.sqrt(0.025) / math.sqrt(1 - a * a)
    assert samples[5000:].std() == pytest.approx(expected, rel=0.15)
    again = OrnsteinUhlenbeck(np.random.default_rng(0))
    np.testing.assert_array_equal(again.sample(), samples[0])


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("ball_mass_kg", 0.0, "ball_mass_kg must be positive"),
        ("robot_size_m", -0.075, "robot_size_m must be positive"),
        ("dt_s", float("nan"), "dt_s and substeps must be positive"),
        ("ball_decel_mps2", float("inf"), "ball_decel_mps2 must be a finite number"),
        ("robot_mass_kg", "heavy", "robot_mass_kg must be a finite number"),
        ("ball_wall_restitution", 1.5, r"ball_wall_restitution must be in \[0, 1\]"),
        ("substeps", 2.5, "substeps an integer"),
        ("match_steps", 10.5, "match_steps must be a positive integer"),
    ],
)
def test_bad_physical_values_are_clear_errors(field: str, value: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        ArenaConfig(**{field: value})


def test_switching_off_restitution_and_friction_is_allowed() -> None:
    cfg = ArenaConfig(ball_wall_restitution=0.0, robot_friction=0.0, ball_wall_friction=0.0)
    assert cfg.robot_friction == 0.0


def test_record_views_of_the_state() -> None:
    robots = np.arange(36, dtype=float).reshape(6, 6) / 40.0
    state = WorldState(
        step=1, sim_time_s=0.025, ball=np.array([0.3, -0.4, 0.0, 0.5]), robots=robots
    )
    ball = state.ball_state
    assert (ball.x, ball.y, ball.vy) == (0.3, -0.4, 0.5) and ball.speed_mps == 0.5
    robot = state.robot("yellow", 1)
    assert (robot.team, robot.robot_id) == ("yellow", 1)
    assert (robot.x, robot.omega_radps) == (robots[4, 0], robots[4, 5])
    np.testing.assert_array_equal(state.team_robots("yellow"), robots[3:])
    with pytest.raises(ValueError, match="robot_id must be 0..2"):
        state.robot("blue", 3)
    with pytest.raises(ValueError, match="unknown team 'red'"):
        state.robot("red", 0)  # type: ignore[arg-type]
