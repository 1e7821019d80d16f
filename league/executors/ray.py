"""The Ray executor: the same batches as the local pool, as Ray tasks on a cluster.

Ray is imported only when a RayExecutor is made (`pip install 'vsss-league[ray]'`). Results
come back to the coordinator, which writes them; cluster nodes need vsss-league installed.

A worker node that dies takes its tasks with it: Ray runs them again on the nodes left (or on
one that joins later), `max_retries` times. While the cluster has no CPU at all, no batch can
run, so the batches' clocks stand still; when the cluster loses CPUs, the clocks of the
batches in flight start again (Ray replays the lost ones from the start). So a node lost and
replaced costs time, not matches (tests/league/test_ray_cluster.py kills one mid-tournament).
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any

from league.executors.common import (  # the pool's rules too: one definition of each
    CANCEL_CHECK_S,
    DEFAULT_WORK,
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

_CHECK_S = 5.0  # how often the cluster's CPUs are looked at while batches are in flight
_GET_S = 60.0  # a result reported ready arrives at once; a lost one must not hang the run


def _import_ray() -> Any:
    # an absolute import: the Ray package, not this module (league.executors.ray)
    try:
        import ray
    except ImportError as exc:
        raise ImportError("RayExecutor needs Ray: pip install 'vsss-league[ray]'") from exc
    return ray


def _play_remote(work_path: str, jobs: list[MatchJob]) -> tuple[str, Any]:
    """The body of a Ray task: play one batch in whichever Ray worker runs it."""
    try:
        work = load_work(work_path)  # imported once per Ray worker: sys.modules keeps it
    except Exception as exc:
        return "raised", f"cannot load work function {work_path!r}: {describe_error(exc)}"
    try:
        return "done", work(jobs)
    except Exception as exc:
        return "raised", f"work function raised {describe_error(exc)}"


@dataclass(frozen=True)
class _Submitted:
    jobs: list[MatchJob]
    since_s: float
    limit_s: float


class RayExecutor(ClosingMixin):
    """One Ray task per batch (num_cpus=1), at most `max_in_flight` in flight.

    `address` None starts a local Ray instance (or joins the one Ray finds, see `ray.init`),
    "auto" joins the running cluster, "ray://host:port" connects as a client; nothing is
    initialised if Ray already is. `num_cpus` and `runtime_env` go to `ray.init` (num_cpus
    only for a local instance). A task lost with its worker or node is retried `max_retries`
    times; one that fails for good comes back as failed outcomes with Ray's reason. A batch
    is cancelled (failed outcomes) when unfinished `time_limit(jobs)` x ceil(max_in_flight /
    cluster CPUs) seconds after submission (default limit `batch_time_limit`), the factor
    allowing for the wait behind other tasks; the clock stands still while the cluster has no
    CPU and starts again when it loses some (see the module docstring). Outcomes come back to
    this process. A batch the source's `cancelled(jobs)` says True of is cancelled at once
    (`ray.cancel`, force: its worker process ends), and nothing of it comes back.
    """

    def __init__(
        self,
        *,
        address: str | None = None,
        work: str = DEFAULT_WORK,
        max_in_flight: int | None = None,
        max_retries: int = 3,
        time_limit: TimeLimit | None = None,
        num_cpus: int | None = None,
        runtime_env: dict[str, Any] | None = None,
    ) -> None:
        split_work_path(work)
        if max_in_flight is not None and max_in_flight < 1:
            raise ValueError(f"max_in_flight must be at least 1, got {max_in_flight}")
        ray = _import_ray()
        self._ray = ray
        self._owns_connection = not ray.is_initialized()
        if self._owns_connection:
            options: dict[str, Any] = {"runtime_env": runtime_env}
            if num_cpus is not None:
                options["num_cpus"] = num_cpus
            ray.init(
                address=address,
                ignore_reinit_error=True,
                include_dashboard=False,
                log_to_driver=False,
                **options,
            )
        elif runtime_env is not None or num_cpus is not None:
            log.warning("Ray is already initialised: runtime_env and num_cpus are ignored")
        self._cpus = ray.cluster_resources().get("CPU", 0)
        self._checked_s = time.monotonic()
        cpus = max(1, int(self._cpus))
        self.workers = 2 * cpus if max_in_flight is None else max_in_flight
        # tasks beyond the cluster's CPUs queue, and their clock runs from submission
        self._queue_factor = math.ceil(self.workers / cpus)
        self._work = work
        self._time_limit = time_limit or batch_time_limit
        self._task = ray.remote(num_cpus=1, max_retries=max_retries)(_play_remote)

    def run(self, batches: Iterable[list[MatchJob]]) -> Iterator[list[MatchOutcome]]:
        """Play the batches; yield each one's outcomes (in job order) as it completes.

        A run abandoned early cancels the tasks still in flight.
        """
        cancelled = cancel_check(batches)
        checked_s = time.monotonic()
        source = iter(batches)
        pending: dict[Any, _Submitted] = {}
        exhausted = False
        try:
            while True:
                while not exhausted and len(pending) < self.workers:
                    try:
                        jobs = list(next(source))
                    except StopIteration:
                        exhausted = True
                        break
                    if not jobs:  # nothing to play now: asked again at the next wake-up
                        break
                    limit_s = self._queue_factor * self._time_limit(jobs)
                    ref = self._task.remote(self._work, jobs)
                    pending[ref] = _Submitted(jobs, time.monotonic(), limit_s)
                if not pending:
                    return
                self._adjust_clocks(pending)
                earliest = min(s.since_s + s.limit_s for s in pending.values())
                timeout = min(max(0.0, earliest - time.monotonic()), _CHECK_S)
                if cancelled is not None:
                    timeout = min(timeout, max(0.0, checked_s + CANCEL_CHECK_S - time.monotonic()))
                ready, _ = self._ray.wait(list(pending), num_returns=1, timeout=timeout)
                if ready:
                    yield self._result(ready[0], pending.pop(ready[0]))
                else:
                    yield from self._expire(pending)
                if cancelled is not None and time.monotonic() >= checked_s + CANCEL_CHECK_S:
                    checked_s = time.monotonic()
                    self._cancel(pending, cancelled)
        finally:
            for ref in pending:
                with contextlib.suppress(Exception):
                    self._ray.cancel(ref, force=True)

    def close(self) -> None:
        """Disconnect from Ray if this executor connected (which ends a local instance it
        started, not a cluster it joined); idempotent."""
        if self._owns_connection and self._ray.is_initialized():
            self._ray.shutdown()
        self._owns_connection = False

    def _cancel(self, pending: dict[Any, _Submitted], cancelled: CancelCheck) -> None:
        """Cancel the tasks whose batch the source says is cancelled; they answer nothing."""
        for ref, submitted in list(pending.items()):
            if cancelled(submitted.jobs):
                del pending[ref]
                with contextlib.suppress(Exception):
                    self._ray.cancel(ref, force=True)
                log.info("batch of %d matches cancelled: its Ray task too", len(submitted.jobs))

    def _adjust_clocks(self, pending: dict[Any, _Submitted]) -> None:
        """Stop the batches' clocks while the cluster has no CPU; restart them when it has
        lost CPUs (a node died: Ray runs its tasks again from the start)."""
        now = time.monotonic()
        if now - self._checked_s < _CHECK_S:
            return
        elapsed_s, self._checked_s = now - self._checked_s, now
        try:
            cpus = self._ray.cluster_resources().get("CPU", 0)
        except Exception as exc:  # the head unreachable for a moment: look again later
            log.warning("cannot read the cluster's resources: %s", describe_error(exc))
            return
        lost, self._cpus = cpus < self._cpus, cpus
        if lost:
            log.warning("the cluster lost CPUs (%g left): batch clocks restarted", cpus)
        for ref, submitted in pending.items():
            if lost:
                pending[ref] = dataclasses.replace(submitted, since_s=now)
            elif cpus < 1:
                pending[ref] = dataclasses.replace(submitted, since_s=submitted.since_s + elapsed_s)

    def _result(self, ref: Any, submitted: _Submitted) -> list[MatchOutcome]:
        wall_s = time.monotonic() - submitted.since_s
        try:
            kind, payload = self._ray.get(ref, timeout=_GET_S)
        except self._ray.exceptions.RayError as exc:
            error = f"Ray task failed: {describe_error(exc)}"
            return fail_batch(submitted.jobs, error, wall_s=wall_s)
        if kind == "raised":
            return fail_batch(submitted.jobs, payload, wall_s=wall_s)
        return settle_batch(submitted.jobs, payload, wall_s=wall_s)

    def _expire(self, pending: dict[Any, _Submitted]) -> Iterator[list[MatchOutcome]]:
        now = time.monotonic()
        for ref, submitted in list(pending.items()):
            if now < submitted.since_s + submitted.limit_s:
                continue
            del pending[ref]
            with contextlib.suppress(Exception):
                self._ray.cancel(ref, force=True)
            error = (
                f"wall-clock limit of {submitted.limit_s:.1f} s exceeded by the batch of "
                f"{len(submitted.jobs)} matches; its Ray task was cancelled"
            )
            yield fail_batch(submitted.jobs, error, wall_s=now - submitted.since_s)
