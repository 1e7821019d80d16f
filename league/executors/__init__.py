"""Play batches of matches in parallel: a pool of local worker processes, or a Ray cluster.

An executor pulls a batch from the caller's iterator only when a worker is free (the caller
may look at the database between pulls) and yields each batch's outcomes when it completes.
A batch that cannot be played (hung past its wall-clock limit, its worker died, the work
function raised or answered wrongly) comes back as failed outcomes with the reason, never as
an exception: one broken team must not stop a tournament. The work function, named by
"module:function", is imported only in the workers.

`common` holds the interface and the rules both executors share, `local` the process pool,
`ray` the Ray executor (`league.executors.ray.RayExecutor`); `make_executor` picks one by name.
"""

from __future__ import annotations

from typing import Any

from league.executors.common import (
    CANCEL_CHECK_S,
    DEFAULT_WORK,
    STALLED_EXIT_CODE,
    CancelCheck,
    ClosingMixin,
    Executor,
    TimeLimit,
    WorkFunction,
    batch_time_limit,
    cancel_check,
    describe_error,
    fail_batch,
    load_work,
    settle_batch,
    split_work_path,
)
from league.executors.local import LocalExecutor

__all__ = [
    "CANCEL_CHECK_S",
    "DEFAULT_WORK",
    "STALLED_EXIT_CODE",
    "CancelCheck",
    "ClosingMixin",
    "Executor",
    "LocalExecutor",
    "TimeLimit",
    "WorkFunction",
    "batch_time_limit",
    "cancel_check",
    "describe_error",
    "fail_batch",
    "load_work",
    "make_executor",
    "settle_batch",
    "split_work_path",
]


def make_executor(
    kind: str = "local",
    *,
    workers: int | None = None,
    address: str | None = None,
    **kw: Any,
) -> Executor:
    """An executor by name: "local" (`workers` processes) or "ray" (`workers` batches in
    flight, default twice the cluster's CPUs); other keywords go to its constructor."""
    if workers is not None and workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    if kind == "local":
        if address is not None:
            raise ValueError("address applies to the 'ray' executor only")
        return LocalExecutor(workers, **kw)
    if kind == "ray":
        # loaded only when asked for: users of the local pool never need the Ray module
        from league.executors.ray import RayExecutor

        return RayExecutor(address=address, max_in_flight=workers, **kw)
    raise ValueError(f"unknown executor kind {kind!r}: expected 'local' or 'ray'")
