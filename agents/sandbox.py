"""Validate an uploaded bundle in a separate process under hard limits.

An uploaded model must not run in the web server's process: a graph can loop for ever or
allocate gigabytes per call, and a thread stuck in native code can be neither interrupted nor
given back. `validate_in_sandbox` starts one fresh child per validation (`python -I -c ...`
through subprocess, not a fork of a threaded server), hands it the bundle's bytes on stdin and
waits, without holding the GIL, for one JSON line on stdout. The child, before it imports
anything heavy, limits its own address space (RLIMIT_AS), CPU time (RLIMIT_CPU: SIGXCPU at the
limit, SIGKILL a second later), file writes (RLIMIT_FSIZE 0: it writes nothing) and core dumps;
numpy's and onnxruntime's thread pools are capped at one thread (and the CPU limit counts every
thread the child has). The parent kills it at the wall-clock limit. A bundle that hits a limit
is a `SandboxLimitError` ("the model used more than N s of CPU in its smoke run"); any other
refusal is the `BundleError` the checks raised, its message with no path on this machine.

`limit_address_space` is the same address-space limit, for the tournament worker processes.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import os
import re
import resource
import signal
import subprocess
import sys
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from agents.bundle import Bundle

log = logging.getLogger(__name__)

MAX_PARALLEL = 2  # validations at once in one server process; more wait for a slot
THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS")
_KILL_GRACE_S = 2.0  # SIGKILL this long after SIGXCPU, for a child that ignores it
_STDERR_TAIL = 2000
_ROOT = str(Path(__file__).resolve().parent.parent)  # the directory holding `agents`
# what an allocation that failed under RLIMIT_AS looks like once native code reports it
_OUT_OF_MEMORY = ("Failed to allocate memory", "bad_alloc", "Cannot allocate memory")
# an absolute path in a message (a temporary file, a library's source file); its last part stays
_ABS_PATH = re.compile(r"(?<![\w.~-])(?:/[^\s/'\"()\[\]{}:,;]+)+/")
# the child: isolated mode (no PYTHON* variables, no user site, not the current directory
# first on sys.path), then this package, imported by its own path
_BOOT = "import sys; sys.path.insert(0, sys.argv[1]); import agents.sandbox as s; s.child_main()"

# one process-wide pool of slots: each child may take `memory_mib`, so their number is capped
_SLOTS = threading.BoundedSemaphore(MAX_PARALLEL)


@dataclasses.dataclass(frozen=True, slots=True)
class SandboxLimits:
    """What one validation may use: CPU seconds, wall-clock seconds, address space (MiB)."""

    cpu_s: float = 20.0
    wall_s: float = 60.0
    memory_mib: int = 2048

    def __post_init__(self) -> None:
        if not (self.cpu_s > 0 and self.wall_s > 0 and self.memory_mib > 0):
            raise ValueError(f"sandbox limits must be positive, got {self}")


class SandboxUnavailable(RuntimeError):
    """The sandbox could not give a verdict for reasons that are not the bundle's: every slot
    stayed busy, or the child could not start (the web service answers 503)."""


def scrub_paths(text: str) -> str:
    """`text` with every absolute path cut to its last component: a message for a client must
    not reveal where things live on this machine."""
    return _ABS_PATH.sub("", text)


def limit_address_space(memory_mib: int) -> None:
    """Cap this process's address space at `memory_mib` MiB (0: leave it as it is). An
    allocation past it fails (MemoryError, or the library's own error) instead of growing the
    machine's memory use; it is never raised again once lowered."""
    if memory_mib <= 0:
        return
    limit = memory_mib * 1024 * 1024
    _soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    if hard != resource.RLIM_INFINITY:
        limit = min(limit, hard)
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))


def validate_in_sandbox(data: bytes, *, limits: SandboxLimits, label: str = "upload.zip") -> Bundle:
    """Validate a bundle .zip (bytes) in full, in a child process under `limits`.

    The archive and the manifest are read here first, without running the model
    (`load_bundle_data(check=False)`: cheap and bounded, so a bad zip costs no child); then
    the child runs `agents.bundle.validate_bundle_data`, every check and the smoke run. The
    Bundle returned is the one read here; its `source` is Path(label).

    Raises:
        SandboxLimitError: The model went over the CPU, memory or wall-clock limit.
        BundleError: Any other refusal, with the checks' own message (no server paths).
        SandboxUnavailable: No slot came free within the wall-clock limit, or no child ran.
    """
    from agents.bundle import load_bundle_data
    from agents.manifest import ArchiveError

    bundle = load_bundle_data(data, label=label, check=False)
    if not _SLOTS.acquire(timeout=limits.wall_s):
        raise SandboxUnavailable(
            f"every validation slot ({MAX_PARALLEL}) stayed busy for {limits.wall_s:g} s: "
            "try the upload again later"
        )
    try:
        verdict = _run_child(data, limits, label)
    finally:
        _SLOTS.release()
    if verdict.get("ok"):
        if verdict.get("sha256") != bundle.sha256:  # the same bytes read twice: a bug here
            raise ArchiveError(f"{label}: the validated contents differ from the upload")
        return bundle
    raise _error_class(verdict.get("error", ""))(verdict.get("message") or "rejected")


