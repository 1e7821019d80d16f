"""The hostile-bundle corpus, end to end: each case written as a real bundle (directory and
.zip) and rejected by `load_bundle` with its own error type and a message that says why."""

from __future__ import annotations

import io
import pickle
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import onnx
import pytest
from hostile_models import loop_model
from onnx import TensorProto, helper
from safetensors.numpy import save

from agents.bundle import load_bundle
from agents.kinds import ScriptedHandler
from agents.manifest import ArchiveError, Manifest, ManifestError, OnnxModelError, WeightsError
from agents.nets import mlp_tensor_shapes

MLP_TOML = (
    b'name = "hostile"\nversion = "1.0.0"\nauthor = "tests"\nkind = "mlp"\n'
    b"[architecture]\nhidden = [8]\n"
)
ONNX_TOML = MLP_TOML.replace(b'"mlp"', b'"onnx"').replace(b"hidden = [8]\n", b"")
SCRIPTED_TOML = (
    b'name = "hostile"\nversion = "1.0.0"\nauthor = "tests"\nkind = "scripted"\n'
    b'[architecture]\nteam = "scripted"\n'
)


def mlp_weights(**changes: np.ndarray | None) -> bytes:
    tensors = {
        name: np.random.default_rng(0).standard_normal(shape).astype(np.float32)
        for name, shape in mlp_tensor_shapes([8]).items()
    }
    for name, value in changes.items():
        if value is None:
            del tensors[name]
        else:
            tensors[name] = value
    return save(tensors)


def onnx_policy(width_in: int = 40, width_out: int = 2) -> bytes:
    w = helper.make_tensor(
        "w", TensorProto.FLOAT, [width_in, width_out], [0.01] * (width_in * width_out)
    )
    graph = helper.make_graph(
        [helper.make_node("MatMul", ["obs", "w"], ["z"]), helper.make_node("Tanh", ["z"], ["act"])],
        "policy",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["n", width_in])],
        [helper.make_tensor_value_info("act", TensorProto.FLOAT, ["n", width_out])],
        [w],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    return model.SerializeToString()


def zip_of(members: dict[str, bytes], *, symlink: str | None = None) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in members.items():
            info = zipfile.ZipInfo(name)
            info.compress_type = zipfile.ZIP_DEFLATED
            if name == symlink:
                info.external_attr = 0o120777 << 16
            zf.writestr(info, data)
    return buf.getvalue()


# name -> (files of the bundle, error type, message fragment)
CORPUS: dict[str, tuple[dict[str, bytes], type[Exception], str]] = {
    "pickle disguised as safetensors": (
        {"agent.toml": MLP_TOML, "actor.safetensors": pickle.dumps({"layers.0.weight": [1.0]})},
        WeightsError,
        "not a safetensors file",
    ),
    "NaN weights": (
        {
            "agent.toml": MLP_TOML,
            "actor.safetensors": mlp_weights(**{"layers.0.bias": np.full(8, np.nan, np.float32)}),
        },
        WeightsError,
        "NaN or infinite",
    ),
    "wrong shape": (
        {
            "agent.toml": MLP_TOML,
            "actor.safetensors": mlp_weights(**{"layers.0.weight": np.zeros((8, 39), np.float32)}),
        },
        WeightsError,
        "must have shape",
    ),
    "extra tensor": (
        {"agent.toml": MLP_TOML, "actor.safetensors": mlp_weights(extra=np.zeros(3, np.float32))},
        WeightsError,
        "extra",
    ),
    "missing tensor": (
        {"agent.toml": MLP_TOML, "actor.safetensors": mlp_weights(**{"layers.1.bias": None})},
        WeightsError,
        "missing",
    ),
    "oversized manifest": (
        # random hex in a comment: too big, yet not compressible enough to trip the ratio cap
        {"agent.toml": MLP_TOML + b"# " + np.random.default_rng(1).bytes(40_000).hex().encode()},
        ManifestError,
        "the limit is",
    ),
    "unknown kind": (
        {"agent.toml": MLP_TOML.replace(b'"mlp"', b'"lisp"')},
        ManifestError,
        "kind",
    ),
    "onnx with the wrong input": (
        {"agent.toml": ONNX_TOML, "policy.onnx": onnx_policy(width_in=39)},
        OnnxModelError,
        "float32 of shape (n, 40)",
    ),
    "onnx with the wrong output": (
        {"agent.toml": ONNX_TOML, "policy.onnx": onnx_policy(width_out=3)},
        OnnxModelError,
        "float32 of shape (n, 2)",
    ),
    "path traversal": (
        {"agent.toml": MLP_TOML, "../evil.txt": b"x"},
        ArchiveError,
        "path traversal",
    ),
    "absolute path": ({"agent.toml": MLP_TOML, "/etc/passwd": b"x"}, ArchiveError, "absolute path"),
    # crafted to break a parser (each was a RecursionError or an OverflowError)
    "deeply nested TOML": (
        {"agent.toml": MLP_TOML + b"[training]\nx = " + b"[" * 2000 + b"]" * 2000},
        ManifestError,
        "too deeply",
    ),
    "a 400-digit scripted parameter": (
        {"agent.toml": SCRIPTED_TOML + b"[architecture.params]\nswitch_margin_m = " + b"9" * 400},
        ManifestError,
        "400-digit integer",
    ),
    "a bidi override in the author": (
        {"agent.toml": MLP_TOML.replace(b'"tests"', b'"tests\\u202e"')},
        ManifestError,
        "U+202E",
    ),
    "onnx with a Loop of 2^62 iterations": (
        {"agent.toml": ONNX_TOML, "policy.onnx": loop_model()},
        OnnxModelError,
        "Loop node is control flow",
    ),
}


