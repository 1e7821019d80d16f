"""Per-kind bundle checks and teams (agents.kinds, agents.phrl.bundle) and the kind registry,
on files built in memory."""

from __future__ import annotations

import pickle
from typing import Any

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper
from safetensors.numpy import save

import agents.bundle  # noqa: F401  (imports, so registers, every kind)
from agents.base import StillTeam, TeamObservation
from agents.kind_registry import get_handler, register_kind, registered_kinds
from agents.kinds import MlpTeam, OnnxTeam
from agents.manifest import (
    KINDS,
    BundleError,
    Manifest,
    ManifestError,
    OnnxModelError,
    UnsupportedKindError,
    WeightsError,
)
from agents.registry import BUILTINS

HIDDEN = [8, 6]


def manifest(kind: str, **architecture: Any) -> Manifest:
    return Manifest(name="t", version="1", author="tests", kind=kind, architecture=architecture)


def mlp_tensors(hidden: list[int], prefix: str = "", seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    sizes = [40, *hidden, 2]
    out = {}
    for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        out[f"{prefix}layers.{i}.weight"] = rng.normal(0, 0.5, (n_out, n_in)).astype(np.float32)
        out[f"{prefix}layers.{i}.bias"] = rng.normal(0, 0.1, n_out).astype(np.float32)
    return out


def per_robot_tensors(hidden: list[int]) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for k in range(3):
        out |= mlp_tensors(hidden, f"robot{k}.", seed=k + 1)
    return out


def hand_forward(tensors: dict[str, np.ndarray], x: np.ndarray, act: str, prefix="") -> np.ndarray:
    n_layers = len([k for k in tensors if k.startswith(prefix) and k.endswith(".weight")])
    h = x.astype(np.float64)
    for i in range(n_layers):
        h = h @ tensors[f"{prefix}layers.{i}.weight"].T + tensors[f"{prefix}layers.{i}.bias"]
        if i < n_layers - 1:
            h = np.maximum(h, 0) if act == "relu" else np.tanh(h)
    return np.tanh(h)


def observations(n: int, seed: int = 0) -> list[TeamObservation]:
    rng = np.random.default_rng(seed)
    return [
        TeamObservation(side="blue", step=i, obs=rng.uniform(-1.2, 1.2, (3, 40)).astype(np.float32))
        for i in range(n)
    ]


def check_mlp(files: dict[str, bytes], **arch: Any) -> None:
    get_handler("mlp").check(manifest("mlp", **({"hidden": HIDDEN} | arch)), files)


# --- mlp -----------------------------------------------------------------------------------


@pytest.mark.parametrize("activation", ["relu", "tanh"])
def test_shared_mlp_matches_a_hand_forward_pass(activation: str) -> None:
    tensors = mlp_tensors(HIDDEN)
    m = manifest("mlp", hidden=HIDDEN, activation=activation)
    files = {"actor.safetensors": save(tensors)}
    get_handler("mlp").check(m, files)
    team = get_handler("mlp").build(m, files)
    assert isinstance(team, MlpTeam) and team.name == "t" and not team.privileged
    obs = observations(1)[0]
    actions = team.act(obs)
    assert actions.shape == (3, 2) and actions.dtype == np.float32
    np.testing.assert_allclose(actions, hand_forward(tensors, obs.obs, activation), atol=1e-5)


def test_per_robot_mlp_uses_each_robots_weights() -> None:
    tensors = per_robot_tensors(HIDDEN)
    m = manifest("mlp", hidden=HIDDEN, shared=False, weights="w.safetensors")
    team = get_handler("mlp").build(m, {"w.safetensors": save(tensors)})
    obs = observations(1)[0]
    actions = team.act(obs)
    for k in range(3):
        expected = hand_forward(tensors, obs.obs[k : k + 1], "relu", f"robot{k}.")[0]
        np.testing.assert_allclose(actions[k], expected, atol=1e-5)


@pytest.mark.parametrize("shared", [True, False])
def test_mlp_act_batch_equals_stacked_act(shared: bool) -> None:
    tensors = mlp_tensors(HIDDEN) if shared else per_robot_tensors(HIDDEN)
    team = get_handler("mlp").build(
        manifest("mlp", hidden=HIDDEN, shared=shared), {"actor.safetensors": save(tensors)}
    )
    obs = observations(5)
    team.reset_batch([1, 2, 3, 4, 5])
    batch = team.act_batch(obs)
    assert batch.shape == (5, 3, 2) and batch.dtype == np.float32
    np.testing.assert_allclose(batch, np.stack([team.act(o) for o in obs]), atol=1e-6)
    assert team.act_batch([]).shape == (0, 3, 2)


def test_pickle_disguised_as_safetensors_is_rejected_unread(monkeypatch) -> None:
    class Boom:
        def __reduce__(self):
            return (pytest.fail, ("the check unpickled the weights",))

    payload = pickle.dumps({"layers.0.weight": Boom()})
    monkeypatch.setattr(pickle, "loads", lambda *a, **k: pytest.fail("pickle.loads called"))
    with pytest.raises(WeightsError, match="not a safetensors file"):
        check_mlp({"actor.safetensors": payload})


@pytest.mark.parametrize(
    "data",
    [
        np.random.default_rng(3).bytes(4096),
        b"\x05",
        (20).to_bytes(8, "little") + b"this is not json!!!!",
    ],
    ids=["random", "tiny", "non-json-header"],
)
def test_random_bytes_are_not_safetensors(data: bytes) -> None:
    with pytest.raises(WeightsError, match="not a safetensors file"):
        check_mlp({"actor.safetensors": data})


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_weights_are_rejected(bad: float) -> None:
    tensors = mlp_tensors(HIDDEN)
    tensors["layers.1.weight"][2, 3] = bad
    with pytest.raises(WeightsError, match=r"layers\.1\.weight holds 1 NaN or infinite"):
        check_mlp({"actor.safetensors": save(tensors)})


def test_wrong_shape_names_tensor_expected_and_found() -> None:
    tensors = mlp_tensors(HIDDEN)
    tensors["layers.0.weight"] = np.zeros((8, 39), dtype=np.float32)
    with pytest.raises(WeightsError, match=r"layers\.0\.weight must have shape \(8, 40\), found"):
        check_mlp({"actor.safetensors": save(tensors)})


def test_extra_and_missing_tensors_are_named() -> None:
    tensors = mlp_tensors(HIDDEN)
    tensors["critic.weight"] = np.zeros(3, dtype=np.float32)
    with pytest.raises(WeightsError, match=r"unexpected critic\.weight"):
        check_mlp({"actor.safetensors": save(tensors)})
    del tensors["critic.weight"], tensors["layers.2.bias"]
    with pytest.raises(WeightsError, match=r"missing layers\.2\.bias"):
        check_mlp({"actor.safetensors": save(tensors)})
    # shared weights under a per-robot architecture: every name is wrong
    with pytest.raises(WeightsError, match=r"missing robot0\.layers\.0\.bias.*unexpected layers"):
        check_mlp({"actor.safetensors": save(mlp_tensors(HIDDEN))}, shared=False)


def test_float64_weights_are_rejected() -> None:
    tensors = mlp_tensors(HIDDEN)
    tensors["layers.0.bias"] = tensors["layers.0.bias"].astype(np.float64)
    with pytest.raises(WeightsError, match=r"layers\.0\.bias must be float32 \(F32\), found F64"):
        check_mlp({"actor.safetensors": save(tensors)})


def test_missing_weights_file() -> None:
    with pytest.raises(WeightsError, match="'actor.safetensors' is not in the bundle"):
        check_mlp({"other.bin": b""})


@pytest.mark.parametrize(
    ("arch", "fragment"),
    [
        ({"hidden": []}, "architecture.hidden must be a list of 1 to 4 integers"),
        ({"hidden": [8, 0]}, "architecture.hidden must be a list"),
        ({"hidden": [2000]}, "each 1 to 1024"),
        ({"hidden": [1, 2, 3, 4, 5]}, "1 to 4 integers"),
        ({"hidden": [8.0]}, "architecture.hidden"),
        ({"hidden": [True]}, "architecture.hidden"),
        ({}, "architecture.hidden is required"),
        ({"hidden": [8], "activation": "gelu"}, "activation must be one of relu, tanh"),
        ({"hidden": [8], "shared": "yes"}, "shared must be true or false"),
        ({"hidden": [8], "weights": 3}, "architecture.weights must be a file name"),
        ({"hidden": [8], "dropout": 0.1}, "unknown key(s) dropout for kind 'mlp'"),
    ],
)
def test_bad_mlp_architecture(arch: dict[str, Any], fragment: str) -> None:
    files = {"actor.safetensors": save(mlp_tensors([8]))}
    with pytest.raises(ManifestError) as err:
        get_handler("mlp").check(manifest("mlp", **arch), files)
    assert fragment in str(err.value)


# --- onnx ----------------------------------------------------------------------------------


def onnx_model(
    n_in: int = 40,
    n_out: int = 2,
    *,
    in_type: int = TensorProto.FLOAT,
    domain: str = "",
    extra_input: bool = False,
    batch: str | int = "n",
) -> tuple[onnx.ModelProto, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    w = rng.normal(0, 0.3, (n_in, n_out)).astype(np.float32)
    b = rng.normal(0, 0.1, n_out).astype(np.float32)
    inputs = [helper.make_tensor_value_info("obs", in_type, [batch, n_in])]
    if extra_input:
        inputs.append(helper.make_tensor_value_info("hidden", TensorProto.FLOAT, ["n", 4]))
    nodes = [
        helper.make_node("Gemm", ["obs", "W", "B"], ["z"]),
        helper.make_node("Tanh", ["z"], ["actions"], domain=domain),
    ]
    graph = helper.make_graph(
        nodes,
        "policy",
        inputs,
        [helper.make_tensor_value_info("actions", TensorProto.FLOAT, ["n", n_out])],
        [numpy_helper.from_array(w, "W"), numpy_helper.from_array(b, "B")],
    )
    opsets = [helper.make_opsetid("", 17)]
    if domain:
        opsets.append(helper.make_opsetid(domain, 1))
    model = helper.make_model(graph, opset_imports=opsets, ir_version=8)
    return model, w, b


def check_onnx(model: onnx.ModelProto | bytes, **arch: Any) -> None:
    data = model if isinstance(model, bytes) else model.SerializeToString()
    name = arch.get("model", "policy.onnx")
    get_handler("onnx").check(manifest("onnx", **arch), {name: data})


def test_valid_onnx_model_passes_and_runs() -> None:
    model, w, b = onnx_model()
    files = {"net.onnx": model.SerializeToString()}
    m = manifest("onnx", model="net.onnx")
    get_handler("onnx").check(m, files)
    team = get_handler("onnx").build(m, files)
    assert isinstance(team, OnnxTeam) and team.name == "t"
    obs = observations(4)
    for o in obs:
        np.testing.assert_allclose(team.act(o), np.tanh(o.obs @ w + b), atol=1e-5)
    team.reset_batch([None] * 4)
    batch = team.act_batch(obs)
    assert batch.shape == (4, 3, 2) and batch.dtype == np.float32
    np.testing.assert_allclose(batch, np.stack([team.act(o) for o in obs]), atol=1e-6)


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"n_in": 39}, "input 'obs' must be float32 of shape (n, 40), found FLOAT of shape"),
        ({"n_out": 3}, "output 'actions' must be float32 of shape (n, 2)"),
        ({"in_type": TensorProto.INT64}, "must be float32 of shape (n, 40), found INT64"),
        ({"extra_input": True}, "exactly one input, found obs, hidden"),
        ({"domain": "com.example"}, "custom operator domain(s) com.example"),
        ({"batch": 3}, "fixed batch size 3; export it with a dynamic first axis"),
    ],
)
def test_bad_onnx_models_are_rejected(kwargs: dict[str, Any], fragment: str) -> None:
    model, _, _ = onnx_model(**kwargs)
    with pytest.raises(OnnxModelError) as err:
        check_onnx(model)
    assert fragment in str(err.value)


