"""Trajectories: recorded as played, stored compactly, refused when damaged."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from agents.play import Fixture, play_matches
from agents.registry import make_builtin
from arena.config import ArenaConfig
from arena.match import Match
from arena.trajectory import Trajectory, TrajectoryError
from arena.zones import N_ZONES, third_index, zone_centroid, zone_index

CFG = ArenaConfig(match_steps=120)


@pytest.fixture(scope="module")
def played():
    teams = [make_builtin("scripted"), make_builtin("random")]
    (report,) = play_matches(teams, [Fixture(0, 1, 5)], cfg=CFG, record=True)
    return report


def test_the_recording_holds_every_state_and_the_actions_that_replay_it(played):
    traj = played.trajectory
    assert traj.steps == played.steps == 120
    assert traj.ball.shape == (121, 2) and traj.robots.shape == (121, 6, 3)
    assert traj.actions.dtype == np.float32 and traj.actions.shape == (120, 6, 2)
    assert tuple(traj.score[-1]) == played.score
    # stepping a fresh match with the recorded actions gives the recorded positions back
    match = Match(CFG)
    state = match.reset(seed=5).state
    np.testing.assert_array_equal(traj.robots[0], state.robots[:, :3].astype(np.float32))
    for step in range(traj.steps):
        state = match.step(traj.actions[step, :3], traj.actions[step, 3:]).state
        np.testing.assert_array_equal(traj.ball[step + 1], state.ball[:2].astype(np.float32))
        np.testing.assert_array_equal(traj.robots[step + 1], state.robots[:, :3].astype(np.float32))


def test_save_and_load_round_trip_with_the_checksum(played, tmp_path):
    path = tmp_path / "deep" / "m1.npz"
    digest = played.trajectory.save(path)
    assert digest == hashlib.sha256(path.read_bytes()).hexdigest()
    back = Trajectory.load(path, sha256=digest)
    for name in ("ball", "robots", "actions", "score", "swapped"):
        np.testing.assert_array_equal(getattr(back, name), getattr(played.trajectory, name))
    assert not list(tmp_path.rglob("*.tmp"))  # the temporary file was renamed into place


def test_a_damaged_or_swapped_file_is_refused(played, tmp_path):
    path = tmp_path / "m.npz"
    digest = played.trajectory.save(path)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(TrajectoryError, match="does not match its recorded sha256"):
        Trajectory.load(path, sha256=digest)
    with pytest.raises(TrajectoryError, match="unreadable trajectory file"):
        Trajectory.from_bytes(b"not a zip")
    with pytest.raises(TrajectoryError, match="cannot read trajectory"):
        Trajectory.load(tmp_path / "missing.npz")


def test_inconsistent_arrays_are_refused():
    with pytest.raises(TrajectoryError, match="actions has shape"):
        Trajectory(
            ball=np.zeros((3, 2)),
            robots=np.zeros((3, 6, 3)),
            actions=np.zeros((3, 6, 2)),
            score=np.zeros((3, 2)),
            swapped=np.zeros(3, dtype=bool),
        )


def test_zones_number_from_the_own_corner_and_centroids_invert_them():
    cfg = ArenaConfig()
    assert int(zone_index(-0.74, -0.64, cfg)) == 0  # own goal side, -y corner
    assert int(zone_index(0.74, 0.64, cfg)) == N_ZONES - 1
    assert int(zone_index(5.0, 0.0, cfg)) == 5 * 6 + 3  # past the line: the nearest zone
    centres = zone_centroid(np.arange(N_ZONES), cfg)
    np.testing.assert_array_equal(zone_index(centres[:, 0], centres[:, 1], cfg), np.arange(36))
    np.testing.assert_allclose(centres[0], [-0.625, -0.65 + 0.65 / 6])
    assert third_index(np.array([-0.5, 0.0, 0.5]), cfg).tolist() == [0, 1, 2]
    with pytest.raises(ValueError, match="zone index"):
        zone_centroid(36, cfg)


def test_the_file_is_a_pure_function_of_the_arrays(played):
    import time

    first = played.trajectory.to_bytes()
    time.sleep(1.1)  # a timestamped zip would differ now
    assert played.trajectory.to_bytes() == first
    assert played.trajectory.sha256 == hashlib.sha256(first).hexdigest()