@pytest.mark.parametrize("case", sorted(CORPUS))
def test_hostile_zip_is_rejected(tmp_path: Path, case: str) -> None:
    files, error, fragment = CORPUS[case]
    path = tmp_path / "bundle.zip"
    path.write_bytes(zip_of(files))
    with pytest.raises(error) as caught:
        load_bundle(path)
    assert fragment in str(caught.value)


@pytest.mark.parametrize(
    "case", sorted(c for c, (files, _, _) in CORPUS.items() if all("/" not in n for n in files))
)
def test_hostile_directory_is_rejected(tmp_path: Path, case: str) -> None:
    files, error, fragment = CORPUS[case]
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
    with pytest.raises(error) as caught:
        load_bundle(tmp_path)
    assert fragment in str(caught.value)


@pytest.mark.parametrize(
    ("make", "fragment"),
    [
        (lambda tmp: zip_of({"agent.toml": MLP_TOML, "link": b"/etc"}, symlink="link"), "symlink"),
        (lambda tmp: zip_of({"agent.toml": MLP_TOML, "zeros.bin": bytes(20_000_000)}), "ratio"),
    ],
    ids=["symlink", "zip bomb"],
)
def test_hostile_archives(tmp_path: Path, make: Callable, fragment: str) -> None:
    path = tmp_path / "bundle.zip"
    path.write_bytes(make(tmp_path))
    with pytest.raises(ArchiveError, match=fragment):
        load_bundle(path)


def test_the_valid_versions_of_the_corpus_load(tmp_path: Path) -> None:
    # the corpus is hostile only where it says so: the same bundles, unbroken, load
    for toml, name, data in (
        (MLP_TOML, "actor.safetensors", mlp_weights()),
        (ONNX_TOML, "policy.onnx", onnx_policy()),
    ):
        path = tmp_path / f"{name}.zip"
        path.write_bytes(zip_of({"agent.toml": toml, name: data}))
        assert load_bundle(path).manifest.name == "hostile"
    assert onnx.load_model_from_string(onnx_policy()).graph.input[0].name == "obs"


def test_a_deeply_nested_safetensors_header_is_a_weights_error(tmp_path: Path) -> None:
    header = b"[" * 400_000 + b"]" * 400_000  # within the 1 MiB header limit
    weights = len(header).to_bytes(8, "little") + header
    (tmp_path / "dir").mkdir()
    (tmp_path / "dir" / "agent.toml").write_bytes(MLP_TOML)
    (tmp_path / "dir" / "actor.safetensors").write_bytes(weights)
    stored = tmp_path / "stored.zip"  # not deflated, so the compression-ratio cap lets it by
    with zipfile.ZipFile(stored, "w", zipfile.ZIP_STORED) as zf:
        zf.writestr("agent.toml", MLP_TOML)
        zf.writestr("actor.safetensors", weights)
    for path in (tmp_path / "dir", stored):
        with pytest.raises(WeightsError, match="JSON header nests too deeply"):
            load_bundle(path)


def test_the_scripted_handler_refuses_a_parameter_that_overflows() -> None:
    # past the manifest's own checks (a Manifest built in code): float(10**400) overflows
    manifest = Manifest.model_construct(
        name="hostile", version="1", author="t", description="", kind="scripted",
        obs_spec="vsss_3v3_v0", training={},
        architecture={"team": "scripted", "params": {"switch_margin_m": 10**400}},
    )  # fmt: skip
    with pytest.raises(ManifestError, match="OverflowError"):
        ScriptedHandler().check(manifest, {})
