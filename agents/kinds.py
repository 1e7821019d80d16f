"""The built-in bundle kinds, mlp, onnx and scripted, and the checks every kind shares.

`agents.bundle` reads a bundle's files safely and hands them to the kind's handler as a
mapping of relative posix paths to bytes; the handler's `check` raises a `BundleError` subclass
that says what to fix and its `build` returns a ready Team. Importing this module registers the
three handlers (`agents.kind_registry`); the phrl kind registers itself in `agents.phrl.bundle`.
Nothing from a bundle is ever executed or unpickled: weights are safetensors parsed with numpy,
ONNX graphs are restricted to standard operators and run by onnxruntime on the CPU.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from agents.base import BaseTeam, Team, TeamObservation
from agents.builtin_teams import BUILTINS, make_builtin
from agents.features import FEATURES, input_size, transform
from agents.features import check as check_features
from agents.kind_registry import register_kind
from agents.manifest import Manifest, ManifestError, OnnxModelError, WeightsError
from agents.nets import load_tensors, mlp_forward, mlp_tensor_shapes
from arena.observe import ACTION_SHAPE, OBS_SIZE

N_ROBOTS, N_ACTIONS = ACTION_SHAPE
MLP_MAX_LAYERS = 4
MLP_MAX_WIDTH = 1024
ACTIVATIONS = ("relu", "tanh")
MLP_WEIGHTS = "actor.safetensors"  # the default file names, which the exporters write
ONNX_MODEL = "policy.onnx"


# --- shared by the kinds' handlers -----------------------------------------------------


def checked_architecture(manifest: Manifest, allowed: Sequence[str]) -> dict[str, Any]:
    """A copy of manifest.architecture, whose keys must all be in `allowed`.

    Raises:
        ManifestError: Naming the unknown keys and the allowed ones.
    """
    arch = dict(manifest.architecture)
    unknown = sorted(set(arch) - set(allowed))
    if unknown:
        raise ManifestError(
            f"architecture has unknown key(s) {', '.join(unknown)} for kind {manifest.kind!r}: "
            f"expected {', '.join(allowed)}"
        )
    return arch


def _file_name(arch: dict[str, Any], key: str, default: str) -> str:
    value = arch.get(key, default)
    if not isinstance(value, str) or not value:
        raise ManifestError(f"architecture.{key} must be a file name in the bundle, got {value!r}")
    return value


def checked_tensors(
    data: bytes, name: str, expected: Mapping[str, tuple[int, ...]]
) -> dict[str, np.ndarray]:
    """`agents.nets.load_tensors`, with a header nested too deeply for the JSON parser (a
    crafted file: a real header is one flat table) refused as a WeightsError."""
    try:
        return load_tensors(data, name, expected)
    except RecursionError:
        raise WeightsError(
            f"not a safetensors file: {name}'s JSON header nests too deeply (a real header is "
            "a flat table of tensors)"
        ) from None


def bundle_file(
    files: Mapping[str, bytes], name: str, *, error: type[Exception], what: str
) -> bytes:
    """The bytes of the bundle file `name`, which the manifest names as its `what`.

    Raises:
        error: The file is missing (the message lists the files there are).
    """
    try:
        return files[name]
    except KeyError:
        present = ", ".join(sorted(files)) or "none"
        raise error(f"{what} file {name!r} is not in the bundle (files: {present})") from None


# --- mlp -----------------------------------------------------------------------------------


class MlpTeam(BaseTeam):
    """An actor MLP per robot (shared or one per robot), run in numpy.

    The weights are float32 in the bundle but the pass runs in float64 and rounds the actions
    to float32 at the end: BLAS sums a (1, n) and an (m, n) product in different orders, and in
    float32 that shows in the last bits, which the physics then amplifies. In float64 the
    difference is far below float32 resolution, so a match played in a lockstep batch takes the
    same actions as alone.
    """

    def __init__(
        self,
        name: str,
        layers: Sequence[tuple[np.ndarray, np.ndarray]],
        activation: str,
        shared: bool,
        features: str = "rsoccer",
    ) -> None:
        self.name = name
        self.activation = activation
        self.shared = shared
        self.features = check_features(features)
        self._layers = list(layers)

    @property
    def layers(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """The (weights (n, in, out), biases (n, 1, out)) of each layer, n = 1 net shared or 3."""
        return [(w.copy(), b.copy()) for w, b in self._layers]

    def reset_batch(self, seeds: Sequence[int | None]) -> None:
        """Stateless: nothing to reset."""

    def act(self, observation: TeamObservation) -> np.ndarray:
        return self._forward(np.asarray(observation.obs, dtype=np.float64)[None])[0]

    def act_batch(self, observations: Sequence[TeamObservation]) -> np.ndarray:
        if not observations:
            return np.zeros((0, *ACTION_SHAPE), dtype=np.float32)
        return self._forward(np.stack([o.obs for o in observations]).astype(np.float64))

    def _forward(self, obs: np.ndarray) -> np.ndarray:
        """(n, 3, 40) -> (n, 3, 2) in one batched pass."""
        n = obs.shape[0]
        obs = transform(obs, self.features)
        if self.shared:
            flat = obs.reshape(1, n * N_ROBOTS, obs.shape[-1])
            out = mlp_forward(flat, self._layers, self.activation)
            return out.reshape(n, N_ROBOTS, N_ACTIONS).astype(np.float32)
        out = mlp_forward(obs.transpose(1, 0, 2), self._layers, self.activation)
        return np.ascontiguousarray(out.transpose(1, 0, 2), dtype=np.float32)


def check_hidden(hidden: Any, what: str = "") -> list[int]:
    """architecture.hidden: 1 to MLP_MAX_LAYERS hidden sizes, each 1 to MLP_MAX_WIDTH."""
    if (
        not isinstance(hidden, list)
        or not 1 <= len(hidden) <= MLP_MAX_LAYERS
        or not all(type(h) is int and 1 <= h <= MLP_MAX_WIDTH for h in hidden)
    ):
        raise ManifestError(
            f"architecture.hidden must be a list of 1 to {MLP_MAX_LAYERS} integers, each 1 to "
            f"{MLP_MAX_WIDTH}{what}, got {hidden!r}"
        )
    return hidden


def _mlp_arch(manifest: Manifest) -> tuple[list[int], str, bool, str, str]:
    arch = checked_architecture(manifest, ("hidden", "activation", "shared", "weights", "features"))
    if "hidden" not in arch:
        raise ManifestError(
            "architecture.hidden is required for kind 'mlp': the hidden layer sizes, "
            f"a list of 1 to {MLP_MAX_LAYERS} integers such as [256, 256]"
        )
    hidden = check_hidden(arch["hidden"])
    activation = arch.get("activation", "relu")
    if activation not in ACTIVATIONS:
        raise ManifestError(
            f"architecture.activation must be one of {', '.join(ACTIVATIONS)}, got {activation!r}"
        )
    shared = arch.get("shared", True)
    if not isinstance(shared, bool):
        raise ManifestError(f"architecture.shared must be true or false, got {shared!r}")
    features = arch.get("features", "rsoccer")
    if features not in FEATURES:
        raise ManifestError(
            f"architecture.features must be one of {', '.join(FEATURES)}, got {features!r}"
        )
    return hidden, activation, shared, _file_name(arch, "weights", MLP_WEIGHTS), features


class MlpHandler:
    """kind = "mlp": the MADDPG/MATD3 actor form, obs (40) -> hidden -> 2 with tanh, the
    observation first widened by `architecture.features` (`agents.features`) when given."""

    kind = "mlp"

    def check(self, manifest: Manifest, files: Mapping[str, bytes]) -> None:
        self._load(manifest, files)

    def build(self, manifest: Manifest, files: Mapping[str, bytes]) -> MlpTeam:
        return self._load(manifest, files)

    def _load(self, manifest: Manifest, files: Mapping[str, bytes]) -> MlpTeam:
        hidden, activation, shared, weights, features = _mlp_arch(manifest)
        prefixes = [""] if shared else [f"robot{k}." for k in range(N_ROBOTS)]
        expected: dict[str, tuple[int, ...]] = {}
        for prefix in prefixes:
            expected |= mlp_tensor_shapes(hidden, prefix, input_size(features))
        data = bundle_file(files, weights, error=WeightsError, what="weights")
        arrays = checked_tensors(data, weights, expected)
        layers = []
        for i in range(len(hidden) + 1):
            wt = np.stack([arrays[f"{p}layers.{i}.weight"].T for p in prefixes])
            b = np.stack([arrays[f"{p}layers.{i}.bias"][None] for p in prefixes])
            layers.append((np.ascontiguousarray(wt, dtype=np.float64), b.astype(np.float64)))
        return MlpTeam(manifest.name, layers, activation, shared, features)


# --- onnx ----------------------------------------------------------------------------------

_STANDARD_DOMAINS = ("", "ai.onnx")


# operators that loop, branch or run a subgraph: a policy (a fixed feed-forward map from an
# observation to an action) needs none of them, and a Loop's trip count can make one call
# run for ever (SequenceMap maps a subgraph over a sequence, so it loops too)
CONTROL_FLOW_OPS = frozenset({"Loop", "Scan", "If", "SequenceMap"})


def _refuse_control_flow(path: str, graph: Any) -> None:
    """Refuse control-flow operators and any node carrying a subgraph (no nesting to walk)."""
    import onnx

    kinds = (onnx.AttributeProto.GRAPH, onnx.AttributeProto.GRAPHS)
    for node in graph.node:
        subgraph = any(a.type in kinds or a.HasField("g") or len(a.graphs) for a in node.attribute)
        if node.op_type in CONTROL_FLOW_OPS or subgraph:
            label = f"{node.op_type} node {node.name!r}" if node.name else f"a {node.op_type} node"
            raise OnnxModelError(
                f"{path}: {label} is control flow (Loop, Scan, If and SequenceMap, or any "
                "operator with a subgraph, are refused): export a feed-forward policy"
            )


def _tensors(graph: Any) -> list[Any]:
    out = list(graph.initializer) + [s.values for s in graph.sparse_initializer]
    for node in graph.node:
        for attr in node.attribute:
            out += ([attr.t] if attr.HasField("t") else []) + list(attr.tensors)
    return out


def _check_signature(path: str, values: Sequence[Any], what: str, width: int) -> None:
    import onnx

    if len(values) != 1:
        names = ", ".join(v.name for v in values) or "none"
        raise OnnxModelError(f"{path}: the model must have exactly one {what}, found {names}")
    value = values[0]
    tt = value.type.tensor_type
    dims = list(tt.shape.dim) if tt.HasField("shape") else None
    shape = (
        "?"
        if dims is None
        else tuple(d.dim_value if d.HasField("dim_value") else "n" for d in dims)
    )
    dtype = onnx.TensorProto.DataType.Name(tt.elem_type) if tt.elem_type else "not a tensor"
    ok_shape = dims is not None and len(dims) == 2 and dims[1].HasField("dim_value")
    if tt.elem_type != onnx.TensorProto.FLOAT or not ok_shape or dims[1].dim_value != width:
        raise OnnxModelError(
            f"{path}: the model's {what} {value.name!r} must be float32 of shape (n, {width}), "
            f"found {dtype} of shape {shape}"
        )
    if what == "input" and dims[0].HasField("dim_value"):
        raise OnnxModelError(
            f"{path}: the model's input {value.name!r} has a fixed batch size "
            f"{dims[0].dim_value}; export it with a dynamic first axis (dynamic_axes)"
        )


def _onnx_session(manifest: Manifest, files: Mapping[str, bytes]) -> tuple[Any, str]:
    """A checked onnxruntime session for the bundle's model, and its input name."""
    import onnx
    import onnxruntime as ort

    path = _file_name(checked_architecture(manifest, ("model",)), "model", ONNX_MODEL)
    data = bundle_file(files, path, error=OnnxModelError, what="ONNX model")
    try:
        model = onnx.load_model_from_string(data)
    except Exception as err:  # protobuf raises DecodeError and friends
        raise OnnxModelError(f"{path} is not an ONNX model: {err}") from None
    if not model.HasField("graph") or not model.opset_import:
        raise OnnxModelError(f"{path} is not an ONNX model: it has no graph or no opset")
    _refuse_control_flow(path, model.graph)
    for t in _tensors(model.graph):
        if t.data_location == onnx.TensorProto.EXTERNAL or len(t.external_data):
            raise OnnxModelError(
                f"{path}: tensor {t.name!r} uses external data; save the model with all "
                "weights inside the .onnx file (onnx.save(model, path, save_as_external_data="
                "False))"
            )
    custom = sorted(
        {n.domain for n in model.graph.node if n.domain not in _STANDARD_DOMAINS}
        | {o.domain for o in model.opset_import if o.domain not in _STANDARD_DOMAINS}
    )
    if custom:
        raise OnnxModelError(
            f"{path} uses custom operator domain(s) {', '.join(custom)}: only standard ONNX "
            "operators (domain '' or 'ai.onnx') are allowed"
        )
    if len(model.functions):
        raise OnnxModelError(f"{path} defines model-local functions, which are not allowed")
    initializers = {t.name for t in model.graph.initializer}
    inputs = [v for v in model.graph.input if v.name not in initializers]
    _check_signature(path, inputs, "input", OBS_SIZE)
    _check_signature(path, list(model.graph.output), "output", N_ACTIONS)
    try:
        onnx.checker.check_model(model)
    except (onnx.checker.ValidationError, ValueError) as err:
        raise OnnxModelError(f"{path} is not a valid ONNX model: {err}") from None
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    options.log_severity_level = 3
    try:
        session = ort.InferenceSession(data, options, providers=["CPUExecutionProvider"])
        name = session.get_inputs()[0].name
        outs = [
            np.asarray(session.run(None, {name: np.zeros((rows, OBS_SIZE), np.float32)})[0])
            for rows in (N_ROBOTS, 2 * N_ROBOTS)  # one match, then a batch of two
        ]
    except Exception as err:  # onnxruntime raises its own Fail/InvalidGraph/RuntimeException
        raise OnnxModelError(f"{path} cannot be run by onnxruntime: {err}") from None
    for rows, out in zip((N_ROBOTS, 2 * N_ROBOTS), outs, strict=True):
        if out.shape != (rows, N_ACTIONS) or not np.isfinite(out).all():
            raise OnnxModelError(
                f"{path} on ({rows}, {OBS_SIZE}) zeros must return finite ({rows}, {N_ACTIONS}) "
                f"actions, got shape {out.shape}"
                + ("" if np.isfinite(out).all() else " with NaN/inf")
            )
    return session, name


