"""The `phrl` bundle kind: P-HRL's coach and controllers as safetensors.

A phrl bundle holds:

- agent.toml with kind = "phrl" and an [architecture] table: `hidden` (the controllers' hidden
  sizes), `activation`, `coach` ("sppn", "nn", "rn" or "sppn-decel"), `epsilon_m` and `t_p`
  (the coach's f_bp threshold and subtask length), and the file names `controller` and
  `predictor`;
- the controllers (default controller.safetensors): robot{k}.layers.{i}.weight / .bias for
  the three robots, input 40 + 5 (the observation and the subtask g_k);
- the predictor (default coach.safetensors), absent for an RN coach: the SPPN's, the NN's or
  the SPPN-over-deceleration's tensors (`agents.phrl.predict.predictor_shapes`).

As for every kind, nothing in a bundle is executed: the weights are checked (names, shapes,
float32, finite) and run by our numpy code. Importing this module registers the kind's handler
(`agents.kind_registry`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.base import Team
from agents.export import build_manifest, check_out_dir, write_bundle
from agents.kind_registry import register_kind
from agents.kinds import bundle_file, check_hidden, checked_architecture, checked_tensors
from agents.manifest import Manifest, ManifestError, WeightsError
from agents.nets import mlp_tensor_shapes
from agents.phrl.coach import COND_DIM
from agents.phrl.predict import predictor_shapes
from agents.phrl.team import COACHES, PhrlTeam
from arena.observe import ACTION_SHAPE, OBS_SIZE

N_ROBOTS = ACTION_SHAPE[0]
CONTROLLER = "controller.safetensors"
PREDICTOR = "coach.safetensors"
ARCH_KEYS = ("hidden", "activation", "coach", "epsilon_m", "t_p", "controller", "predictor")


def _arch(manifest: Manifest) -> dict[str, Any]:
    arch = checked_architecture(manifest, ARCH_KEYS)
    check_hidden(arch.get("hidden"), " (the controllers' hidden sizes)")
    if arch.get("activation", "relu") not in ("relu", "tanh"):
        raise ManifestError(f"architecture.activation must be relu or tanh, got "
                            f"{arch.get('activation')!r}")  # fmt: skip
    if arch.get("coach") not in COACHES:
        raise ManifestError(
            f"architecture.coach must be one of {', '.join(COACHES)}, got {arch.get('coach')!r}"
        )
    eps = arch.get("epsilon_m", 0.1)
    if not isinstance(eps, int | float) or isinstance(eps, bool) or not 0 < eps <= 1:
        raise ManifestError(f"architecture.epsilon_m must be in (0, 1] metres, got {eps!r}")
    t_p = arch.get("t_p", 30)
    if type(t_p) is not int or not 1 <= t_p <= 10_000:
        raise ManifestError(f"architecture.t_p must be an integer 1 to 10000, got {t_p!r}")
    for key, default in (("controller", CONTROLLER), ("predictor", PREDICTOR)):
        name = arch.get(key, default)
        if not isinstance(name, str) or not name:
            raise ManifestError(f"architecture.{key} must be a file name in the bundle")
    return arch


def load_team(manifest: Manifest, files: Mapping[str, bytes]) -> PhrlTeam:
    """Check a phrl bundle's manifest and weights and build its team."""
    arch = _arch(manifest)
    hidden, coach = arch["hidden"], arch["coach"]
    name = arch.get("controller", CONTROLLER)
    expected: dict[str, tuple[int, ...]] = {}
    for k in range(N_ROBOTS):
        expected |= mlp_tensor_shapes(hidden, f"robot{k}.", in_size=OBS_SIZE + COND_DIM)
    data = bundle_file(files, name, error=WeightsError, what="controller")
    arrays = checked_tensors(data, name, expected)
    layers = []
    for i in range(len(hidden) + 1):
        w = np.stack([arrays[f"robot{k}.layers.{i}.weight"].T for k in range(N_ROBOTS)])
        b = np.stack([arrays[f"robot{k}.layers.{i}.bias"][None] for k in range(N_ROBOTS)])
        layers.append((np.ascontiguousarray(w, np.float64), b.astype(np.float64)))
    state = None
    if coach != "rn":
        pname = arch.get("predictor", PREDICTOR)
        data = bundle_file(files, pname, error=WeightsError, what=f"{coach} predictor")
        state = checked_tensors(data, pname, predictor_shapes(coach))
    return PhrlTeam(
        manifest.name,
        layers,
        coach=coach,
        predictor_state=state,
        activation=arch.get("activation", "relu"),
        epsilon_m=float(arch.get("epsilon_m", 0.1)),
        t_p=int(arch.get("t_p", 30)),
    )


class PhrlHandler:
    """kind = "phrl": P-HRL's coach and subtask-conditioned controllers in safetensors."""

    kind = "phrl"

    def check(self, manifest: Manifest, files: Mapping[str, bytes]) -> None:
        load_team(manifest, files)

    def build(self, manifest: Manifest, files: Mapping[str, bytes]) -> Team:
        return load_team(manifest, files)


register_kind("phrl", PhrlHandler())


def export_phrl_bundle(
    out_dir: str | Path,
    controller_layers: Sequence[tuple[np.ndarray, np.ndarray]],
    *,
    coach: str,
    predictor_state: Mapping[str, np.ndarray] | None,
    name: str,
    version: str,
    description: str,
    training: Mapping[str, Any] | None = None,
    epsilon_m: float = 0.1,
    t_p: int = 30,
    author: str = "vsss-league",
    overwrite: bool = False,
) -> Path:
    """Write a phrl bundle (checked by the kind's handler before anything is written).

    Args:
        out_dir: Bundle directory.
        controller_layers: The controllers as batched (W^T (3, in, out), b (3, 1, out)) layers,
            `agents.marl.networks.BatchedMLP.numpy_layers()` of the learner's actor.
        coach: "sppn", "nn", "rn" or "sppn-decel".
        predictor_state: The predictor's tensors (`agents.phrl.sppn.predictor_state`), None
            for RN.
    """
    from safetensors.numpy import save

    out = check_out_dir(out_dir, overwrite=overwrite)
    hidden = [int(w.shape[2]) for w, _ in controller_layers[:-1]]
    tensors: dict[str, np.ndarray] = {}
    for k in range(N_ROBOTS):
        for i, (w, b) in enumerate(controller_layers):
            tensors[f"robot{k}.layers.{i}.weight"] = np.ascontiguousarray(w[k].T, np.float32)
            tensors[f"robot{k}.layers.{i}.bias"] = np.ascontiguousarray(b[k, 0], np.float32)
    files = {CONTROLLER: save(tensors)}
    architecture: dict[str, Any] = {"hidden": hidden, "activation": "relu", "coach": coach,
                                    "epsilon_m": float(epsilon_m), "t_p": int(t_p),
                                    "controller": CONTROLLER}  # fmt: skip
    if coach != "rn":
        if predictor_state is None:
            raise ValueError(f"a {coach} coach needs its predictor's weights")
        files[PREDICTOR] = save({k: np.ascontiguousarray(v, np.float32)
                                 for k, v in predictor_state.items()})  # fmt: skip
        architecture["predictor"] = PREDICTOR
    manifest = build_manifest("phrl", architecture, name=name, version=version, author=author,
                              description=description, training=training)  # fmt: skip
    write_bundle(out, manifest, files)
    if coach == "rn":  # a re-export must not leave a previous coach's predictor behind
        (out / PREDICTOR).unlink(missing_ok=True)
    return out
