"""The local executor: a pool of long-lived worker processes on this machine.

Each worker imports the work function once and plays one batch at a time; the coordinator
(this process) watches the workers' pipes and process sentinels, so a batch that overruns its
limit or a worker that dies is noticed at once and comes back as failed outcomes.
"""

from __future__ import annotations

import contextlib
import importlib.util
import logging
import multiprocessing
import os
import signal
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from multiprocessing.process import BaseProcess
from typing import Any

from league.executors.common import (
    CANCEL_CHECK_S,
    DEFAULT_WORK,
    STALLED_EXIT_CODE,
    CancelCheck,
    ClosingMixin,
    TimeLimit,
    batch_time_limit,
    cancel_check,
    describe_error,
    fail_batch,
    load_work,
    settle_batch,
    split_work_path,
)
from league.jobs import MatchJob, MatchOutcome

log = logging.getLogger(__name__)

# native thread pools read these once, at import: capped at one thread, N workers share N cores
_THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS")
_START_LIMIT_S = 120.0  # a worker that has not imported the work function by then is stuck
_STOP_WAIT_S = 5.0  # how long close() lets idle workers exit on their own
_KILL_WAIT_S = 1.0


def _exit_text(code: int | None) -> str:
    if code is None:
        return "exit code unknown"
    if code == STALLED_EXIT_CODE:
        return "a team stopped responding: no match step within the stall limit, exit code 70"
    if code < 0:
        with contextlib.suppress(ValueError):
            return f"killed by {signal.Signals(-code).name}, exit code {code}"
    return f"exit code {code}"