def test_onnx_external_data_is_rejected() -> None:
    model, _, _ = onnx_model()
    weight = model.graph.initializer[0]
    weight.ClearField("raw_data")
    weight.data_location = TensorProto.EXTERNAL
    entry = weight.external_data.add()
    entry.key, entry.value = "location", "../../etc/passwd"
    with pytest.raises(OnnxModelError, match="tensor 'W' uses external data"):
        check_onnx(model)


def test_onnx_local_functions_are_rejected() -> None:
    model, _, _ = onnx_model()
    model.functions.append(
        helper.make_function(
            "local",
            "F",
            ["x"],
            ["y"],
            [helper.make_node("Neg", ["x"], ["y"])],
            [helper.make_opsetid("", 17)],
        )
    )
    with pytest.raises(OnnxModelError, match="model-local functions"):
        check_onnx(model)


@pytest.mark.parametrize(
    "data", [b"garbage \x00\xff bytes", np.random.default_rng(1).bytes(2048), b""]
)
def test_onnx_garbage_bytes(data: bytes) -> None:
    with pytest.raises(OnnxModelError):
        check_onnx(data)


def test_onnx_missing_model_file() -> None:
    with pytest.raises(OnnxModelError, match="'policy.onnx' is not in the bundle"):
        get_handler("onnx").check(manifest("onnx"), {})


