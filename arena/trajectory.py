"""A match's trajectory: every step's positions and the actions that produced them.

Stored compactly, one compressed .npz per match, never as SQL rows per step. It holds what a
replay draws and what re-simulation needs:

- `ball`: (T+1, 2) float32, world x, y after the reset (row 0) and after each step;
- `robots`: (T+1, 6, 3) float32, world x, y, theta_rad, rows blue_0..blue_2, yellow_0..2;
- `actions`: (T, 6, 2) float32, the wheel commands handed to `Match.step` (each team's
  own frame; blue rows then yellow), so `Match.reset(seed)` + these replays the match;
- `score`: (T+1, 2) int16 (blue, yellow); `swapped`: (T+1,) bool, sides swapped (official).

Velocities are not stored: a replay differentiates positions, re-simulation recomputes them.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from arena.state import WorldState

FORMAT_VERSION = 1
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # the zip format's epoch
_FIELDS = ("ball", "robots", "actions", "score", "swapped")


class TrajectoryError(ValueError):
    """A trajectory file that is missing, corrupted or does not match its checksum."""


@dataclasses.dataclass(frozen=True, slots=True, eq=False)
class Trajectory:
    ball: np.ndarray
    robots: np.ndarray
    actions: np.ndarray
    score: np.ndarray
    swapped: np.ndarray

    @property
    def steps(self) -> int:
        return int(self.actions.shape[0])

    def __post_init__(self) -> None:
        n = self.ball.shape[0]
        shapes = {
            "ball": (n, 2),
            "robots": (n, 6, 3),
            "actions": (n - 1, 6, 2),
            "score": (n, 2),
            "swapped": (n,),
        }
        for name, shape in shapes.items():
            got = getattr(self, name).shape
            if got != shape:
                raise TrajectoryError(f"trajectory {name} has shape {got}, expected {shape}")

    def to_bytes(self) -> bytes:
        """The compressed .npz file's bytes: a pure function of the arrays.

        `np.savez_compressed` stamps each member with the current time, so the same trajectory
        would hash differently on every write. Members here carry a fixed date, so a
        re-simulated match can be checked against the stored file's sha256.
        """
        buffer = io.BytesIO()
        members = [("version", np.array(FORMAT_VERSION))]
        members += [(name, getattr(self, name)) for name in _FIELDS]
        with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for name, array in members:
                info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_DATE)
                info.compress_type = zipfile.ZIP_DEFLATED
                # (ascontiguousarray would turn the 0-d version into a 1-d array)
                data = array if array.flags.c_contiguous else np.ascontiguousarray(array)
                with zf.open(info, "w") as f:
                    np.lib.format.write_array(f, data, allow_pickle=False)
        return buffer.getvalue()

    @property
    def sha256(self) -> str:
        """The sha256 of `to_bytes()`, as stored with the match."""
        return hashlib.sha256(self.to_bytes()).hexdigest()

    @classmethod
    def from_bytes(cls, data: bytes, *, sha256: str | None = None) -> Trajectory:
        """Parse a .npz file's bytes; with `sha256`, check it first."""
        if sha256 is not None and hashlib.sha256(data).hexdigest() != sha256:
            raise TrajectoryError("trajectory file does not match its recorded sha256")
        try:
            with np.load(io.BytesIO(data), allow_pickle=False) as npz:
                version = int(npz["version"])
                if version != FORMAT_VERSION:
                    raise TrajectoryError(f"unknown trajectory format version {version}")
                arrays = {name: np.array(npz[name]) for name in _FIELDS}
        except TrajectoryError:
            raise
        except Exception as err:  # zip, npy and key errors all mean a damaged file
            raise TrajectoryError(f"unreadable trajectory file: {err}") from None
        return cls(**arrays)

    def save(self, path: str | os.PathLike[str]) -> str:
        """Write atomically (temporary file, fsync, rename) and return the file's sha256."""
        return write_trajectory_file(path, self.to_bytes())

    @classmethod
    def load(cls, path: str | os.PathLike[str], *, sha256: str | None = None) -> Trajectory:
        try:
            data = Path(path).read_bytes()
        except OSError as err:
            raise TrajectoryError(f"cannot read trajectory {path}: {err.strerror}") from None
        return cls.from_bytes(data, sha256=sha256)