class OnnxTeam(BaseTeam):
    """Any (n, 40) -> (n, 2) policy, run by onnxruntime on the CPU."""

    def __init__(self, name: str, session: Any, input_name: str) -> None:
        self.name = name
        self._session = session
        self._input = input_name

    def reset_batch(self, seeds: Sequence[int | None]) -> None:
        """Stateless: nothing to reset."""

    def __deepcopy__(self, memo: dict[int, Any]) -> OnnxTeam:
        return self  # stateless, and an InferenceSession cannot be copied

    def act(self, observation: TeamObservation) -> np.ndarray:
        return self._run(np.asarray(observation.obs, dtype=np.float32)[None])[0]

    def act_batch(self, observations: Sequence[TeamObservation]) -> np.ndarray:
        if not observations:
            return np.zeros((0, *ACTION_SHAPE), dtype=np.float32)
        return self._run(np.stack([o.obs for o in observations]).astype(np.float32))

    def _run(self, obs: np.ndarray) -> np.ndarray:
        n = obs.shape[0]
        (out,) = self._session.run(None, {self._input: obs.reshape(n * N_ROBOTS, OBS_SIZE)})
        out = np.asarray(out, dtype=np.float32)
        if out.shape != (n * N_ROBOTS, N_ACTIONS):
            raise ValueError(f"ONNX policy returned shape {out.shape} for {n * N_ROBOTS} rows")
        return out.reshape(n, N_ROBOTS, N_ACTIONS)


