"""Actor input features (agents.features) and `mlp` bundles that declare them."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
import torch

from agents.base import TeamObservation
from agents.bundle import validate_bundle
from agents.export import export_mlp_bundle
from agents.features import EGO_SIZE, GOAL_X, input_size, transform
from agents.kinds import MlpTeam
from agents.manifest import BundleError
from agents.marl.algo import AlgoConfig, Learner
from agents.marl.networks import BatchedMLP
from agents.registry import make_team
from arena.config import ArenaConfig
from arena.env import VsssParallelEnv
from arena.observe import OBS_SIZE, POS_NORM_M


def _row(x=0.0, y=0.0, heading=0.0, ball=(0.0, 0.0), ball_v=(0.0, 0.0), v=(0.0, 0.0)):
    """One observation row in the observation's units, the robot at (x, y) (metres)."""
    row = np.zeros(OBS_SIZE, dtype=np.float64)
    row[0:2] = np.array(ball) / POS_NORM_M
    row[2:4] = ball_v
    row[4:6] = np.array([x, y]) / POS_NORM_M
    row[6:8] = math.sin(heading), math.cos(heading)
    row[8:10] = v
    return row


def test_the_egocentric_view_rotates_into_the_robots_frame():
    # facing +y at the origin: a ball at +x (field) is to the robot's right, so local (0, -d)
    row = _row(heading=math.pi / 2, ball=(0.3, 0.0), ball_v=(0.0, 0.5), v=(0.0, 0.2))
    out = transform(row, "egocentric")
    assert out.shape == (OBS_SIZE + EGO_SIZE,)
    np.testing.assert_array_equal(out[:OBS_SIZE], row)  # the row itself comes first
    ego = out[OBS_SIZE:]
    d = 0.3 / POS_NORM_M
    np.testing.assert_allclose(ego[0:2], [0.0, -d], atol=1e-12)  # the ball
    np.testing.assert_allclose(ego[12:14], [0.0, -GOAL_X], atol=1e-12)  # opponent goal
    np.testing.assert_allclose(ego[14:16], [0.0, GOAL_X], atol=1e-12)  # own goal, behind-left
    np.testing.assert_allclose(ego[16:18], [0.3, 0.0], atol=1e-12)  # ball relative velocity
    np.testing.assert_allclose(ego[18:20], [0.2, 0.0], atol=1e-12)  # own velocity: forward
    np.testing.assert_allclose(ego[20:23], [d, 0.0, -1.0], atol=1e-6)  # distance, bearing


def test_numpy_and_torch_agree_on_any_leading_shape():
    obs = np.random.default_rng(0).uniform(-1.2, 1.2, (4, 3, OBS_SIZE)).astype(np.float32)
    a = transform(obs, "egocentric")
    b = transform(torch.from_numpy(obs), "egocentric").numpy()
    assert a.shape == b.shape == (4, 3, input_size("egocentric")) and a.dtype == np.float32
    np.testing.assert_allclose(a, b, atol=1e-6)
    assert transform(obs, "rsoccer") is obs
    with pytest.raises(ValueError, match="features must be one of"):
        transform(obs, "polar")
    with pytest.raises(ValueError, match="features must be one of"):
        input_size("polar")


def _net(features: str) -> BatchedMLP:
    sizes = [input_size(features), 8, 8, 2]
    return BatchedMLP(3, sizes, tanh_out=True, generator=torch.Generator().manual_seed(1),
                      features=features)  # fmt: skip


def test_an_egocentric_bundle_acts_as_the_net_it_was_exported_from(tmp_path):
    net = _net("egocentric")
    out = export_mlp_bundle([net.sequential(k) for k in range(3)], tmp_path / "ego", name="ego",
                            version="1.0.0", author="t", features="egocentric")  # fmt: skip
    manifest = tomllib.loads((out / "agent.toml").read_text())
    assert manifest["architecture"]["features"] == "egocentric"
    team = make_team(str(out))
    assert isinstance(team, MlpTeam) and team.features == "egocentric"
    env = VsssParallelEnv(cfg=ArenaConfig())
    obs, _ = env.reset(seed=4)
    rows = np.stack([obs[a] for a in env.agents[:3]]).astype(np.float32)
    got = team.act(TeamObservation(side="blue", step=0, obs=rows))
    with torch.no_grad():
        want = net(torch.from_numpy(rows)[:, None, :])[:, 0].numpy()
    np.testing.assert_allclose(got, want, atol=1e-5)
    # an rsoccer export of the same net is refused: its first layer takes 63 floats, not 40
    with pytest.raises(ValueError, match="40 input features"):
        export_mlp_bundle([net.sequential(k) for k in range(3)], tmp_path / "raw", name="raw",
                          version="1.0.0", author="t")  # fmt: skip


def test_a_bundle_whose_features_do_not_fit_its_weights_is_refused(tmp_path):
    net = _net("rsoccer")
    out = export_mlp_bundle([net.sequential(k) for k in range(3)], tmp_path / "raw", name="raw",
                            version="1.0.0", author="t")  # fmt: skip
    assert "features" not in tomllib.loads((out / "agent.toml").read_text())["architecture"]
    assert make_team(str(out)).features == "rsoccer"  # bundles from before read as rsoccer
    text = (out / "agent.toml").read_text()
    (out / "agent.toml").write_text(text.replace('weights = "actor', 'features = "egocentric"\n'
                                                 'weights = "actor'))  # fmt: skip
    with pytest.raises(BundleError, match="63"):  # 40-wide weights declared egocentric
        validate_bundle(out)
    (out / "agent.toml").write_text(text.replace('weights = "actor', 'features = 7\n'
                                                 'weights = "actor'))  # fmt: skip
    with pytest.raises(BundleError, match="architecture.features must be one of"):
        validate_bundle(out)


def test_the_learners_actors_take_the_features_and_the_critics_the_rows():
    learner = Learner(AlgoConfig(algo="matd3", hidden=8, features="egocentric"), seed=0)
    assert learner.actor.sizes[0] == OBS_SIZE + EGO_SIZE and learner.actor.features == "egocentric"
    assert learner.critic.sizes[0] == 3 * (OBS_SIZE + 2) and learner.critic.features == "rsoccer"
    obs = np.random.default_rng(2).uniform(-1, 1, (3, OBS_SIZE)).astype(np.float32)
    acts = learner.act(obs, noise=0.0, rng=np.random.default_rng(0))
    assert acts.shape == (3, 2) and np.isfinite(acts).all()
    with pytest.raises(ValueError, match="features must be one of"):
        AlgoConfig(features="polar")
    with pytest.raises(ValueError, match="conditioned actor"):
        AlgoConfig(features="egocentric", cond_dim=4)
