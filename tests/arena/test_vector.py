"""The vector env against the single env run by Gymnasium's own SyncVectorEnv, step for step;
its spaces, seeding and next-step autoreset."""

from __future__ import annotations

import collections
from typing import Any

import gymnasium
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from arena import env as single
from arena.config import ArenaConfig
from arena.observe import NORM_BOUND, OBS_SIZE
from arena.state import Side, WorldState
from arena.variation import PROFILES
from arena.vector import AGENTS, VsssVectorEnv

N = 3
# short clocks so that 300 steps hold several episode ends, and free balls after 1 s
SHORT = {"match_steps": 120, "free_ball_time_s": 1.0}
# (mode, variation, seed): seeds under which the 300 steps hold what `covered` asserts
CASES = [
    ("rsoccer", "deterministic", 16),  # a goal ends an episode (terminated)
    ("match", "deterministic", 4),  # goals with kickoffs, free balls
    ("official", "deterministic", 5),  # half time swaps the sides, goals after it
    ("match", "noisy", 6),  # wheel and vision noise
]


class SixAgents(gymnasium.Env):
    """`VsssParallelEnv` with all six agents as one Gymnasium env ((6, 40) observations,
    (6, 2) actions), so that `SyncVectorEnv` can run it; the per-agent rewards, reward terms,
    score and events go into info."""

    def __init__(self, cfg: ArenaConfig, reward_terms: Any = None) -> None:
        self.env = single.VsssParallelEnv(
            cfg=cfg, reward_terms=reward_terms, reward_terms_info=True
        )
        self.observation_space = spaces.Box(-NORM_BOUND, NORM_BOUND, (6, OBS_SIZE), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (6, 2), np.float32)

    def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[np.ndarray, dict]:
        obs, infos = self.env.reset(seed=seed)
        info = infos[AGENTS[0]]
        return np.stack([obs[a] for a in AGENTS]), {"score": np.array(info["score"]),
                                                    "events": info["events"]}  # fmt: skip

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        obs, rewards, terms, truncs, infos = self.env.step(
            {a: action[j] for j, a in enumerate(AGENTS)}
        )
        assert len(set(terms.values())) == 1 and len(set(truncs.values())) == 1
        first = infos[AGENTS[0]]
        info = {
            k: np.array([infos[a][k] for a in AGENTS]) for k in first if k.startswith("reward_")
        }
        info.update(rewards=np.array([rewards[a] for a in AGENTS]), score=np.array(first["score"]),
                    events=first["events"])  # fmt: skip
        return np.stack([obs[a] for a in AGENTS]), 0.0, terms[AGENTS[0]], truncs[AGENTS[0]], info


