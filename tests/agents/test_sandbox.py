"""The validation sandbox (agents.sandbox) and the tournament workers' memory limit: a model
that loops, computes or allocates without end is refused within the limits, while this
process stays free; the real bundles pass with the default limits."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path

import onnx
import pytest
from hostile_models import alloc_model, busy_model, loop_model, onnx_bundle

from agents.bundle import load_bundle, pack_bundle
from agents.manifest import ManifestError, OnnxModelError, SandboxLimitError
from agents.registry import SHIPPED_DIR
from agents.sandbox import SandboxLimits, scrub_paths, validate_in_sandbox
from league.settings import Settings

SHIPPED = sorted(p.name for p in SHIPPED_DIR.iterdir() if (p / "agent.toml").is_file())
DEFAULTS = Settings()
DEFAULT_LIMITS = SandboxLimits(DEFAULTS.sandbox_cpu_s, DEFAULTS.sandbox_wall_s,
                               DEFAULTS.sandbox_memory_mib)  # fmt: skip


class Ticker:
    """A thread of this process counting 10 ms ticks: the largest gap between two shows
    whether the sandbox's wait held the GIL."""

    def __init__(self) -> None:
        self.gaps: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        last = time.monotonic()
        while not self._stop.wait(0.01):
            now = time.monotonic()
            self.gaps.append(now - last)
            last = now

    def __enter__(self) -> Ticker:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


@pytest.mark.parametrize("name", SHIPPED)
def test_the_shipped_bundles_pass_the_sandbox_with_the_default_limits(tmp_path, name):
    zipped = pack_bundle(SHIPPED_DIR / name, tmp_path / f"{name}.zip")
    bundle = validate_in_sandbox(zipped.source.read_bytes(), limits=DEFAULT_LIMITS)
    assert (bundle.manifest.name, bundle.sha256) == (zipped.manifest.name, zipped.sha256)
    assert bundle.source == Path("upload.zip")


def test_an_onnx_loop_of_2_to_the_62_iterations_is_refused_at_once():
    started = time.monotonic()
    with pytest.raises(OnnxModelError, match="Loop node is control flow"):
        validate_in_sandbox(onnx_bundle(loop_model()), limits=DEFAULT_LIMITS)
    assert time.monotonic() - started < DEFAULTS.sandbox_wall_s


@pytest.mark.parametrize("op", ["Loop", "Scan", "If", "SequenceMap"])
def test_every_control_flow_operator_is_refused_by_the_static_checks(tmp_path, op):
    model = onnx.load_model_from_string(loop_model(3))
    if op != "Loop":  # the same graph with the node renamed: refused by its type alone
        next(n for n in model.graph.node if n.op_type == "Loop").op_type = op
    (tmp_path / "agent.toml").write_bytes(
        b'name = "c"\nversion = "1"\nauthor = "t"\nkind = "onnx"\n'
    )
    (tmp_path / "policy.onnx").write_bytes(model.SerializeToString())
    with pytest.raises(OnnxModelError, match=f"{op} node is control flow"):
        load_bundle(tmp_path)


def test_a_model_over_the_cpu_limit_is_stopped_and_this_process_stays_free():
    limits = SandboxLimits(cpu_s=2, wall_s=60, memory_mib=1024)  # ~1 s of CPU per call
    started = time.monotonic()
    with Ticker() as ticker, pytest.raises(SandboxLimitError) as refused:
        validate_in_sandbox(onnx_bundle(busy_model()), limits=limits)
    assert str(refused.value) == "the model used more than 2 s of CPU in its smoke run"
    assert time.monotonic() - started < limits.wall_s
    assert max(ticker.gaps) < 1.0  # the wait held neither the GIL nor this thread


def test_a_model_allocating_4_gib_per_call_is_refused_at_the_memory_limit():
    limits = SandboxLimits(cpu_s=20, wall_s=60, memory_mib=1024)
    with Ticker() as ticker, pytest.raises(SandboxLimitError) as refused:
        validate_in_sandbox(onnx_bundle(alloc_model(4)), limits=limits)
    assert str(refused.value) == "the model used more than 1024 MiB in its smoke run"
    assert max(ticker.gaps) < 1.0


def test_a_validation_past_the_wall_clock_limit_is_killed():
    limits = SandboxLimits(cpu_s=600, wall_s=2, memory_mib=1024)
    started = time.monotonic()
    with pytest.raises(SandboxLimitError, match="did not finish within 2 s"):
        validate_in_sandbox(onnx_bundle(busy_model()), limits=limits)
    assert time.monotonic() - started < 30  # killed at 2 s; the rest is a slow machine's


def test_the_archive_and_manifest_are_refused_before_a_child_starts():
    toml = b'name = "x"\nversion = "1"\nauthor = "a\\u202eb"\nkind = "onnx"\n'
    with pytest.raises(ManifestError, match="U[+]202E"):
        validate_in_sandbox(onnx_bundle(b"", toml), limits=DEFAULT_LIMITS)


def test_scrub_paths_keeps_only_the_last_component():
    text = "/srv/vsss/data/bundles/.upload-x1.zip: entry 'a': bad; /onnxruntime_src/core/a.cc:360"
    assert scrub_paths(text) == ".upload-x1.zip: entry 'a': bad; a.cc:360"
    assert scrub_paths("use '/' between parts, (n, 40) and 1/2") == (
        "use '/' between parts, (n, 40) and 1/2"
    )


def test_limit_address_space_makes_a_large_allocation_fail():
    code = (
        "from agents.sandbox import limit_address_space; limit_address_space(512)\n"
        "import numpy as np\n"
        "try:\n    np.ones(2**31, np.uint8)\nexcept MemoryError:\n    print('refused')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "refused"


def test_a_worker_over_its_memory_limit_fails_the_match_not_the_pool(tmp_path, monkeypatch):
    from agents.bundle import content_hash, read_bundle_files
    from arena.config import ArenaConfig
    from league.executors import LocalExecutor
    from league.jobs import AgentSpec, MatchJob

    # a bundle registered without validation (as the command line may), never run in a sandbox
    bundle = tmp_path / "hog"
    bundle.mkdir()
    (bundle / "agent.toml").write_bytes(
        b'name = "hog"\nversion = "1"\nauthor = "t"\nkind = "onnx"\n'
    )
    (bundle / "policy.onnx").write_bytes(alloc_model(4))
    hog = AgentSpec(1, "hog", str(bundle), content_hash(read_bundle_files(bundle)))
    arena = ArenaConfig(match_steps=10).to_dict()
    monkeypatch.setenv("VSSS_WORKER_MEMORY_MIB", "1024")  # the spawned worker reads it
    executor = LocalExecutor(1, time_limit=lambda jobs: 120.0)
    try:
        batches = [
            [MatchJob(1, hog, AgentSpec(2, "still", "still"), 1, arena)],
            [
                MatchJob(
                    2, AgentSpec(3, "random", "random"), AgentSpec(2, "still", "still"), 2, arena
                )
            ],
        ]
        results = list(executor.run(iter(batches)))
        pids = executor.pids
        again = list(executor.run(iter(batches[1:])))
        assert executor.pids == pids  # the same worker played on
    finally:
        executor.close()
    (failed,), (played,) = results
    assert failed.failed and "Failed to allocate memory" in failed.error
    assert not played.failed and played.steps == 10
    assert not again[0][0].failed
