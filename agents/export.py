"""Export helpers for the trainers: a torch actor to an `mlp` or an `onnx` bundle.

torch is imported inside the functions, so that loading bundles never needs it. Each export
runs the kind's own check on the weights and agent.toml before writing them, so that a bundle
that exports is a bundle that loads. `check_out_dir`, `build_manifest` and `write_bundle` are
the steps every kind's exporter shares (`agents.phrl.bundle` writes phrl bundles with them).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.features import input_size
from agents.kind_registry import get_handler
from agents.kinds import MLP_WEIGHTS, ONNX_MODEL  # importing it registers mlp and onnx
from agents.manifest import MANIFEST_NAME, Manifest
from agents.nets import mlp_tensor_shapes
from arena.observe import ACTION_SHAPE, OBS_SIZE

N_ROBOTS, N_ACTIONS = ACTION_SHAPE


def check_out_dir(out_dir: str | Path, *, overwrite: bool) -> Path:
    """`out_dir` as a Path, if a bundle may be written there: it is missing, an empty
    directory, or a directory and `overwrite` is set (then only the bundle's files change).

    Raises:
        FileExistsError: It is a file, or a non-empty directory and `overwrite` is False.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out} exists and is not a directory")
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise FileExistsError(f"{out} is not empty: pass overwrite=True to write into it")
    return out


def build_manifest(
    kind: str,
    architecture: dict[str, Any],
    *,
    name: str,
    version: str,
    author: str,
    description: str,
    training: Mapping[str, Any] | None,
) -> Manifest:
    """A new bundle's manifest, validated.

    Raises:
        ValueError: A field breaks the schema (pydantic's ValidationError is a ValueError).
    """
    return Manifest(
        name=name,
        version=version,
        author=author,
        description=description,
        kind=kind,  # type: ignore[arg-type]
        architecture=architecture,
        training=dict(training or {}),
    )


def write_bundle(out: Path, manifest: Manifest, files: dict[str, bytes]) -> Path:
    """Check `files` with the kind's handler, then write them and agent.toml into `out`.

    The kind must be registered (`agents.kind_registry`): its exporter's module registers it.
    Returns `out`.

    Raises:
        ValueError: `manifest.training` is not TOML-serialisable.
        BundleError: The kind's check rejects the files (nothing is written).
    """
    import tomli_w

    try:
        toml = tomli_w.dumps(manifest.model_dump(mode="json")).encode("utf-8")
    except TypeError as err:
        raise ValueError(f"training provenance must be TOML-serialisable: {err}") from None
    get_handler(manifest.kind).check(manifest, files)  # before writing: never a broken bundle
    out.mkdir(parents=True, exist_ok=True)
    for rel, data in files.items():
        (out / rel).write_bytes(data)
    (out / MANIFEST_NAME).write_bytes(toml)
    return out


# --- mlp -----------------------------------------------------------------------------------


def _flatten(module: Any) -> list[Any]:
    import torch

    if isinstance(module, torch.nn.Sequential):
        return [leaf for child in module for leaf in _flatten(child)]
    return [module]


def _parse_actor(
    actor: Any, in_size: int = OBS_SIZE
) -> tuple[list[int], str, list[tuple[np.ndarray, np.ndarray]]]:
    """(hidden sizes, activation, [(weight (out, in), bias (out,)) per Linear]) of a
    Sequential Linear(in_size, ...), act, ..., Linear(..., 2), Tanh."""
    import torch

    expected = (
        "a torch.nn.Sequential of Linear layers with ReLU or Tanh between them, starting at "
        f"Linear({in_size}, ...) and ending in Linear(..., {N_ACTIONS}) + Tanh"
    )
    if not isinstance(actor, torch.nn.Sequential):
        raise ValueError(f"the actor must be {expected}, got {type(actor).__name__}")
    mods = _flatten(actor)
    structure = " -> ".join(type(m).__name__ for m in mods)
    acts = {torch.nn.ReLU: "relu", torch.nn.Tanh: "tanh"}
    linears, between = mods[0::2], mods[1::2]
    ok = (
        len(mods) >= 4
        and len(mods) % 2 == 0
        and all(type(m) is torch.nn.Linear for m in linears)
        and all(type(m) in acts for m in between)
        and type(mods[-1]) is torch.nn.Tanh
        and len({type(m) for m in between[:-1]}) == 1
    )
    if not ok:
        raise ValueError(
            f"the actor must be {expected} (one activation throughout), got {structure}"
        )
    sizes = [linears[0].in_features] + [m.out_features for m in linears]
    if sizes[0] != in_size or sizes[-1] != N_ACTIONS:
        raise ValueError(
            f"the actor must map {in_size} input features to {N_ACTIONS} actions, "
            f"got {sizes[0]} -> {sizes[-1]}"
        )
    if any(a.out_features != b.in_features for a, b in zip(linears[:-1], linears[1:], strict=True)):
        raise ValueError(f"the actor's Linear layer sizes do not chain: {structure}")
    layers = []
    with torch.no_grad():
        for lin in linears:
            w = lin.weight.detach().to("cpu", torch.float32).contiguous().numpy().copy()
            b = (
                lin.bias.detach().to("cpu", torch.float32).contiguous().numpy().copy()
                if lin.bias is not None
                else np.zeros(lin.out_features, dtype=np.float32)
            )
            layers.append((w, b))
    return sizes[1:-1], acts[type(between[0])], layers