def test_onnx_model_returning_nan_is_rejected() -> None:
    model, _, _ = onnx_model()
    model.graph.initializer[1].CopyFrom(
        numpy_helper.from_array(np.full(2, np.nan, dtype=np.float32), "B")
    )
    with pytest.raises(OnnxModelError, match=r"must return finite \(3, 2\) actions.*NaN"):
        check_onnx(model)


def test_onnx_unknown_architecture_key() -> None:
    model, _, _ = onnx_model()
    with pytest.raises(ManifestError, match="unknown key"):
        check_onnx(model, opset=17)


# --- scripted, phrl, lookup ----------------------------------------------------------------


def test_scripted_builds_a_builtin() -> None:
    m = manifest("scripted", team="still")
    get_handler("scripted").check(m, {})
    assert isinstance(get_handler("scripted").build(m, {}), StillTeam)


def test_scripted_unknown_team_lists_the_builtins() -> None:
    known = ", ".join(sorted(BUILTINS))
    with pytest.raises(ManifestError, match=f"one of {known}; got 'messi'"):
        get_handler("scripted").check(manifest("scripted", team="messi"), {})
    with pytest.raises(ManifestError, match="must name a built-in team"):
        get_handler("scripted").check(manifest("scripted"), {})


def test_scripted_bad_params() -> None:
    with pytest.raises(ManifestError, match="bad parameters for built-in team 'still'"):
        get_handler("scripted").check(manifest("scripted", team="still", params={"x": 1}), {})
    with pytest.raises(ManifestError, match="params must be a table"):
        get_handler("scripted").check(manifest("scripted", team="still", params=[1]), {})


