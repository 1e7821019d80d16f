"""What every executor shares: the interface, the batch time limit, and the rules that turn a
batch that could not be played, or a work function's answer, into outcomes.

The local pool (`league.executors.local`) and the Ray executor (`league.executors.ray`) both
import these, so each rule has one definition; this module imports neither of them.
"""

from __future__ import annotations

import importlib
import logging
from collections.abc import Callable, Iterable, Iterator
from typing import Any, Protocol, Self

from arena.config import ArenaConfig, Mode
from league.jobs import MatchJob, MatchOutcome, failed_outcome

log = logging.getLogger(__name__)

DEFAULT_WORK = "league.batch:play_batch"
"""The work function executors run unless told otherwise, as "module:function"."""

WorkFunction = Callable[[list[MatchJob]], list[MatchOutcome]]
"""Plays a batch of jobs in a worker; one outcome per job, in job order."""

TimeLimit = Callable[[list[MatchJob]], float]
"""A batch's wall-clock limit, in seconds, from its jobs."""

STALLED_EXIT_CODE = 70
"""The exit code of a worker whose watchdog ended it: its batch stopped making progress."""

CancelCheck = Callable[[list[MatchJob]], bool]
"""A batch source's `cancelled(jobs)`: whether a batch in flight is to be stopped now."""

CANCEL_CHECK_S = 1.0
"""How often an executor asks its source's `cancelled` about the batches in flight."""

_BASE_LIMIT_S = 60.0  # start-up, team loading and the match bookkeeping, on top of thinking
_MESSAGE_CHARS = 300  # an error kept whole in a match row, yet not a whole traceback


class Executor(Protocol):
    """Runs batches of match jobs in parallel; a context manager that closes.

    `run` pulls a batch from the caller's iterator only when a worker is free (the caller may
    look at the database between pulls) and yields each batch's outcomes, in job order, when
    it completes. A batch that cannot be played comes back as failed outcomes with the
    reason, never as an exception. `workers` is how many batches are in flight at most.

    A source may also have a `cancelled(jobs)` method (see `cancel_check`): an executor asks
    it about each batch in flight every `CANCEL_CHECK_S` seconds, and stops a batch it says
    True of (its worker terminated, its task cancelled); nothing of that batch comes back.
    Such a source may also give an empty batch, for "nothing to play now": the executor asks
    it again within `CANCEL_CHECK_S` (only while it has batches in flight: with none, the
    source must end instead).
    """

    workers: int

    def run(self, batches: Iterable[list[MatchJob]]) -> Iterator[list[MatchOutcome]]: ...

    def close(self) -> None: ...

    def __enter__(self) -> Self: ...

    def __exit__(self, *exc_info: object) -> None: ...


class ClosingMixin:
    """Context-manager support for anything with a close(): `with` closes it on the way out."""

    def close(self) -> None:
        """Release what the object holds; subclasses define it."""
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def cancel_check(batches: Iterable[list[MatchJob]]) -> CancelCheck | None:
    """The `cancelled(jobs)` method of a batch source, or None for a source without one (a
    plain iterator: its batches always run to their end)."""
    check = getattr(batches, "cancelled", None)
    return check if callable(check) else None


def batch_time_limit(jobs: list[MatchJob]) -> float:
    """The default wall-clock limit for a batch, in seconds.

    60 s plus, for each job, twice what its two teams may spend thinking within their per-step
    budgets (steps x 2 teams x step_budget_s x 2). The jobs of a batch play in one process,
    so their budgets add up.
    """
    return _BASE_LIMIT_S + sum(_match_steps(job) * 2 * job.step_budget_s * 2 for job in jobs)


def _match_steps(job: MatchJob) -> int:
    try:
        return ArenaConfig.from_dict(job.arena).steps_per_match
    except (TypeError, ValueError):
        # the worker reports the bad config as the match's failure; the limit only needs to
        # be generous, so take the longest mode
        return ArenaConfig(mode=Mode.OFFICIAL).steps_per_match


def split_work_path(path: str) -> tuple[str, str]:
    """The module and function names of a "module:function" path; ValueError if malformed."""
    module_name, _, name = path.partition(":")
    if not module_name or not name:
        raise ValueError(f"work must read 'module:function', got {path!r}")
    return module_name, name


def load_work(path: str) -> WorkFunction:
    """Import the work function named by "module:function"."""
    module_name, name = split_work_path(path)
    work = getattr(importlib.import_module(module_name), name)
    if not callable(work):
        raise TypeError(f"{path!r} is not callable")
    return work


def describe_error(exc: BaseException) -> str:
    """`exc` as "Type: message", cut to 300 characters, for a failed outcome's reason."""
    text = f"{type(exc).__name__}: {exc}"
    return text if len(text) <= _MESSAGE_CHARS else text[: _MESSAGE_CHARS - 3] + "..."


def fail_batch(jobs: list[MatchJob], error: str, *, wall_s: float) -> list[MatchOutcome]:
    """A failed outcome for every job of a batch that could not be played, with the reason."""
    log.warning("batch of %d matches failed: %s", len(jobs), error)
    return [failed_outcome(job, error, wall_s=wall_s) for job in jobs]


def settle_batch(jobs: list[MatchJob], outcomes: Any, *, wall_s: float) -> list[MatchOutcome]:
    """The work function's `outcomes` if they answer the jobs one for one, else failures.

    The work function is the caller's code, run in another process: its answer is checked
    here rather than trusted, so that a wrong one fails the batch instead of the league.
    """
    if not isinstance(outcomes, list):
        error = f"work function returned {type(outcomes).__name__}, not a list of outcomes"
    elif len(outcomes) != len(jobs):
        error = f"work function returned {len(outcomes)} outcomes for {len(jobs)} jobs"
    elif any(
        not isinstance(got, MatchOutcome) or got.match_id != job.match_id
        for job, got in zip(jobs, outcomes, strict=True)
    ):
        error = "work function's outcomes are not MatchOutcomes for the jobs, in order"
    else:
        return outcomes
    return fail_batch(jobs, error, wall_s=wall_s)