class OnnxHandler:
    """kind = "onnx": a standard-operator ONNX graph, (n, 40) float32 -> (n, 2)."""

    kind = "onnx"

    def check(self, manifest: Manifest, files: Mapping[str, bytes]) -> None:
        _onnx_session(manifest, files)

    def build(self, manifest: Manifest, files: Mapping[str, bytes]) -> OnnxTeam:
        return OnnxTeam(manifest.name, *_onnx_session(manifest, files))


# --- scripted ------------------------------------------------------------------------------


class ScriptedHandler:
    """kind = "scripted": a built-in team by name with its parameters. Built-in teams may be
    privileged (read the world state): the code is ours."""

    kind = "scripted"

    def check(self, manifest: Manifest, files: Mapping[str, bytes]) -> None:
        self.build(manifest, files)

    def build(self, manifest: Manifest, files: Mapping[str, bytes]) -> Team:
        arch = checked_architecture(manifest, ("team", "params"))
        team, params = arch.get("team"), arch.get("params", {})
        if not isinstance(team, str) or team not in BUILTINS:
            raise ManifestError(
                f"architecture.team must name a built-in team, one of "
                f"{', '.join(sorted(BUILTINS))}; got {team!r}"
            )
        if not isinstance(params, dict):
            raise ManifestError(f"architecture.params must be a table, got {params!r}")
        try:
            return make_builtin(team, params)
        except ValueError as err:
            raise ManifestError(f"architecture.params: {err}") from None
        except (TypeError, ArithmeticError) as err:  # float(10**400) is an OverflowError
            raise ManifestError(f"architecture.params: {type(err).__name__}: {err}") from None


register_kind("mlp", MlpHandler())
register_kind("onnx", OnnxHandler())
register_kind("scripted", ScriptedHandler())
