"""PettingZoo and Gymnasium envs over a match: contracts, seeding, opponents, rewards."""

from __future__ import annotations

import dataclasses

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test, parallel_seed_test

from arena.config import ArenaConfig
from arena.env import (
    AGENTS,
    TEAM_ENV_ID,
    OUOpponent,
    VsssParallelEnv,
    VsssTeamEnv,
    parallel_env,
)
from arena.rewards import DEFAULT_TERMS, GOAL_REWARD, compute_rewards
from arena.state import Side, WorldState

SHORT = ArenaConfig(mode="rsoccer", match_steps=60)
BLUE = ["blue_0", "blue_1", "blue_2"]


def shoot(env: VsssParallelEnv) -> None:
    """Roll the ball at 1.5 m/s toward yellow's goal (+x), robots out of the way."""
    robots = np.array(
        [[-0.5, 0.4, 0.0], [-0.2, 0.5, 0.0], [-0.5, -0.4, 0.0]]
        + [[0.2, -0.5, 0.0], [0.3, 0.5, 0.0], [-0.1, -0.5, 0.0]]
    )
    env.match._physics.place(np.array([0.5, 0.0]), robots, np.array([1.5, 0.0]))  # noqa: SLF001


def zero_actions(env: VsssParallelEnv) -> dict[str, np.ndarray]:
    return {a: np.zeros(2, np.float32) for a in env.agents}


@dataclasses.dataclass(frozen=True)
class BallX:
    """A custom term: weight times the ball's world x, for every robot."""

    weight: float = 2.0
    name: str = "ball_x"

    def __call__(
        self, prev: WorldState | None, state: WorldState, team: Side, wheel_mps: np.ndarray
    ) -> np.ndarray:
        return np.full(3, self.weight * float(state.ball[0]))


class RecordingOpponent:
    """Drives forward at 0.5 and records every call."""

    def __init__(self) -> None:
        self.calls: list[tuple[Side, tuple[int, ...]]] = []
        self.seeds: list[int] = []

    def reset(self, seed: int) -> None:
        self.seeds.append(seed)

    def __call__(self, team: Side, obs: np.ndarray, state: WorldState) -> np.ndarray:
        assert obs.shape == (3, 40) and obs.dtype == np.float32
        assert isinstance(state, WorldState)
        self.calls.append((team, obs.shape))
        return np.full((3, 2), 0.5)


# --- PettingZoo contract ------------------------------------------------------------------
# with a subset controlled, the other possible agents never appear: PettingZoo warns of that
@pytest.mark.filterwarnings("ignore:No agents present but not all possible_agents")
@pytest.mark.parametrize("controlled", [None, BLUE], ids=["all", "blue"])
def test_parallel_api(controlled: list[str] | None) -> None:
    env = VsssParallelEnv(cfg=SHORT, controlled=controlled)
    parallel_api_test(env, num_cycles=1000)
    assert env.possible_agents == list(AGENTS)


def test_parallel_seed() -> None:
    parallel_seed_test(lambda: VsssParallelEnv(cfg=SHORT, controlled=BLUE), num_cycles=50)


def test_parallel_spaces_and_agents() -> None:
    env = parallel_env(cfg=SHORT, controlled=["yellow_2", "blue_1"])
    assert env.metadata["name"] == "vsss_3v3_v0"
    assert env.agents == []
    obs, infos = env.reset(seed=3)
    assert env.agents == ["blue_1", "yellow_2"]  # possible_agents order
    assert set(obs) == set(infos) == {"blue_1", "yellow_2"}
    for a in AGENTS:
        assert env.observation_space(a) is env.observation_space(a)
        assert env.action_space(a) is env.action_space(a)
        assert env.observation_space(a) == gymnasium.spaces.Box(-1.2, 1.2, (40,), np.float32)
        assert env.action_space(a) == gymnasium.spaces.Box(-1, 1, (2,), np.float32)
    assert obs["blue_1"] in env.observation_space("blue_1")
    state = env.state()
    assert state.shape == (40,) and state.dtype == np.float32
    assert np.array_equal(state[:4], env.match.state.ball.astype(np.float32))


def test_episode_ends_with_truncation() -> None:
    env = VsssParallelEnv(cfg=ArenaConfig(mode="match", match_steps=5))
    env.reset(seed=0)
    for step in range(1, 6):
        _, _, term, trunc, _ = env.step(zero_actions(env))
        assert not any(term.values())
        assert all(trunc.values()) == (step == 5)
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


