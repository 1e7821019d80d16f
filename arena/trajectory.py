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


class TrajectoryRecorder:
    """Fills preallocated arrays as a match is played; `finish` trims them to the steps taken."""

    def __init__(self, max_steps: int) -> None:
        n = max_steps + 1
        self._ball = np.zeros((n, 2), dtype=np.float32)
        self._robots = np.zeros((n, 6, 3), dtype=np.float32)
        self._actions = np.zeros((max_steps, 6, 2), dtype=np.float32)
        self._score = np.zeros((n, 2), dtype=np.int16)
        self._swapped = np.zeros(n, dtype=bool)
        self._rows = 0

    def record_state(self, state: WorldState) -> None:
        """The state after the reset, then after each step."""
        i = self._rows
        self._ball[i] = state.ball[:2]
        self._robots[i] = state.robots[:, :3]
        self._score[i] = state.score
        self._swapped[i] = state.swapped
        self._rows = i + 1

    def record_actions(self, blue: np.ndarray, yellow: np.ndarray) -> None:
        """The actions about to be stepped (before the state they produce)."""
        i = self._rows - 1
        self._actions[i, :3] = blue
        self._actions[i, 3:] = yellow

    def finish(self) -> Trajectory:
        n = self._rows
        return Trajectory(
            ball=self._ball[:n].copy(),
            robots=self._robots[:n].copy(),
            actions=self._actions[: n - 1].copy(),
            score=self._score[:n].copy(),
            swapped=self._swapped[:n].copy(),
        )
