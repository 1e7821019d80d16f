"""Export helpers: torch actors to mlp and onnx bundles that the kind handlers load."""

from __future__ import annotations

import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from agents.base import TeamObservation
from agents.export import export_mlp_bundle, export_onnx_bundle
from agents.kind_registry import get_handler
from agents.manifest import parse_manifest

META = {"name": "test-team", "version": "1.0", "author": "tests"}


def actor(seed: int, act: type[nn.Module] = nn.ReLU, hidden=(32, 16)) -> nn.Sequential:
    torch.manual_seed(seed)
    sizes = [40, *hidden]
    layers: list[nn.Module] = []
    for n_in, n_out in zip(sizes[:-1], sizes[1:], strict=True):
        layers += [nn.Linear(n_in, n_out), act()]
    return nn.Sequential(*layers, nn.Linear(sizes[-1], 2), nn.Tanh())


def load(bundle: Path):
    files = {p.name: p.read_bytes() for p in bundle.iterdir()}
    manifest = parse_manifest(files.pop("agent.toml"))
    handler = get_handler(manifest.kind)
    handler.check(manifest, files)
    return manifest, handler.build(manifest, files)


def random_obs(n: int) -> list[TeamObservation]:
    rng = np.random.default_rng(7)
    return [
        TeamObservation(side="yellow", step=0, obs=rng.uniform(-1.2, 1.2, (3, 40)).astype("f4"))
        for _ in range(n)
    ]


def torch_forward(net: nn.Module, obs: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return net(torch.from_numpy(obs)).numpy()


@pytest.mark.parametrize("act", [nn.ReLU, nn.Tanh])
def test_mlp_export_round_trips(tmp_path: Path, act: type[nn.Module]) -> None:
    net = actor(0, act)
    out = export_mlp_bundle(
        net, tmp_path / "b", **META, description="d", training={"algo": "MATD3", "steps": 10}
    )
    assert out == tmp_path / "b"
    assert sorted(p.name for p in out.iterdir()) == ["actor.safetensors", "agent.toml"]
    raw = tomllib.loads((out / "agent.toml").read_text())
    assert raw["kind"] == "mlp" and raw["training"] == {"algo": "MATD3", "steps": 10}
    assert raw["architecture"] == {
        "hidden": [32, 16],
        "activation": "relu" if act is nn.ReLU else "tanh",
        "shared": True,
        "weights": "actor.safetensors",
    }
    manifest, team = load(out)
    assert team.name == "test-team"
    obs = random_obs(6)
    for o in obs:
        np.testing.assert_allclose(team.act(o), torch_forward(net, o.obs), atol=1e-5)
    np.testing.assert_allclose(
        team.act_batch(obs), np.stack([torch_forward(net, o.obs) for o in obs]), atol=1e-5
    )


def test_per_robot_mlp_export(tmp_path: Path) -> None:
    nets = [actor(k) for k in range(3)]
    manifest, team = load(export_mlp_bundle(nets, tmp_path, **META))
    assert manifest.architecture["shared"] is False
    for o in random_obs(3):
        actions = team.act(o)
        for k, net in enumerate(nets):
            np.testing.assert_allclose(
                actions[k], torch_forward(net, o.obs[k : k + 1])[0], atol=1e-5
            )


def test_nested_sequential_and_no_bias(tmp_path: Path) -> None:
    torch.manual_seed(3)
    net = nn.Sequential(
        nn.Sequential(nn.Linear(40, 8, bias=False), nn.ReLU()), nn.Linear(8, 2), nn.Tanh()
    )
    _, team = load(export_mlp_bundle(net, tmp_path, **META))
    o = random_obs(1)[0]
    np.testing.assert_allclose(team.act(o), torch_forward(net, o.obs), atol=1e-5)


@pytest.mark.parametrize(
    ("net", "fragment"),
    [
        (nn.Linear(40, 2), "must be a torch.nn.Sequential"),
        (nn.Sequential(nn.Linear(40, 8), nn.GELU(), nn.Linear(8, 2), nn.Tanh()), "GELU"),
        (nn.Sequential(nn.Linear(40, 8), nn.ReLU(), nn.Linear(8, 2)), "ending in Linear"),
        (nn.Sequential(nn.Linear(40, 2), nn.Tanh()), "Linear -> Tanh"),
        (
            nn.Sequential(
                nn.Linear(40, 8), nn.ReLU(), nn.Linear(8, 8), nn.Tanh(), nn.Linear(8, 2), nn.Tanh()
            ),
            "one activation throughout",
        ),
        (nn.Sequential(nn.Linear(39, 8), nn.ReLU(), nn.Linear(8, 2), nn.Tanh()), "got 39 -> 2"),
        (nn.Sequential(nn.Linear(40, 8), nn.ReLU(), nn.Linear(8, 3), nn.Tanh()), "got 40 -> 3"),
        (nn.Sequential(nn.Linear(40, 8), nn.ReLU(), nn.Linear(9, 2), nn.Tanh()), "do not chain"),
        ([actor(0), actor(1)], "needs 3 actors, got 2"),
        ([actor(0), actor(1), actor(2, hidden=(8,))], "must share hidden sizes"),
        (actor(0, hidden=(8, 8, 8, 8, 8)), "architecture.hidden must be a list of 1 to 4"),
    ],
)
def test_unsupported_structure(tmp_path: Path, net, fragment: str) -> None:
    with pytest.raises(ValueError) as err:
        export_mlp_bundle(net, tmp_path / "b", **META)
    assert fragment in str(err.value)
    assert not (tmp_path / "b").exists()


def test_refuses_non_empty_dir_unless_overwrite(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="is not empty"):
        export_mlp_bundle(actor(0), tmp_path, **META)
    with pytest.raises(FileExistsError, match="is not empty"):
        export_onnx_bundle(actor(0), tmp_path, **META)
    export_mlp_bundle(actor(0), tmp_path, **META, overwrite=True)
    assert (tmp_path / "agent.toml").exists() and (tmp_path / "notes.txt").exists()


def test_bad_manifest_fields(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="name"):
        export_mlp_bundle(actor(0), tmp_path, **(META | {"name": "Bad Name!"}))
    with pytest.raises(ValueError, match="TOML"):
        export_mlp_bundle(actor(0), tmp_path, **META, training={"x": None})


class Custom(nn.Module):
    """Not a Sequential: a residual policy, only exportable through ONNX."""

    def __init__(self) -> None:
        super().__init__()
        torch.manual_seed(5)
        self.a, self.b = nn.Linear(40, 16), nn.Linear(16, 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.b(torch.relu(self.a(x))) + 0.1 * x[:, :2])


@pytest.mark.parametrize("make", [lambda: actor(1), Custom], ids=["sequential", "custom"])
def test_onnx_export_round_trips(tmp_path: Path, make) -> None:
    net = make()
    net.train()
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        out = export_onnx_bundle(net, tmp_path / "o", **META, training={"algo": "PPO"})
    assert net.training  # mode restored
    assert sorted(p.name for p in out.iterdir()) == ["agent.toml", "policy.onnx"]
    manifest, team = load(out)
    assert manifest.kind == "onnx" and manifest.architecture == {"model": "policy.onnx"}
    obs = random_obs(5)
    for o in obs:
        np.testing.assert_allclose(team.act(o), torch_forward(net, o.obs), atol=1e-5)
    team.reset_batch([0] * 5)
    np.testing.assert_allclose(
        team.act_batch(obs), np.stack([torch_forward(net, o.obs) for o in obs]), atol=1e-5
    )