def _error_class(name: str) -> type[Exception]:
    import agents.manifest as manifest

    found = getattr(manifest, name, None)
    if isinstance(found, type) and issubclass(found, manifest.BundleError):
        return found
    return manifest.BundleError


def _run_child(data: bytes, limits: SandboxLimits, label: str) -> dict[str, Any]:
    """Run one child to its verdict: {"ok": True, "sha256"} or {"ok": False, "error",
    "message"}; a child killed at a limit gets the limit's verdict here."""
    env = {**os.environ, **dict.fromkeys(THREAD_VARS, "1")}
    # the scripted kind's compiled team runs as plain Python here: the child may write no file
    # (numba's cache) and compiling would take most of its CPU limit; the 50 smoke steps
    # cost little either way, and the decisions are the same (tests/agents/test_scripted_batch)
    env["NUMBA_DISABLE_JIT"] = "1"
    argv = [sys.executable, "-I", "-c", _BOOT, _ROOT, label, str(limits.cpu_s),
            str(limits.memory_mib)]  # fmt: skip
    try:
        child = subprocess.Popen(
            argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            env=env, cwd=_ROOT, start_new_session=True,
        )  # fmt: skip
    except OSError as err:
        raise SandboxUnavailable(f"the validation process could not start: {err}") from None
    try:
        out, errout = child.communicate(input=data, timeout=limits.wall_s)
    except subprocess.TimeoutExpired:
        child.kill()
        child.communicate()
        return _limit(f"the model's validation did not finish within {limits.wall_s:g} s "
                      "(wall clock) and was stopped: it must not loop or block")  # fmt: skip
    finally:
        if child.poll() is None:  # the caller raising (KeyboardInterrupt): never leave it
            child.kill()
            child.wait()
    code = child.returncode
    if code == 0:
        with contextlib.suppress(ValueError, IndexError):
            verdict = json.loads(out.decode("utf-8").strip().splitlines()[-1])
            if isinstance(verdict, dict):
                return verdict
    tail = errout.decode("utf-8", "replace")[-_STDERR_TAIL:]
    if code in (-signal.SIGXCPU, -signal.SIGKILL):
        return _limit(f"the model used more than {limits.cpu_s:g} s of CPU in its smoke run")
    if any(marker in tail for marker in (*_OUT_OF_MEMORY, "MemoryError")):
        return _limit(f"the model used more than {limits.memory_mib} MiB in its smoke run")
    log.warning("the validation process failed (exit code %s): %s", code, tail)
    if code is not None and code < 0:
        with contextlib.suppress(ValueError):
            what = signal.Signals(-code).name
            return {"ok": False, "error": "BundleError",
                    "message": f"the bundle crashed its validation process ({what})"}  # fmt: skip
    raise SandboxUnavailable(f"the validation process failed (exit code {code})")


def _limit(message: str) -> dict[str, Any]:
    return {"ok": False, "error": "SandboxLimitError", "message": message}


# --- the child ------------------------------------------------------------------------------


def _set_child_limits(cpu_s: float, memory_mib: int) -> None:
    cpu = max(1, int(cpu_s + 0.999))  # RLIMIT_CPU counts whole seconds
    resource.setrlimit(resource.RLIMIT_CPU, (cpu, cpu + int(_KILL_GRACE_S)))
    resource.setrlimit(resource.RLIMIT_FSIZE, (0, 0))
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    limit_address_space(memory_mib)


def _out_of_memory(err: BaseException) -> bool:
    """Whether `err` or an exception it arose from is an allocation that failed."""
    seen: set[int] = set()
    current: BaseException | None = err
    while current is not None and id(current) not in seen:
        seen.add(id(current))
        if isinstance(current, MemoryError) or any(m in str(current) for m in _OUT_OF_MEMORY):
            return True
        current = current.__cause__ or current.__context__
    return False


def child_main() -> None:
    """The child's side: argv is [root, label, cpu_s, memory_mib], the bundle is on stdin; one
    JSON verdict line goes to stdout (everything else the libraries print goes to stderr)."""
    label, cpu_s, memory_mib = sys.argv[2], float(sys.argv[3]), int(sys.argv[4])
    verdict_out = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)  # a library printing to stdout must not garble the verdict
    data = sys.stdin.buffer.read()
    _set_child_limits(cpu_s, memory_mib)
    try:
        from agents.bundle import validate_bundle_data
        from agents.manifest import BundleError

        try:
            bundle = validate_bundle_data(data, label=label)
            verdict: dict[str, Any] = {"ok": True, "sha256": bundle.sha256}
        except BundleError as err:
            if _out_of_memory(err):
                raise MemoryError from err
            verdict = {"ok": False, "error": type(err).__name__, "message": scrub_paths(str(err))}
    except MemoryError:
        verdict = _limit(f"the model used more than {memory_mib} MiB in its smoke run")
    except Exception as err:  # a check that broke on crafted data: still the bundle's refusal
        import traceback

        traceback.print_exc()  # to stderr, which the parent logs
        message = f"the bundle could not be checked: {type(err).__name__}: {err}"
        verdict = {"ok": False, "error": "BundleError", "message": scrub_paths(message)}
    verdict_out.write(json.dumps(verdict) + "\n")
    verdict_out.flush()