def export_mlp_bundle(
    actor: Any,
    out_dir: str | Path,
    *,
    name: str,
    version: str,
    author: str,
    description: str = "",
    training: Mapping[str, Any] | None = None,
    overwrite: bool = False,
    features: str = "rsoccer",
) -> Path:
    """Write an `mlp` bundle (actor.safetensors + agent.toml) from a torch actor.

    Args:
        actor: A torch.nn.Sequential of Linear and ReLU/Tanh layers, Linear(40, ...) first and
            Linear(..., 2) + Tanh last, shared by the three robots; or a sequence of three
            such Sequentials (same sizes and activation), one per robot.
        out_dir: The bundle directory; created if missing, refused if not empty unless
            `overwrite` (then only the bundle's own files are replaced).
        name, version, author, description: The manifest's fields.
        training: Training provenance for agent.toml (a TOML-serialisable table).
        features: What the first layer takes (`agents.features`): the 40-float observation
            row (`rsoccer`), or that row and the robot's egocentric view (`egocentric`).

    Returns:
        The bundle directory.

    Raises:
        ValueError: An unsupported module structure or invalid manifest fields.
        FileExistsError: out_dir is not empty and overwrite is False.
    """
    import torch
    from safetensors.numpy import save

    if isinstance(actor, torch.nn.Sequential) or not isinstance(
        actor, Sequence | torch.nn.ModuleList
    ):
        actors, shared = [actor], True
    else:
        actors, shared = list(actor), False
        if len(actors) != N_ROBOTS:
            raise ValueError(f"per-robot export needs {N_ROBOTS} actors, got {len(actors)}")
    in_size = input_size(features)
    parsed = [_parse_actor(a, in_size) for a in actors]
    hidden, activation, _ = parsed[0]
    if any((h, act) != (hidden, activation) for h, act, _ in parsed):
        found = ", ".join(f"{h} {act}" for h, act, _ in parsed)
        raise ValueError(f"per-robot actors must share hidden sizes and activation, got {found}")
    tensors: dict[str, np.ndarray] = {}
    for k, (_, _, layers) in enumerate(parsed):
        prefix = "" if shared else f"robot{k}."
        for i, (w, b) in enumerate(layers):
            tensors[f"{prefix}layers.{i}.weight"] = w
            tensors[f"{prefix}layers.{i}.bias"] = b
        expected = mlp_tensor_shapes(hidden, prefix, in_size)
        assert all(tensors[n].shape == s for n, s in expected.items())
    architecture = {
        "hidden": hidden,
        "activation": activation,
        "shared": shared,
        "weights": MLP_WEIGHTS,
    }
    if features != "rsoccer":  # bundles from before `features` existed read as rsoccer
        architecture["features"] = features
    manifest = build_manifest(
        "mlp",
        architecture,
        name=name,
        version=version,
        author=author,
        description=description,
        training=training,
    )
    out = check_out_dir(out_dir, overwrite=overwrite)
    return write_bundle(out, manifest, {MLP_WEIGHTS: save(tensors)})


# --- onnx ----------------------------------------------------------------------------------


def export_onnx_bundle(
    actor: Any,
    out_dir: str | Path,
    *,
    name: str,
    version: str,
    author: str,
    description: str = "",
    training: Mapping[str, Any] | None = None,
    overwrite: bool = False,
) -> Path:
    """Write an `onnx` bundle (policy.onnx + agent.toml) from any torch module mapping
    (n, 40) float32 observations to (n, 2) actions.

    Uses the TorchScript exporter (opset 17, a dynamic batch axis, input "obs", output
    "actions"). Raises ValueError for invalid manifest fields and FileExistsError for a
    non-empty out_dir without `overwrite`; an actor the exporter cannot trace raises the
    exporter's error, and one whose graph does not load an OnnxModelError.
    """
    import io

    import torch

    manifest = build_manifest(
        "onnx",
        {"model": ONNX_MODEL},
        name=name,
        version=version,
        author=author,
        description=description,
        training=training,
    )
    out = check_out_dir(out_dir, overwrite=overwrite)
    buf = io.BytesIO()
    was_training = getattr(actor, "training", False)
    actor.eval()
    try:
        with warnings.catch_warnings(), torch.no_grad():
            warnings.simplefilter("ignore", DeprecationWarning)
            torch.onnx.export(
                actor,
                (torch.zeros(N_ROBOTS, OBS_SIZE, dtype=torch.float32),),
                buf,
                dynamo=False,
                input_names=["obs"],
                output_names=["actions"],
                dynamic_axes={"obs": {0: "batch"}, "actions": {0: "batch"}},
                opset_version=17,
            )
    finally:
        actor.train(was_training)
    return write_bundle(out, manifest, {ONNX_MODEL: buf.getvalue()})
