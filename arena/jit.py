"""The arena's and the scripted team's compiler: numba's `njit`, its machine code cached on
disk.

What runs once per robot per step in plain Python, and costs microseconds there for a
handful of floats, is compiled: the physics drive (`physics.drive`, and `batch.drive_batch`
for lockstep matches), the observations (`observe._observe`), the action decoding
(`observe._wheels`), the built-in reward terms (`rewards.fused_terms`) and the scripted team
(`agents.scripted`). The first use in a fresh checkout compiles them (18 s for all of them on
the 2-core VM, with an empty NUMBA_CACHE_DIR; numba keeps the result in `__pycache__`, or
under the user's cache directory where that is read-only), later processes load it (a few
tenths of a second); `NUMBA_DISABLE_JIT=1` runs the same functions as Python,
for a debugger or coverage, and in the upload sandbox (agents/sandbox.py), which may write no
file.

Each compiled function gives the floats of the Python it replaced, bit for bit, which the tests
check: numba calls the C library's `cos`, `sin`, `atan2` and `sqrt`, as CPython does, keeps
Python's float `%`, does not contract `a * b + c` into a fused multiply-add without
`fastmath`, and raises ZeroDivisionError as Python does. Python's `min(a, b)` and `max(a, b)`
are written out (the first unless the second is smaller, or larger), and `math.hypot`, where
CPython 3.11 has its own algorithm (the C library's differs in the last bit for about 1
argument in 160), is `agents.scripted.geometry.hypot`, that algorithm written out.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

import numba

F = TypeVar("F", bound=Callable)


def jit(fn: F) -> F:
    """`fn` compiled in nopython mode, cached on disk."""
    return numba.njit(cache=True)(fn)
