"""The scripted team's compiler: numba's `njit`, with its machine code cached on disk.

The team's geometry, control, roles, kickoff wall and stuck guards are plain-float functions
compiled by numba, so that one robot's decision costs well under a microsecond where CPython
took about 13 (bench/scripted_batch.py), in `act` and in lockstep batches alike. The first
use in a fresh checkout compiles them (a few seconds; numba keeps the result in
`__pycache__`, or under the user's cache directory where that is read-only), later processes
load it. `NUMBA_DISABLE_JIT=1` runs the same functions as Python, for a debugger or coverage.

Bit for bit as CPython: numba calls the C library's `cos`, `sin`, `atan2` and `sqrt`, as
CPython does, keeps Python's float `%`, does not contract `a * b + c` into a fused
multiply-add without `fastmath`, and raises ZeroDivisionError as Python does. Only
`math.hypot` differs (CPython 3.11 has its own, correctly rounded more often than the C
library's), so the team uses `geometry.hypot`, CPython's algorithm written out.
tests/agents/test_scripted_batch.py holds the compiled team to decisions recorded from the
plain-float one.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

import numba

F = TypeVar("F", bound=Callable)


def jit(fn: F) -> F:
    """`fn` compiled in nopython mode, cached on disk."""
    return numba.njit(cache=True)(fn)