def test_rsoccer_goal_terminates() -> None:
    env = VsssParallelEnv(cfg=ArenaConfig(mode="rsoccer"), reward_terms_info=True)
    env.reset(seed=0)
    shoot(env)
    for _ in range(40):
        _, rewards, term, trunc, infos = env.step(zero_actions(env))
        if any(term.values()):
            break
    assert all(term.values()) and not any(trunc.values())
    assert env.agents == []
    assert rewards["blue_0"] == GOAL_REWARD and rewards["yellow_0"] == -GOAL_REWARD
    assert infos["blue_0"]["score"] == (1, 0)
    assert infos["blue_0"]["reward_goal"] == GOAL_REWARD
    assert infos["blue_0"]["reward_ball_grad"] == 0.0
    assert any(e.kind == "goal" for e in infos["yellow_1"]["events"])


# --- rewards and infos ----------------------------------------------------------------------
def test_infos_hold_reward_terms_and_custom_term() -> None:
    terms = (*DEFAULT_TERMS, BallX())
    env = VsssParallelEnv(cfg=SHORT, reward_terms=terms, reward_terms_info=True)
    env.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(3):
        actions = {a: rng.uniform(-1, 1, 2) for a in env.agents}
        _, rewards, _, _, infos = env.step(actions)
    ball_x = float(env.match.state.ball[0])
    for a in AGENTS:
        info = infos[a]
        keys = {"reward_goal", "reward_ball_grad", "reward_move", "reward_energy", "reward_ball_x"}
        assert keys <= info.keys()
        assert info["reward_ball_x"] == pytest.approx(2.0 * ball_x)
        assert sum(info[k] for k in keys) == pytest.approx(rewards[a])
        assert all(isinstance(info[k], float) for k in keys)
        assert info["score"] == (0, 0)
        assert isinstance(info["events"], tuple)


def test_infos_are_cheap_by_default_and_rewards_the_same() -> None:
    """Without `reward_terms_info` the infos hold only the score and the events; the rewards
    (and everything else) are those of an env that reports the terms, bit for bit."""
    plain = VsssParallelEnv(cfg=SHORT)
    full = VsssParallelEnv(cfg=SHORT, reward_terms_info=True)
    (obs_p, infos_p), (obs_f, infos_f) = plain.reset(seed=4), full.reset(seed=4)
    assert all(set(info) == {"score", "events"} for info in infos_p.values())
    rng = np.random.default_rng(1)
    steps = 0
    while plain.agents:
        actions = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in plain.agents}
        obs_p, rew_p, term_p, trunc_p, infos_p = plain.step(actions)
        obs_f, rew_f, term_f, trunc_f, infos_f = full.step(actions)
        steps += 1
        assert all(np.array_equal(obs_p[a], obs_f[a]) for a in obs_f)
        assert rew_p == rew_f and term_p == term_f and trunc_p == trunc_f
        for a, info in infos_p.items():
            assert set(info) == {"score", "events"}
            assert info["score"] == infos_f[a]["score"] and info["events"] == infos_f[a]["events"]
            assert {k: v for k, v in infos_f[a].items() if not k.startswith("reward_")} == info
            assert infos_f[a] is not info
    assert steps > 10
    infos_p["blue_0"]["mine"] = 1  # each agent's info is its own dict
    assert "mine" not in infos_p["blue_1"]


def test_env_rewards_are_compute_rewards() -> None:
    """The env's float path (`RewardFunction`) gives `compute_rewards`' numbers bit for bit,
    through goals and restarts (match mode) and with a custom term."""
    terms = (*DEFAULT_TERMS, BallX())
    env = VsssParallelEnv(cfg=ArenaConfig(mode="match", match_steps=600), reward_terms=terms,
                          reward_terms_info=True)  # fmt: skip
    env.reset(seed=3)
    rng = np.random.default_rng(3)
    prev, restarts = None, 0  # the first step after a reset has no previous state
    while env.agents:
        actions = {a: rng.uniform(-1, 1, 2) for a in env.agents}
        _, rewards, _, _, infos = env.step(actions)
        result = env._runner.result  # noqa: SLF001
        kinds = {e.kind for e in result.events}
        if kinds & {"kickoff", "free_ball"}:  # a restart re-placed the bodies: no prev
            prev, restarts = None, restarts + 1
        for t, team in enumerate(("blue", "yellow")):
            wheels = result.wheel_mps[3 * t : 3 * t + 3]
            reward, info = compute_rewards(prev, result.state, team, wheels, terms=terms,
                                           goal=result.goal)  # fmt: skip
            for k in range(3):
                agent = f"{team}_{k}"
                assert rewards[agent] == reward[k]
                assert {key: infos[agent][key] for key in info} == {
                    key: value[k] for key, value in info.items()
                }
        prev = result.state
    assert restarts >= 1


