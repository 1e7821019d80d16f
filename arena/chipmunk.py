"""Chipmunk at the C level: one space's bodies and drive joints read and written in a few calls.

pymunk's properties cost about 1 µs each in Python and its `Space.step` wraps the C step with
bookkeeping worth as much as the step itself here. `SpaceLink` goes through pymunk's own
cffi library instead:

- `records`, a float64 array of every body's position, angle, velocity and angular velocity
  in pymunk's batch layout (`pymunk.batch.get_body_layout`), one row per body in Chipmunk's
  own walk order; `pull()` fills it from the bodies, `push()` writes it back into them (one
  `cpSpaceEachBody` call each). A body written back unchanged is left exactly as it was;
- `anchors`, a (3, 6, 2) float64 view over the 18 cpVect structs of the drive joints (each
  robot's grip anchor, groove start, groove end); `set_joints()` hands them to Chipmunk's
  setters, groove start before groove end, as the joints' normal is derived from both ends;
- `advance()`: `push()`, `set_joints()` and the env step's substeps, Chipmunk's own
  `cpSpaceStep` (`pull()` after it reads the result).

Both arrays may live inside larger ones (`rehome`): `arena.batch.MatchBatch` keeps every
match's records and anchors in two shared arrays, so that numpy fills all matches at once.
`link_space` returns None when a pymunk build hides its internals; `arena.physics` then falls
back to the public API.
"""

from __future__ import annotations

import operator

import numpy as np
import pymunk
import pymunk.batch as pb

BODY_FIELDS = (
    pb.BodyFields.POSITION
    | pb.BodyFields.ANGLE
    | pb.BodyFields.VELOCITY
    | pb.BodyFields.ANGULAR_VELOCITY
)
_LAYOUT = pb.get_body_layout(BODY_FIELDS)
STRIDE = _LAYOUT.float_stride  # floats per body record
POS = _LAYOUT[pb.BodyFields.POSITION][0]
ANG = _LAYOUT[pb.BodyFields.ANGLE][0]
VEL = _LAYOUT[pb.BodyFields.VELOCITY][0]
SPIN = _LAYOUT[pb.BodyFields.ANGULAR_VELOCITY][0]
STATE_COLS = np.array([POS, POS + 1, ANG, VEL, VEL + 1, SPIN])  # x, y, theta, vx, vy, omega
PAD = 4  # spare floats after the records: pymunk grows its array from max - 2 on
ANCHORS = 3 * 6  # grip anchor, groove start, groove end of six robots


def chipmunk_lib():
    """Chipmunk's cffi library inside pymunk, or None if this pymunk hides it."""
    lib = getattr(getattr(pymunk, "_chipmunk", None), "lib", None)
    needed = (
        "cpSpaceStep",
        "cpSpaceEachBody",
        "cpPivotJointSetAnchorA",
        "cpGrooveJointSetGrooveA",
        "cpGrooveJointSetGrooveB",
    )
    if lib is None or not all(hasattr(lib, n) for n in needed):
        return None
    if not hasattr(pb.lib, "pmSpaceBodySetIteratorFuncBatched"):
        return None
    return lib


def body_rows(space: pymunk.Space) -> dict[int, int]:
    """Each body's row in the batch walk, by body id (the static body included)."""
    ids = pb.Buffer()
    pb.get_space_bodies(space, pb.BodyFields.BODY_ID, ids)
    return {b: r for r, b in enumerate(memoryview(ids.int_buf()).cast("P").tolist())}


