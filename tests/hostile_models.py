"""Hostile ONNX policies and bundles, for the sandbox and upload tests (tests/ is on sys.path).

Each model has the signature of a real policy, (n, 40) float32 in, (n, 2) out, so that it
passes every static check that is not about what it does; built with the `onnx` helper API.
"""

from __future__ import annotations

import io
import zipfile

from onnx import TensorProto, helper

ONNX_TOML = b'name = "hostile"\nversion = "1.0.0"\nauthor = "tests"\nkind = "onnx"\n'
LOOP_TRIPS = 2**62


def _model(nodes: list, initializers: list, *, opset: int = 18) -> bytes:
    """A graph from `nodes`, whose last node writes "act", with the policy's input and output."""
    graph = helper.make_graph(
        nodes,
        "hostile",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["n", 40])],
        [helper.make_tensor_value_info("act", TensorProto.FLOAT, ["n", 2])],
        [helper.make_tensor("w", TensorProto.FLOAT, [40, 2], [0.01] * 80), *initializers],
    )
    return helper.make_model(
        graph, opset_imports=[helper.make_opsetid("", opset)]
    ).SerializeToString()


def _policy_plus(extra: str) -> list:
    """act = tanh(obs @ w + 0 * extra): `extra` must be computed on every call."""
    return [
        helper.make_node("MatMul", ["obs", "w"], ["z"]),
        helper.make_node("Mul", [extra, "zero_f"], ["nothing"]),
        helper.make_node("Add", ["z", "nothing"], ["z2"]),
        helper.make_node("Tanh", ["z2"], ["act"]),
    ]


def loop_model(trips: int = LOOP_TRIPS) -> bytes:
    """A Loop of `trips` iterations (2^62: for ever) adding one to a counter, on every call."""
    body = helper.make_graph(
        [
            helper.make_node("Identity", ["cond_in"], ["cond_out"]),
            helper.make_node("Add", ["v_in", "one_b"], ["v_out"]),
        ],
        "body",
        [
            helper.make_tensor_value_info("i", TensorProto.INT64, []),
            helper.make_tensor_value_info("cond_in", TensorProto.BOOL, []),
            helper.make_tensor_value_info("v_in", TensorProto.FLOAT, []),
        ],
        [
            helper.make_tensor_value_info("cond_out", TensorProto.BOOL, []),
            helper.make_tensor_value_info("v_out", TensorProto.FLOAT, []),
        ],
        [helper.make_tensor("one_b", TensorProto.FLOAT, [], [1.0])],
    )
    nodes = [
        helper.make_node("ReduceSum", ["obs"], ["v0"], keepdims=0),  # depends on the input
        helper.make_node("Loop", ["trips", "cond", "v0"], ["v"], body=body),
        *_policy_plus("v"),
    ]
    return _model(
        nodes,
        [
            helper.make_tensor("trips", TensorProto.INT64, [], [trips]),
            helper.make_tensor("cond", TensorProto.BOOL, [], [True]),
            helper.make_tensor("zero_f", TensorProto.FLOAT, [], [0.0]),
        ],
    )


def alloc_model(gib: int = 4) -> bytes:
    """Broadcasts the (3, 40) observation of one match to `gib` GiB on every call."""
    rows = gib * 2**30 // (3 * 40 * 4)
    nodes = [
        helper.make_node("Unsqueeze", ["obs", "zero_i"], ["o3"]),
        helper.make_node("Expand", ["o3", "shape"], ["big"]),
        helper.make_node("ReduceMean", ["big", "zero_i"], ["m"], keepdims=0),
        helper.make_node("MatMul", ["m", "w"], ["z"]),
        helper.make_node("Tanh", ["z"], ["act"]),
    ]
    return _model(
        nodes,
        [
            helper.make_tensor("zero_i", TensorProto.INT64, [1], [0]),
            helper.make_tensor("shape", TensorProto.INT64, [3], [rows, 1, 1]),
        ],
    )


def busy_model(size: int = 3000) -> bytes:
    """No control flow, only arithmetic: a (size, size) matrix squared on every call (5.4e10
    flops for 3000, a second or more of one core), from the input so it cannot be folded."""
    nodes = [
        helper.make_node("ReduceMean", ["obs"], ["s"], keepdims=1),  # (1, 1)
        helper.make_node("Expand", ["s", "square"], ["a"]),
        helper.make_node("MatMul", ["a", "a"], ["aa"]),
        helper.make_node("ReduceMean", ["aa"], ["e"], keepdims=0),
        *_policy_plus("e"),
    ]
    return _model(
        nodes,
        [
            helper.make_tensor("square", TensorProto.INT64, [2], [size, size]),
            helper.make_tensor("zero_f", TensorProto.FLOAT, [], [0.0]),
        ],
    )


def zip_bytes(members: dict[str, bytes], *, method: int = zipfile.ZIP_DEFLATED) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", method) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return buf.getvalue()


def onnx_bundle(model: bytes, toml: bytes = ONNX_TOML) -> bytes:
    """A bundle .zip (bytes) holding `model` as policy.onnx."""
    return zip_bytes({"agent.toml": toml, "policy.onnx": model})