def write_trajectory_file(path: str | os.PathLike[str], data: bytes) -> str:
    """Write a trajectory file's bytes atomically (temporary file, fsync, rename); returns
    their sha256. For bytes already made by `Trajectory.to_bytes` (a worker's outcome)."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=target.name, suffix=".tmp")
    try:
        os.chmod(tmp, 0o644)  # mkstemp's 0600 would hide replays from a web server's user
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return hashlib.sha256(data).hexdigest()


class TrajectoryBatchRecorder:
    """Fills preallocated arrays as n lockstep matches are played (`arena.batch.MatchBatch`'s
    rows: one call per step for all of them); `finish(i)` trims match i's to the steps it took.
    A match's rows are its own: matches that stop early (a forfeit, an rSoccer goal) simply
    stop being recorded."""

    def __init__(self, n: int, max_steps: int) -> None:
        rows = max_steps + 1
        self._ball = np.zeros((n, rows, 2), dtype=np.float32)
        self._robots = np.zeros((n, rows, 6, 3), dtype=np.float32)
        self._actions = np.zeros((n, max_steps, 6, 2), dtype=np.float32)
        self._score = np.zeros((n, rows, 2), dtype=np.int16)
        self._swapped = np.zeros((n, rows), dtype=bool)
        self._rows = np.zeros(n, dtype=np.int64)

    def record_states(
        self,
        which: np.ndarray,
        ball: np.ndarray,
        robots: np.ndarray,
        score: np.ndarray,
        swapped: np.ndarray,
    ) -> None:
        """The states of matches `which` (indices) after the reset, then after each step:
        rows of the (n, 4) balls, (n, 6, 6) robots, (n, 2) scores and (n,) sides."""
        k = self._rows[which]
        self._ball[which, k] = ball[which, :2]
        self._robots[which, k] = robots[which, :, :3]
        self._score[which, k] = score[which]
        self._swapped[which, k] = swapped[which]
        self._rows[which] = k + 1

    def record_actions(self, which: np.ndarray, actions: np.ndarray) -> None:
        """The (n, 2, 3, 2) actions about to be stepped (blue's, yellow's) of matches `which`
        (before the states they produce)."""
        k = self._rows[which] - 1
        self._actions[which, k, :3] = actions[which, 0]
        self._actions[which, k, 3:] = actions[which, 1]

    def finish(self, i: int) -> Trajectory:
        n = int(self._rows[i])
        return Trajectory(
            ball=self._ball[i, :n].copy(),
            robots=self._robots[i, :n].copy(),
            actions=self._actions[i, : n - 1].copy(),
            score=self._score[i, :n].copy(),
            swapped=self._swapped[i, :n].copy(),
        )


class TrajectoryRecorder:
    """One match's `TrajectoryBatchRecorder`, fed its `WorldState`s one by one; `finish`
    trims the arrays to the steps taken."""

    def __init__(self, max_steps: int) -> None:
        self._batch = TrajectoryBatchRecorder(1, max_steps)

    def record_state(self, state: WorldState) -> None:
        """The state after the reset, then after each step."""
        self._batch.record_states(
            _ONLY, state.ball[None], state.robots[None], np.array([state.score]),
            np.array([state.swapped]),
        )  # fmt: skip

    def record_actions(self, blue: np.ndarray, yellow: np.ndarray) -> None:
        """The actions about to be stepped (before the state they produce)."""
        self._batch.record_actions(_ONLY, np.stack([blue, yellow])[None])

    def finish(self) -> Trajectory:
        return self._batch.finish(0)


_ONLY = np.zeros(1, dtype=np.int64)  # the one match of a TrajectoryRecorder