def test_phrl_without_its_architecture_is_a_clear_error() -> None:
    for call in (get_handler("phrl").check, get_handler("phrl").build):
        with pytest.raises(ManifestError, match="architecture.hidden must be a list"):
            call(manifest("phrl"), {})


def test_get_handler() -> None:
    assert set(registered_kinds()) == {"mlp", "onnx", "scripted", "phrl"} == set(KINDS)
    assert all(get_handler(k).kind == k for k in registered_kinds())
    with pytest.raises(ManifestError, match="unknown bundle kind 'lua'"):
        get_handler("lua")
    assert issubclass(UnsupportedKindError, BundleError)


def test_register_kind_refuses_a_clash_unless_replacing() -> None:
    mlp = get_handler("mlp")

    class Other:
        kind = "mlp"

        def check(self, manifest: Manifest, files: dict[str, bytes]) -> None:
            pass

        def build(self, manifest: Manifest, files: dict[str, bytes]) -> StillTeam:
            return StillTeam()

    register_kind("mlp", mlp)  # the same handler again is a no-op
    with pytest.raises(ValueError, match="kind 'mlp' already has a handler, MlpHandler"):
        register_kind("mlp", Other())
    with pytest.raises(ValueError, match="a handler for kind 'mlp' registered as 'onnx'"):
        register_kind("onnx", Other())
    with pytest.raises(ValueError, match="cannot register kind 'lua'"):
        register_kind("lua", Other())
    other = Other()
    try:
        register_kind("mlp", other, replace=True)
        assert get_handler("mlp") is other
    finally:
        register_kind("mlp", mlp, replace=True)
    assert get_handler("mlp") is mlp


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"wall_window_steps": 2.5}, "whole number of steps, got 2.5"),
        ({"wall_window_steps": True}, "whole number of steps, got True"),
        ({"wall_window_steps": -1}, "from 0 to 100000, got -1"),
        ({"wall_window_steps": 10**9}, "from 0 to 100000"),
        ({"switch_margin_m": "far"}, "could not convert string to float"),
    ],
)
def test_scripted_tuning_params_are_checked(params: dict, message: str) -> None:
    """The scripted team's tuning reaches its compiled kernel as floats: a window past any
    match, or a fraction of a step, would play nonsense there, so the bundle is refused with a
    clear error (the manifest itself refuses NaN, infinities and huge integers)."""
    with pytest.raises(ManifestError, match=message):
        get_handler("scripted").check(manifest("scripted", team="scripted", params=params), {})
    ok = {"switch_margin_m": 0.2, "wall_window_steps": 0, "wall_push_max_x_m": -10.0}
    team = get_handler("scripted").build(manifest("scripted", team="scripted", params=ok), {})
    assert team.tuning.tolist() == [0.2, 0.0, -10.0]


def test_the_scripted_team_refuses_non_finite_tuning_from_code() -> None:
    from agents.scripted import ScriptedTeam

    with pytest.raises(ValueError, match="must be finite"):
        ScriptedTeam(float("nan"))
    with pytest.raises(ValueError, match="must be finite"):
        ScriptedTeam(wall_push_max_x_m=float("-inf"))