def held_actions(seed: int, steps: int) -> np.ndarray:
    """Random (steps, N, 6, 2) float32 actions, each held for 10 steps (the robots get going,
    so goals happen)."""
    rng = np.random.default_rng(seed)
    return np.repeat(rng.uniform(-1, 1, (steps // 10, N, 6, 2)), 10, axis=0).astype(np.float32)


def rollout(env: gymnasium.vector.VectorEnv, seed: int, actions: np.ndarray) -> list[tuple]:
    out = [env.reset(seed=seed)]
    out += [env.step(a) for a in actions]
    return out


@pytest.mark.parametrize(("mode", "variation", "seed"), CASES)
def test_plays_what_the_single_env_plays_step_for_step(mode: str, variation: str, seed: int):
    """Match i of `VsssVectorEnv.reset(seed=s)` is the single env after `reset(seed=s + i)`:
    observations, per-agent rewards, reward terms, flags, score and events equal at every step,
    across next-step autoresets, as Gymnasium's SyncVectorEnv runs the single env."""
    cfg = ArenaConfig(mode=mode, variation=PROFILES[variation], **SHORT)
    vec = VsssVectorEnv(num_envs=N, cfg=cfg, reward_terms_info=True)
    ref = SyncVectorEnv([lambda: SixAgents(cfg)] * N, autoreset_mode=AutoresetMode.NEXT_STEP)
    actions = held_actions(seed, 300)
    got, want = rollout(vec, seed, actions), rollout(ref, seed, actions)

    (obs, info), (ref_obs, ref_info) = got[0], want[0]
    assert np.array_equal(obs, ref_obs)
    assert np.array_equal(info["score"], ref_info["score"])
    covered = collections.Counter()
    for k, (mine, theirs) in enumerate(zip(got[1:], want[1:], strict=True), start=1):
        obs, rewards, terminated, truncated, info = mine
        ref_obs, _, ref_terminated, ref_truncated, ref_info = theirs
        assert np.array_equal(obs, ref_obs), f"observations differ at step {k}"
        stepped = ref_info.get("_rewards", np.zeros(N, bool))  # False where it reset the match
        assert not rewards[~stepped].any()
        if stepped.any():  # else SyncVectorEnv's infos hold only the resets' keys
            assert np.array_equal(rewards[stepped], ref_info["rewards"][stepped]), f"step {k}"
        assert np.array_equal(terminated, ref_terminated), f"step {k}"
        assert np.array_equal(truncated, ref_truncated), f"step {k}"
        assert np.array_equal(info["score"], ref_info["score"])
        assert list(info["events"]) == list(ref_info["events"]), f"events differ at step {k}"
        for key in (key for key in info if key.startswith("reward_")):
            assert np.array_equal(info[f"_{key}"], stepped)
            if stepped.any():
                assert np.array_equal(info[key][stepped], ref_info[key][stepped]), f"{key}, {k}"
        covered.update(terminated=int(terminated.sum()), truncated=int(truncated.sum()),
                       autoreset=int((~stepped).sum()))  # fmt: skip
        covered.update(type(e).__name__ for events in info["events"] for e in events)
    # the seeds were picked so that the rollouts hold what each mode must show
    assert covered["truncated"] >= N and covered["autoreset"] >= N
    if mode == "rsoccer":
        assert covered["terminated"] >= 1
    else:
        assert covered["Goal"] >= 1 and covered["FreeBall"] >= 1 and covered["terminated"] == 0
    if mode == "official":
        assert covered["HalfTime"] >= N


def test_agents_are_the_single_envs():
    assert AGENTS == single.AGENTS
    assert VsssVectorEnv(2).possible_agents == list(single.AGENTS)


class BallX:
    """A custom reward term (computed per match, as the single env does)."""

    name = "ball_x"

    def __call__(
        self, prev: WorldState | None, state: WorldState, team: Side, wheel_mps: np.ndarray
    ) -> np.ndarray:
        lead = 0.0 if prev is None else float(state.ball[0] - prev.ball[0])
        return np.full(3, 2.0 * float(state.ball[0]) + lead)


def test_custom_and_reweighted_terms_match_the_single_env():
    from arena.rewards import BallGradient, Energy, Move

    terms = (BallGradient(weight=0.3), Move(weight=1.0), Energy(weight=1e-3), BallX())
    cfg = ArenaConfig(mode="match", **SHORT)
    vec = VsssVectorEnv(N, cfg=cfg, reward_terms=terms, reward_terms_info=True)
    ref = SyncVectorEnv([lambda: SixAgents(cfg, terms)] * N)
    actions = held_actions(4, 150)
    for (_, rewards, *_, info), (_, _, _, _, ref_info) in zip(
        rollout(vec, 4, actions)[1:], rollout(ref, 4, actions)[1:], strict=True
    ):
        stepped = ref_info.get("_rewards", np.zeros(N, bool))
        if stepped.any():
            assert np.array_equal(rewards[stepped], ref_info["rewards"][stepped])
        assert set(info) >= {"reward_ball_grad", "reward_move", "reward_energy", "reward_ball_x"}


def test_spaces_hold_what_it_returns():
    cfg = ArenaConfig(mode="rsoccer", match_steps=20)
    vec = VsssVectorEnv(num_envs=4, cfg=cfg, reward_terms_info=True)
    assert vec.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    assert vec.single_observation_space.shape == (6, 40)
    assert vec.observation_space.shape == (4, 6, 40)
    assert vec.single_action_space.shape == (6, 2)
    assert vec.action_space.shape == (4, 6, 2)
    obs, info = vec.reset(seed=3)
    assert obs.dtype == np.float32 and vec.observation_space.contains(obs)
    assert info["score"].shape == (4, 2) and info["_score"].all()
    vec.action_space.seed(3)
    for _ in range(45):  # past two episode ends
        obs, rewards, terminated, truncated, info = vec.step(vec.action_space.sample())
        assert vec.observation_space.contains(obs)
        assert rewards.shape == (4, 6) and rewards.dtype == np.float64
        assert terminated.shape == truncated.shape == (4,)
        assert terminated.dtype == truncated.dtype == np.bool_
        for key in ("reward_goal", "reward_ball_grad", "reward_move", "reward_energy"):
            assert info[key].shape == (4, 6) and info[f"_{key}"].shape == (4,)
        assert info["events"].shape == (4,) and info["events"].dtype == object
    vec.close()
    assert vec.closed


def same(a: list[tuple], b: list[tuple]) -> bool:
    """Two rollouts' observations, rewards and flags are equal at every step."""
    return all(
        all(np.array_equal(x, y) for x, y in zip(sa[:-1], sb[:-1], strict=True))
        for sa, sb in zip(a, b, strict=True)
    )


def test_the_same_seed_gives_the_same_rollout():
    cfg = ArenaConfig(mode="match", **SHORT)
    actions = held_actions(1, 140)
    a = rollout(VsssVectorEnv(N, cfg=cfg), 11, actions)
    b = rollout(VsssVectorEnv(N, cfg=cfg), 11, actions)
    c = rollout(VsssVectorEnv(N, cfg=cfg), [11, 12, 13], actions)  # the int's expansion
    other = rollout(VsssVectorEnv(N, cfg=cfg), 12, actions)
    assert same(a, b) and same(a, c)
    # seed 12 shifts every match by one: its match 0 is seed 11's match 1
    assert np.array_equal(other[0][0][0], a[0][0][1])
    assert not np.array_equal(other[0][0], a[0][0])


def test_a_seedless_reset_continues_each_matchs_stream():
    vec, ref = VsssVectorEnv(N), SyncVectorEnv([lambda: SixAgents(ArenaConfig(mode="rsoccer"))] * N)
    vec.reset(seed=5)
    ref.reset(seed=5)
    assert np.array_equal(vec.reset()[0], ref.reset()[0])
    assert not np.array_equal(vec.reset()[0], VsssVectorEnv(N).reset(seed=5)[0])


def test_next_step_autoreset_ignores_the_ended_matchs_actions():
    cfg = ArenaConfig(mode="rsoccer", match_steps=5)
    vec = VsssVectorEnv(2, cfg=cfg, reward_terms_info=True)
    vec.reset(seed=0)
    forward = np.ones((2, 6, 2), np.float32)
    for _ in range(4):
        vec.step(forward)
    _, _, terminated, truncated, _ = vec.step(forward)
    assert truncated.all() and not terminated.any()
    fresh = VsssVectorEnv(2, cfg=cfg)
    fresh.reset(seed=0)
    expected, _ = fresh.reset()  # the streams' second episodes
    garbage = np.full((2, 6, 2), np.nan, np.float32)  # ignored: no InvalidAction either
    obs, rewards, terminated, truncated, info = vec.step(garbage)
    assert np.array_equal(obs, expected)
    assert not rewards.any() and not terminated.any() and not truncated.any()
    assert not info["_reward_move"].any() and not any(info["events"][0])
    obs, *_ = vec.step(forward)  # and play goes on
    assert not np.array_equal(obs, expected)


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="num_envs"):
        VsssVectorEnv(0)
    with pytest.raises(ValueError, match="contradicts"):
        VsssVectorEnv(2, mode="match", cfg=ArenaConfig(mode="rsoccer"))
    assert VsssVectorEnv(2, mode="match").cfg.mode == "match"
    vec = VsssVectorEnv(2)
    with pytest.raises(RuntimeError, match="reset"):
        vec.step(np.zeros((2, 6, 2)))
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        vec.step(np.zeros((2, 3, 2)))
    with pytest.raises(ValueError, match="entries"):
        vec.reset(seed=[1, 2, 3])
    with pytest.raises(TypeError, match="RewardTerm"):
        VsssVectorEnv(2, reward_terms=[object()])


def test_gymnasiums_vector_wrappers_take_it():
    from gymnasium.wrappers.vector import ClipAction, DictInfoToList, NormalizeObservation

    vec = VsssVectorEnv(2, reward_terms_info=True)
    env = DictInfoToList(NormalizeObservation(ClipAction(vec)))
    obs, infos = env.reset(seed=0)
    assert obs.shape == (2, 6, 40) and len(infos) == 2
    obs, rewards, *_, infos = env.step(np.full((2, 6, 2), 3.0))  # clipped to 1 by the wrapper
    assert obs.shape == (2, 6, 40) and rewards.shape == (2, 6)
    assert {"score", "events", "reward_move"} <= set(infos[0])


def test_rgb_array_renders_one_frame_per_match():
    vec = VsssVectorEnv(3, cfg=ArenaConfig(mode="match"), render_mode="rgb_array")
    assert vec.metadata["render_modes"] == ["rgb_array"] and vec.metadata["render_fps"] == 40
    assert vec.render() is None  # before the first reset
    vec.reset(seed=2)
    first = vec.render()
    vec.step(np.ones((3, 6, 2), np.float32))
    frames = vec.render()
    assert len(frames) == 3 and all(
        f.shape == first[0].shape and f.dtype == np.uint8 for f in frames
    )
    assert not np.array_equal(frames[0], first[0])  # the robots moved
    with pytest.raises(ValueError, match="render_mode"):
        VsssVectorEnv(2, render_mode="human")
    quiet = VsssVectorEnv(2)
    quiet.reset(seed=0)
    with pytest.warns(UserWarning, match="render mode"):
        assert quiet.render() is None
    assert quiet._renderer is None
