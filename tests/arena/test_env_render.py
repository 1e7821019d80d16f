"""render_mode="rgb_array" on the single envs: frames, the lazy renderer, Gymnasium's and
PettingZoo's checkers, RecordVideo and Stable-Baselines3."""

from __future__ import annotations

import warnings
from collections.abc import Iterator

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env
from gymnasium.wrappers import RecordVideo
from moviepy import VideoFileClip
from pettingzoo.test import parallel_api_test
from stable_baselines3 import PPO
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.env_util import make_vec_env

import arena.env
from arena.config import ArenaConfig
from arena.env import TEAM_ENV_ID, VsssParallelEnv, VsssTeamEnv
from arena.render import FieldRenderer

SHORT = ArenaConfig(mode="rsoccer", match_steps=60)
ENVS = [VsssParallelEnv, VsssTeamEnv]
HEIGHT, WIDTH = 568, 640  # FieldRenderer's default size


def forward(env: VsssParallelEnv | VsssTeamEnv, steps: int) -> None:
    """Drive every controlled robot forward at full speed for `steps` steps."""
    for _ in range(steps):
        if isinstance(env, VsssTeamEnv):
            env.step(np.ones((3, 2), np.float32))
        else:
            env.step({a: np.ones(2, np.float32) for a in env.agents})


@pytest.fixture
def renderers(monkeypatch: pytest.MonkeyPatch) -> list[FieldRenderer]:
    """Every FieldRenderer the envs build from here on."""
    built: list[FieldRenderer] = []

    class Counted(FieldRenderer):
        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            built.append(self)

    monkeypatch.setattr(arena.env, "FieldRenderer", Counted)
    return built


@pytest.mark.parametrize("cls", ENVS)
def test_metadata_declares_rgb_array_at_one_frame_per_step(cls) -> None:
    assert cls.metadata["render_modes"] == ["rgb_array"]
    assert cls.metadata["render_fps"] == 40 == 1 / ArenaConfig().dt_s
    env = cls(cfg=SHORT, render_mode="rgb_array")
    assert env.render_mode == "rgb_array"
    assert env.metadata["render_fps"] == 40
    assert cls(cfg=SHORT).render_mode is None
    # another step length: the env's own frame rate, the class's untouched
    assert cls(cfg=ArenaConfig(dt_s=0.05)).metadata["render_fps"] == 20
    assert cls.metadata["render_fps"] == 40


@pytest.mark.parametrize("cls", ENVS)
def test_render_returns_a_fresh_rgb_frame_of_the_match(cls) -> None:
    env = cls(cfg=SHORT, render_mode="rgb_array")
    env.reset(seed=4)
    frame = env.render()
    assert frame.shape == (HEIGHT, WIDTH, 3) and frame.dtype == np.uint8
    np.testing.assert_array_equal(frame, FieldRenderer(SHORT).frame(env.match.state))
    again = env.render()
    assert again is not frame and not np.shares_memory(again, frame)
    np.testing.assert_array_equal(again, frame)
    frame[:] = 0  # a caller's array: changing it changes no later frame
    assert env.render().any()


@pytest.mark.parametrize("cls", ENVS)
def test_frames_change_as_the_match_moves(cls) -> None:
    env = cls(cfg=SHORT, render_mode="rgb_array")
    env.reset(seed=5)
    before = env.render()
    forward(env, 10)
    after = env.render()
    assert after.shape == before.shape
    assert (before != after).any(axis=-1).sum() > 100  # the robots have moved
    np.testing.assert_array_equal(after, FieldRenderer(SHORT).frame(env.match.state))


@pytest.mark.parametrize("cls", ENVS)
@pytest.mark.parametrize("mode", ["human", "rgb", "ansi", ""])
def test_an_unknown_render_mode_is_refused(cls, mode: str) -> None:
    with pytest.raises(ValueError, match=r"render_mode .*'rgb_array'"):
        cls(render_mode=mode)


def test_make_refuses_an_unknown_render_mode() -> None:
    with (
        pytest.warns(UserWarning, match="not in the possible render_modes"),
        pytest.raises(ValueError, match="'rgb_array'"),
    ):
        gymnasium.make(TEAM_ENV_ID, render_mode="ansi")


@pytest.mark.parametrize("cls", ENVS)
def test_render_without_a_render_mode_warns_and_returns_none(cls) -> None:
    env = cls(cfg=SHORT)
    env.reset(seed=0)
    with pytest.warns(UserWarning, match=rf"without specifying any render mode.*{cls.__name__}"):
        assert env.render() is None


def test_render_without_a_render_mode_names_the_registered_id() -> None:
    env = gymnasium.make(TEAM_ENV_ID, cfg=SHORT)
    env.reset(seed=0)
    with pytest.warns(UserWarning, match=r'gymnasium\.make\("vsss/VsssTeam-v0", render_mode='):
        assert env.render() is None