def test_first_step_has_no_ball_gradient() -> None:
    env = VsssParallelEnv(cfg=SHORT, reward_terms_info=True)
    env.reset(seed=2)
    _, _, _, _, infos = env.step({a: np.ones(2) for a in env.agents})
    assert all(infos[a]["reward_ball_grad"] == 0.0 for a in AGENTS)


def test_restart_step_has_no_ball_gradient() -> None:
    # a still ball at the kickoff mark is a free ball after 5 s: the ball jumps to a free-ball
    # mark, which must not count as ball progress
    env = VsssParallelEnv(cfg=ArenaConfig(mode="match", match_steps=400), reward_terms_info=True)
    env.reset(seed=0)
    for _ in range(300):
        _, _, _, _, infos = env.step(zero_actions(env))
        if any(e.kind == "free_ball" for e in infos["blue_0"]["events"]):
            break
    else:
        pytest.fail("no free ball")
    assert abs(float(env.match.state.ball[0])) > 0.3  # the ball did move to a mark
    assert all(infos[a]["reward_ball_grad"] == 0.0 for a in AGENTS)


def test_match_mode_keeps_playing_after_goal() -> None:
    env = VsssParallelEnv(cfg=ArenaConfig(mode="match", match_steps=400), reward_terms_info=True)
    env.reset(seed=0)
    shoot(env)
    for _ in range(40):
        _, rewards, term, trunc, infos = env.step(zero_actions(env))
        assert not any(term.values()) and not any(trunc.values())
        if infos["blue_0"]["reward_goal"] != 0.0:
            break
    assert rewards["blue_0"] == GOAL_REWARD and rewards["yellow_2"] == -GOAL_REWARD
    assert infos["yellow_0"]["score"] == (1, 0)
    assert env.agents == list(AGENTS)
    for _ in range(5):  # play resumes from the kickoff
        _, rewards, term, trunc, infos = env.step(zero_actions(env))
        assert not any(term.values()) and not any(trunc.values())
        assert infos["blue_0"]["reward_goal"] == 0.0


# --- opponents and seeding ------------------------------------------------------------------
def test_default_opponent_deterministic_for_a_seed() -> None:
    def rollout(seed: int) -> np.ndarray:
        env = VsssParallelEnv(cfg=SHORT, controlled=["blue_0"])
        env.reset(seed=seed)
        out = []
        for _ in range(20):
            obs, *_ = env.step({"blue_0": np.zeros(2)})
            out.append(obs["blue_0"])
        return np.array(out)

    assert np.array_equal(rollout(5), rollout(5))
    assert not np.array_equal(rollout(5), rollout(6))


def test_unseeded_reset_continues_stream() -> None:
    env = VsssParallelEnv(cfg=SHORT)
    first = env.reset(seed=9)[0]["blue_0"]
    second = env.reset()[0]["blue_0"]
    assert not np.array_equal(first, second)
    env2 = VsssParallelEnv(cfg=SHORT)
    env2.reset(seed=9)
    assert np.array_equal(env2.reset()[0]["blue_0"], second)


def test_ou_opponent_teams_independent() -> None:
    a, b = OUOpponent(4), OUOpponent(4)
    state = None
    obs = np.zeros((3, 40), np.float32)
    a_yellow = [a("yellow", obs, state) for _ in range(3)]
    b("blue", obs, state)
    b_yellow = [b("yellow", obs, state) for _ in range(3)]
    assert np.array_equal(np.array(a_yellow), np.array(b_yellow))


def test_custom_opponent_drives_exactly_uncontrolled_robots() -> None:
    opp = RecordingOpponent()
    env = VsssParallelEnv(cfg=SHORT, controlled=[*BLUE, "yellow_1"], opponent=opp)
    env.reset(seed=0)
    assert len(opp.seeds) == 1
    env.step({a: np.full(2, -0.25) for a in env.agents})
    assert opp.calls == [("yellow", (3, 40))]  # blue is fully controlled: never asked
    top = SHORT.max_speed_mps
    # the last step's applied wheels (world order; yellow is mirrored, 0.5 is symmetric)
    applied = env._runner.result.wheel_mps  # noqa: SLF001
    np.testing.assert_allclose(applied[:3], -0.25 * top)
    np.testing.assert_allclose(applied[[3, 5]], 0.5 * top)
    np.testing.assert_allclose(applied[4], -0.25 * top)