class SpaceLink:
    """A space's body records and drive-joint anchors, read and written in C (module doc).

    `grips` and `slides` are the six robots' pivot and groove joints, robot by robot; an env
    step is `substeps` calls of `cpSpaceStep(dt_s / substeps)`.
    """

    def __init__(
        self,
        lib,
        space: pymunk.Space,
        grips: list[pymunk.PivotJoint],
        slides: list[pymunk.GrooveJoint],
        *,
        dt_s: float,
        substeps: int,
    ) -> None:
        self.lib = lib
        self.rows = body_rows(space)
        self.space = space._space
        self.bodies = len(self.rows)
        self._spaces, self._dts = [self.space] * substeps, [dt_s / substeps] * substeps
        # the 18 setters, handles and anchors in call order: robot by robot, groove A first
        pivot, groove_a, groove_b = (
            lib.cpPivotJointSetAnchorA,
            lib.cpGrooveJointSetGrooveA,
            lib.cpGrooveJointSetGrooveB,
        )
        self._setters = [f for _ in grips for f in (pivot, groove_a, groove_b)]
        self._handles = [
            h
            for grip, slide in zip(grips, slides, strict=True)
            for h in (grip._constraint, slide._constraint, slide._constraint)
        ]
        store = pb.ffi.new("cpVect[]", ANCHORS)
        view = np.frombuffer(pb.ffi.buffer(store), np.float64).reshape(3, len(grips), 2)
        self.rehome(np.zeros(self.bodies * STRIDE + PAD), store, 0, view)

    def rehome(self, row: np.ndarray, store, offset: int, anchors: np.ndarray) -> None:
        """Keep the records in `row` (a contiguous float64 array of bodies * STRIDE + PAD) and
        the anchors in the cpVect array `store` from index `offset` on, `anchors` being their
        (3, 6, 2) float view; the current records are read into the new place."""
        ffi = pb.ffi
        if row.size < self.bodies * STRIDE + PAD or not row.flags.c_contiguous:
            raise ValueError("a space's records need a contiguous row of bodies * STRIDE + PAD")
        floats = ffi.new("pmFloatArray *")
        floats.num, floats.max = 0, row.size
        floats.arr = ffi.cast("cpFloat *", row.ctypes.data)
        ints = ffi.new("pmIntArray *")
        int_store = ffi.new("uintptr_t[]", 8)
        ints.num, ints.max, ints.arr = 0, 8, int_store
        data = ffi.new("pmBatchedData *")
        data.fields = BODY_FIELDS.value
        data.floatArray = floats
        data.intArray = ints
        self.floats = floats
        # cpSpaceEachBody's arguments: read every body's record, or write them back
        self.get = (self.space, ffi.addressof(pb.lib, "pmSpaceBodyGetIteratorFuncBatched"), data)
        self.set = (self.space, ffi.addressof(pb.lib, "pmSpaceBodySetIteratorFuncBatched"), data)
        n = len(self._setters) // 3
        # anchor k of kind j (grip, groove start, groove end) sits at store[offset + j * n + k]
        self._anchors = [store[offset + j * n + k] for k in range(n) for j in range(3)]
        self.records = row[: self.bodies * STRIDE].reshape(self.bodies, STRIDE)
        self.anchors = anchors
        self.anchor_floats = memoryview(anchors).cast("B").cast("d")  # flat, for plain floats
        self._keep = (row, store, ints, int_store)  # alive as long as the pointers are
        self.pull()

    def pull(self) -> None:
        """Every body's current fields into `records`."""
        self.floats.num = 0
        self.lib.cpSpaceEachBody(*self.get)

    def push(self) -> None:
        """`records` into every body."""
        self.floats.num = 0
        self.lib.cpSpaceEachBody(*self.set)

    def set_joints(self) -> None:
        """`anchors` into the drive joints (map runs the C calls; the setters return None)."""
        any(map(operator.call, self._setters, self._handles, self._anchors))

    def advance(self) -> None:
        """Write the records and anchors into the space, then run one env step's substeps."""
        each_body = self.lib.cpSpaceEachBody
        self.floats.num = 0
        each_body(*self.set)
        any(map(operator.call, self._setters, self._handles, self._anchors))
        any(map(self.lib.cpSpaceStep, self._spaces, self._dts))
