"""Shared pieces of network bundles: safe safetensors reading and the actor MLP's shapes and
forward pass (numpy float32, no torch at play time)."""

from __future__ import annotations

import json
import struct
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from agents.manifest import WeightsError
from arena.observe import ACTION_SHAPE, OBS_SIZE

N_ACTIONS = ACTION_SHAPE[1]
SAFETENSORS_HEADER_MAX = 1024 * 1024


def parse_safetensors_header(data: bytes, name: str) -> dict[str, dict[str, Any]]:
    """The tensor table of a safetensors file (name -> dtype, shape, data_offsets), checked
    to be one before anything else reads it, so that other bytes get a clear WeightsError."""
    if len(data) < 8:
        raise WeightsError(f"not a safetensors file: {name} is only {len(data)} bytes")
    (size,) = struct.unpack("<Q", data[:8])
    if size > SAFETENSORS_HEADER_MAX or size > len(data) - 8:
        raise WeightsError(
            f"not a safetensors file: {name} declares a {size:,}-byte header, but the limit is "
            f"{SAFETENSORS_HEADER_MAX:,} and the file has {len(data) - 8:,} bytes after the "
            "length (is it a pickle or a torch .pt file? save with safetensors instead)"
        )
    try:
        header = json.loads(data[8 : 8 + size].decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise WeightsError(f"not a safetensors file: {name} has no JSON header ({err})") from None
    if not isinstance(header, dict) or not all(
        isinstance(v, dict) for k, v in header.items() if k != "__metadata__"
    ):
        raise WeightsError(f"not a safetensors file: {name}'s header is not a tensor table")
    header.pop("__metadata__", None)
    return header


def load_tensors(
    data: bytes, name: str, expected: Mapping[str, tuple[int, ...]]
) -> dict[str, np.ndarray]:
    """Float32 tensors from safetensors bytes, checked against `expected` (name -> shape):
    exact names, shapes, dtype F32 and finite values."""
    header = parse_safetensors_header(data, name)
    missing = sorted(set(expected) - set(header))
    extra = sorted(set(header) - set(expected))
    if missing or extra:
        parts = [f"missing {', '.join(missing)}"] if missing else []
        parts += [f"unexpected {', '.join(extra)}"] if extra else []
        raise WeightsError(
            f"{name}: tensor names disagree with the architecture: {'; '.join(parts)}"
        )
    for tensor, shape in expected.items():
        info = header[tensor]
        found = info.get("shape")
        found = tuple(found) if isinstance(found, list) else found
        if info.get("dtype") != "F32":
            raise WeightsError(
                f"{name}: tensor {tensor} must be float32 (F32), found {info.get('dtype')}"
            )
        if found != shape:
            raise WeightsError(f"{name}: tensor {tensor} must have shape {shape}, found {found}")
    from safetensors import SafetensorError
    from safetensors.numpy import load

    try:
        arrays = load(data)
    except (SafetensorError, ValueError, TypeError) as err:
        raise WeightsError(f"{name} is not a readable safetensors file: {err}") from None
    for tensor, arr in arrays.items():
        if not np.isfinite(arr).all():
            bad = int(arr.size - np.isfinite(arr).sum())
            raise WeightsError(f"{name}: tensor {tensor} holds {bad} NaN or infinite value(s)")
    return arrays


def mlp_tensor_shapes(
    hidden: Sequence[int], prefix: str = "", in_size: int = OBS_SIZE
) -> dict[str, tuple[int, ...]]:
    """Tensor names and (out, in) shapes of an actor obs (`in_size`, 40) -> hidden -> 2."""
    sizes = [in_size, *hidden, N_ACTIONS]
    shapes: dict[str, tuple[int, ...]] = {}
    for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        shapes[f"{prefix}layers.{i}.weight"] = (n_out, n_in)
        shapes[f"{prefix}layers.{i}.bias"] = (n_out,)
    return shapes


def mlp_forward(
    x: np.ndarray, layers: Sequence[tuple[np.ndarray, np.ndarray]], activation: str
) -> np.ndarray:
    """Batched actor forward pass (in the dtype of `x` and the layers).

    x is (R, m, in); each layer is (W^T stacked (R, in, out), bias (R, 1, out)), R = 1 for a
    shared actor (all robots in one batch) or 3 for one actor per robot. Hidden layers use
    `activation`, the last tanh.
    """
    h = x
    for i, (wt, b) in enumerate(layers):
        h = np.matmul(h, wt)
        h += b
        if i == len(layers) - 1:
            np.tanh(h, out=h)
        elif activation == "relu":
            np.maximum(h, 0.0, out=h)
        else:
            np.tanh(h, out=h)
    return h