def test_fully_controlled_never_calls_opponent() -> None:
    opp = RecordingOpponent()
    env = VsssParallelEnv(cfg=SHORT, opponent=opp)
    env.reset(seed=0)
    env.step(zero_actions(env))
    assert opp.calls == []


# --- bad inputs -----------------------------------------------------------------------------
def test_bad_actions_name_the_agent() -> None:
    env = VsssParallelEnv(cfg=SHORT, controlled=BLUE)
    env.reset(seed=0)
    good = {a: np.zeros(2) for a in BLUE}
    with pytest.raises(ValueError, match="blue_1"):
        env.step({"blue_0": np.zeros(2), "blue_2": np.zeros(2)})
    with pytest.raises(ValueError, match="yellow_0"):
        env.step({**good, "yellow_0": np.zeros(2)})
    with pytest.raises(ValueError, match="red_9"):
        env.step({**good, "red_9": np.zeros(2)})
    with pytest.raises(ValueError, match="blue_2"):
        env.step({**good, "blue_2": np.zeros(3)})
    with pytest.raises(ValueError, match="blue_0"):
        env.step({**good, "blue_0": 0.5})
    with pytest.raises(ValueError, match="blue_0"):
        env.step({**good, "blue_0": ["a", "b"]})
    env.step(good)  # still usable


def test_bad_constructor_arguments() -> None:
    with pytest.raises(ValueError, match="red_0"):
        VsssParallelEnv(controlled=["blue_0", "red_0"])
    with pytest.raises(ValueError, match="at least one"):
        VsssParallelEnv(controlled=[])
    with pytest.raises(ValueError, match="team"):
        VsssTeamEnv(team="red")  # type: ignore[arg-type]


def test_bad_opponent_output() -> None:
    env = VsssParallelEnv(cfg=SHORT, controlled=BLUE, opponent=lambda team, obs, s: np.zeros(3))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="opponent"):
        env.step({a: np.zeros(2) for a in BLUE})


# --- Gymnasium team env ---------------------------------------------------------------------
def test_team_env_check_env() -> None:
    check_env(VsssTeamEnv(cfg=SHORT), skip_render_check=True)


def test_team_env_make_and_check() -> None:
    env = gymnasium.make(TEAM_ENV_ID, cfg=SHORT, reward_terms_info=True)
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert obs.shape == (3, 40) and obs.dtype == np.float32
    assert obs in env.observation_space
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert isinstance(reward, float)
    assert reward == pytest.approx(float(np.mean(info["rewards"])))
    assert info["rewards"].shape == (3,)
    np.testing.assert_allclose(
        sum(info[k] for k in ("reward_goal", "reward_ball_grad", "reward_move", "reward_energy")),
        info["rewards"],
    )
    env.close()


def test_team_env_info_terms_on_request() -> None:
    plain = VsssTeamEnv(cfg=SHORT)
    full = VsssTeamEnv(cfg=SHORT, reward_terms_info=True)
    plain.reset(seed=2), full.reset(seed=2)
    action = np.full((3, 2), 0.5, np.float32)
    _, reward, _, _, info = plain.step(action)
    _, reward_full, _, _, info_full = full.step(action)
    assert set(info) == {"rewards", "score", "events"}
    assert reward == reward_full
    np.testing.assert_array_equal(info["rewards"], info_full["rewards"])
    assert {"reward_goal", "reward_ball_grad", "reward_move", "reward_energy"} <= set(info_full)


def test_team_env_truncates_and_seeds() -> None:
    opp = RecordingOpponent()
    env = VsssTeamEnv(cfg=ArenaConfig(mode="match", match_steps=4), team="yellow", opponent=opp)
    obs_a, _ = env.reset(seed=11)
    obs_b, _ = VsssTeamEnv(cfg=ArenaConfig(mode="match", match_steps=4)).reset(seed=11)
    assert not np.array_equal(obs_a, obs_b)  # yellow's view, not blue's
    for step in range(1, 5):
        _, _, terminated, truncated, _ = env.step(np.zeros((3, 2), np.float32))
        assert terminated is False and truncated is (step == 4)
    assert opp.calls == [("blue", (3, 40))] * 4
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((3, 3)))