@pytest.mark.parametrize("cls", ENVS)
def test_render_before_reset_returns_none(cls, renderers) -> None:
    # as Gymnasium's own envs (CartPole: no state, no frame); gymnasium.make's OrderEnforcing
    # turns it into an error
    assert cls(cfg=SHORT, render_mode="rgb_array").render() is None
    assert renderers == []


def test_render_before_reset_through_make_is_an_error() -> None:
    env = gymnasium.make(TEAM_ENV_ID, cfg=SHORT, render_mode="rgb_array")
    with pytest.raises(ResetNeeded, match=r"before calling `env\.reset\(\)`"):
        env.render()


@pytest.mark.parametrize("cls", ENVS)
def test_no_renderer_is_built_unless_a_frame_is_rendered(cls, renderers) -> None:
    env = cls(cfg=SHORT)
    env.reset(seed=1)
    forward(env, 5)
    with pytest.warns(UserWarning, match="render mode"):
        env.render()
    assert renderers == []
    env = cls(cfg=SHORT, render_mode="rgb_array")
    env.reset(seed=1)
    forward(env, 5)
    assert renderers == []  # not at construction, reset or step
    env.render(), env.render()
    assert len(renderers) == 1  # built on the first frame, then kept
    env.reset(seed=2)
    env.render()
    assert len(renderers) == 1


def test_make_passes_render_mode_through() -> None:
    env = gymnasium.make(TEAM_ENV_ID, cfg=SHORT, render_mode="rgb_array")
    assert env.render_mode == env.unwrapped.render_mode == "rgb_array"
    env.reset(seed=3)
    frame = env.render()  # the first render through PassiveEnvChecker checks it
    assert frame.shape == (HEIGHT, WIDTH, 3) and frame.dtype == np.uint8
    assert gymnasium.make(TEAM_ENV_ID).render_mode is None


def test_team_env_passes_check_env_with_its_render_check() -> None:
    env = gymnasium.make(TEAM_ENV_ID, cfg=SHORT, render_mode="rgb_array").unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning either
        check_env(env)  # renders this env, then one made from its spec per render mode


# with a subset controlled, the other possible agents never appear: PettingZoo warns of that
@pytest.mark.filterwarnings("ignore:No agents present but not all possible_agents")
@pytest.mark.parametrize("controlled", [None, ["blue_0", "blue_1", "blue_2"]], ids=["all", "blue"])
def test_parallel_api_with_render_mode(controlled: list[str] | None) -> None:
    env = VsssParallelEnv(cfg=SHORT, controlled=controlled, render_mode="rgb_array")
    parallel_api_test(env, num_cycles=200)
    assert env.render().shape == (HEIGHT, WIDTH, 3)


def test_record_video_records_the_team_env(tmp_path) -> None:
    folder = tmp_path / "videos"
    cfg = ArenaConfig(mode="match", match_steps=30)  # no goal ends it: 30 steps exactly
    env = RecordVideo(
        gymnasium.make(TEAM_ENV_ID, cfg=cfg, render_mode="rgb_array"),
        str(folder),
        disable_logger=True,
    )
    env.action_space.seed(3)
    env.reset(seed=3)
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        done = terminated or truncated
    env.close()
    (video,) = folder.glob("*.mp4")
    assert video.stat().st_size > 1000
    with VideoFileClip(str(video)) as clip:
        assert tuple(clip.size) == (WIDTH, HEIGHT)
        assert clip.fps == 40
        assert clip.duration == pytest.approx(31 / 40, abs=0.05)  # the reset frame and 30 steps


@pytest.fixture
def one_thread() -> Iterator[None]:
    """Nets this small run fastest on one thread (two fight for the cores, 100× slower)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def test_stable_baselines3_checks_the_team_env() -> None:
    env = VsssTeamEnv(cfg=SHORT, render_mode="rgb_array")
    # its one remark: the (3, 40) observation is not flat (MlpPolicy flattens it)
    with pytest.warns(UserWarning, match="unconventional shape"):
        sb3_check_env(env, skip_render_check=False)


@pytest.mark.slow  # training: about 3 s, most of it PPO's first torch imports
def test_stable_baselines3_vec_env_renders_and_ppo_learns(one_thread) -> None:
    vec_env = make_vec_env(
        TEAM_ENV_ID, n_envs=2, seed=0, env_kwargs={"cfg": SHORT, "render_mode": "rgb_array"}
    )
    assert vec_env.render_mode == "rgb_array"
    vec_env.reset()
    image = vec_env.render()  # the two frames tiled, one above the other
    assert image.shape == (2 * HEIGHT, WIDTH, 3) and image.dtype == np.uint8
    model = PPO("MlpPolicy", vec_env, n_steps=64, batch_size=64, device="cpu", seed=0)
    model.learn(128)
    assert model.num_timesteps == 128
    vec_env.close()