def _worker_main(conn: Connection, work_path: str) -> None:
    """A worker process: import the work function once, then play batches until told to stop."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the coordinator's to handle
    try:
        # capped before any team is imported or built: a model allocating past the limit
        # fails its match (the allocation raises), the worker and the machine go on
        from agents.sandbox import limit_address_space
        from league.settings import get_settings

        limit_address_space(get_settings().worker_memory_mib)
        work = load_work(work_path)
    except Exception as exc:
        conn.send(("broken", f"cannot load work function {work_path!r}: {describe_error(exc)}"))
        return
    conn.send(("ready", None))
    while True:
        try:
            jobs = conn.recv()
        except EOFError:
            return  # the coordinator is gone
        if jobs is None:
            return
        try:
            reply: tuple[str, Any] = ("done", work(jobs))
        except Exception as exc:
            reply = ("raised", f"work function raised {describe_error(exc)}")
        try:
            conn.send(reply)
        except OSError:
            return
        except Exception as exc:  # outcomes that do not pickle; nothing was written yet
            conn.send(("raised", f"outcomes could not be sent back: {describe_error(exc)}"))


@contextlib.contextmanager
def _capped_threads() -> Iterator[None]:
    """Set the thread variables while a worker is spawned, so that it inherits them.

    Setting them inside the worker would come too late where the caller's main module, which
    a spawned worker imports first, imports torch or numpy.
    """
    saved = {name: os.environ.get(name) for name in _THREAD_VARS}
    os.environ.update(dict.fromkeys(_THREAD_VARS, "1"))
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


@dataclass
class _Worker:
    process: BaseProcess
    conn: Connection
    since_s: float  # when start-up, or the current batch, began
    limit_s: float = _START_LIMIT_S
    ready: bool = False
    jobs: list[MatchJob] | None = None  # the batch it is playing


def _stop(worker: _Worker, *, grace_s: float = 0.0) -> None:
    """End a worker: give it grace_s to exit on its own, then terminate, then kill."""
    process = worker.process
    process.join(grace_s)
    if process.is_alive():
        process.terminate()
        process.join(_KILL_WAIT_S)
    if process.is_alive():
        process.kill()
        process.join(_KILL_WAIT_S)
    worker.conn.close()
    if process.is_alive():
        log.error("worker process %s survived SIGKILL", process.pid)
    else:
        process.close()


class LocalExecutor(ClosingMixin):
    """A pool of long-lived worker processes on this machine, one batch at a time each.

    Each worker imports the work function once (with OMP/MKL/OpenBLAS threads capped at one)
    and plays the batches sent to it. A batch over its wall-clock limit (`time_limit(jobs)`
    seconds, default `batch_time_limit`) has its worker terminated; a worker that dies is
    replaced; either way the batch's jobs come back failed, with the reason. Workers start on
    the first `run`; a worker that cannot import the work function, or dies before it is
    ready, makes `run` raise RuntimeError, since every batch would fail the same way. A batch
    the source's `cancelled(jobs)` says True of has its worker terminated (and replaced) at
    once, and nothing of it comes back.
    """

    def __init__(
        self,
        workers: int | None = None,
        *,
        work: str = DEFAULT_WORK,
        time_limit: TimeLimit | None = None,
        start_method: str = "spawn",
    ) -> None:
        count = (os.cpu_count() or 1) if workers is None else workers
        if count < 1:
            raise ValueError(f"workers must be at least 1, got {count}")
        module_name, _ = split_work_path(work)
        try:
            found = importlib.util.find_spec(module_name) is not None
        except ImportError:
            found = False
        if not found:
            raise ValueError(f"work module {module_name!r} cannot be found")
        self.workers = count
        self._work = work
        self._time_limit = time_limit or batch_time_limit
        self._context = multiprocessing.get_context(start_method)
        self._pool: list[_Worker] = []
        self._running = False
        self._cancelled: CancelCheck | None = None
        self._checked_s = 0.0  # when the batches in flight were last looked at for a cancel

    @property
    def pids(self) -> list[int]:
        """The worker processes' ids (none before the first run or after close)."""
        return [w.process.pid for w in self._pool if w.process.pid is not None]

    def run(self, batches: Iterable[list[MatchJob]]) -> Iterator[list[MatchOutcome]]:
        """Play the batches; yield each one's outcomes (in job order) as it completes.

        A run abandoned early (the generator closed, or the consumer raising) closes the
        executor; a later run starts fresh workers.
        """
        if self._running:
            raise RuntimeError("this executor is already running")
        self._running = True
        finished = False
        self._cancelled, self._checked_s = cancel_check(batches), time.monotonic()
        source = iter(batches)
        try:
            self._pool += [self._start() for _ in range(self.workers - len(self._pool))]
            exhausted = False
            while True:
                exhausted = exhausted or self._dispatch(source)
                if exhausted and all(w.jobs is None for w in self._pool):
                    finished = True
                    return
                yield from self._collect()
        finally:
            self._running = False
            if not finished:
                self.close()

    def close(self) -> None:
        """Stop every worker (idle ones are asked first, busy ones terminated); idempotent."""
        pool, self._pool = self._pool, []
        for worker in pool:
            if worker.jobs is None:
                with contextlib.suppress(OSError):
                    worker.conn.send(None)
        deadline = time.monotonic() + _STOP_WAIT_S
        for worker in pool:
            grace_s = 0.0 if worker.jobs is not None else deadline - time.monotonic()
            _stop(worker, grace_s=max(0.0, grace_s))

    def _start(self) -> _Worker:
        conn, child_conn = self._context.Pipe(duplex=True)
        process = self._context.Process(
            target=_worker_main, args=(child_conn, self._work), name="vsss-worker", daemon=True
        )
        with _capped_threads():
            process.start()
        # only the worker holds its end now, so its death reads as end-of-file here
        child_conn.close()
        return _Worker(process, conn, since_s=time.monotonic())

    def _replace(self, worker: _Worker) -> None:
        self._pool[self._pool.index(worker)] = self._start()
        _stop(worker)

    def _dispatch(self, source: Iterator[list[MatchJob]]) -> bool:
        """Hand a batch to each idle worker; True once the caller's batches run out."""
        for worker in self._pool:
            if not worker.ready or worker.jobs is not None:
                continue
            try:
                jobs = list(next(source))
            except StopIteration:
                return True
            if not jobs:  # nothing to play now: the source is asked again at the next wake-up
                return False
            worker.jobs, worker.since_s = jobs, time.monotonic()
            worker.limit_s = self._time_limit(jobs)
            with contextlib.suppress(OSError):  # a dead worker is noticed by _collect
                worker.conn.send(jobs)
        return False

    def _collect(self) -> list[list[MatchOutcome]]:
        """Wait for workers to answer, die or run out of time; the batches that finished."""
        active = [w for w in self._pool if w.jobs is not None or not w.ready]
        if not active:
            raise RuntimeError("the executor was closed while running")
        timeout = min(w.since_s + w.limit_s for w in active) - time.monotonic()
        if self._cancelled is not None:  # wake up to look for cancelled batches
            timeout = min(timeout, self._checked_s + CANCEL_CHECK_S - time.monotonic())
        handles = [h for w in active for h in (w.conn, w.process.sentinel)]
        ready = set(wait(handles, max(0.0, timeout)))
        finished = []
        for worker in active:
            if worker.conn in ready or worker.process.sentinel in ready:
                outcomes = self._receive(worker)
            elif time.monotonic() >= worker.since_s + worker.limit_s:
                outcomes = self._expire(worker)
            else:
                continue
            if outcomes is not None:
                finished.append(outcomes)
        self._stop_cancelled()
        return finished

    def _stop_cancelled(self) -> None:
        """Terminate (and replace) the workers whose batch the source says is cancelled."""
        now = time.monotonic()
        if self._cancelled is None or now < self._checked_s + CANCEL_CHECK_S:
            return
        self._checked_s = now
        for worker in list(self._pool):
            if worker.jobs is not None and self._cancelled(worker.jobs):
                log.info("batch of %d matches cancelled: its worker process is terminated",
                         len(worker.jobs))  # fmt: skip
                self._replace(worker)

    def _receive(self, worker: _Worker) -> list[MatchOutcome] | None:
        # read before looking at the exit: a reply sent just before dying still counts
        try:
            kind, payload = worker.conn.recv() if worker.conn.poll() else ("lost", None)
        except (EOFError, OSError):
            kind, payload = "lost", None
        if kind == "lost":
            return self._lost(worker)
        if kind == "broken":
            raise RuntimeError(payload)
        if kind == "ready":
            worker.ready = True
            return None
        jobs, worker.jobs = worker.jobs or [], None
        wall_s = time.monotonic() - worker.since_s
        if kind == "raised":
            return fail_batch(jobs, payload, wall_s=wall_s)
        return settle_batch(jobs, payload, wall_s=wall_s)

    def _lost(self, worker: _Worker) -> list[MatchOutcome] | None:
        worker.process.join(_KILL_WAIT_S)
        code = _exit_text(worker.process.exitcode)
        if not worker.ready:  # the next one would most likely die the same way
            raise RuntimeError(f"a worker process died during start-up ({code})")
        self._replace(worker)
        if worker.jobs is None:
            log.warning("an idle worker process died (%s); replaced", code)
            return None
        error = f"worker process died while playing the batch ({code})"
        return fail_batch(worker.jobs, error, wall_s=time.monotonic() - worker.since_s)

    def _expire(self, worker: _Worker) -> list[MatchOutcome]:
        if not worker.ready:
            raise RuntimeError(f"a worker process did not start within {worker.limit_s:.0f} s")
        wall_s = time.monotonic() - worker.since_s
        self._replace(worker)
        jobs = worker.jobs or []
        error = (
            f"wall-clock limit of {worker.limit_s:.1f} s exceeded by the batch of {len(jobs)} "
            "matches; its worker process was terminated"
        )
        return fail_batch(jobs, error, wall_s=wall_s)
