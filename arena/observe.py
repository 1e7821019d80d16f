"""Observations and action decoding in a team's own frame (rSoccer VSSMA layout).

Each team sees the world from its own frame, in which it attacks +x and its robots come first
(see `WorldState.in_frame`); for the mirrored team x, vx, cos θ and vθ are negated and its
left/right wheel commands are swapped, because a reflection flips handedness.

Observation row of robot k (40 float32, each value clipped to ±1.2):
- [0:4]   ball x, y, vx, vy
- [4:11]  robot k: x, y, sin θ, cos θ, vx, vy, vθ
- [11:25] the two teammates' 7-vectors, ascending id
- [25:40] the three opponents' x, y, vx, vy, vθ, id order
Positions are divided by 0.9 m, speeds by the top wheel speed, vθ (in deg/s) by 1716.

Speed matters here (two calls per env step on a 100 µs budget), so the observation is one
gather from a flat feature vector with precomputed indices rather than the explicit
`in_frame` construction. Clipping is symmetric, so the vector is normalised and clipped once
and its negation appended; the mirrored team then simply gathers from the negated half.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from arena.config import ArenaConfig
from arena.state import ROBOTS_PER_TEAM, Side, WorldState, team_offset

OBS_SIZE = 40
POS_NORM_M = 0.9
ANG_VEL_NORM_DEGPS = 1716.0
NORM_BOUND = 1.2
DEFAULT_MAX_SPEED_MPS = 1.198

ACTION_SHAPE = (ROBOTS_PER_TEAM, 2)

# Flat feature vector: ball (4), robots.ravel() (6 x 6), sin θ (6), cos θ (6).
_N_ROBOTS = 2 * ROBOTS_PER_TEAM
_SIN0 = 4 + 6 * _N_ROBOTS
_COS0 = _SIN0 + _N_ROBOTS
_N_FEAT = _COS0 + _N_ROBOTS
# Row k lists robot k first, then its teammates in ascending id order.
_TEAMMATE_ORDER = np.array([[0, 1, 2], [1, 0, 2], [2, 0, 1]])


def _robot_cols(row: int) -> tuple[list[int], list[bool]]:
    """Feature indices of one robot's 7-vector and which of them a mirror negates."""
    base = 4 + 6 * row
    idx = [base, base + 1, _SIN0 + row, _COS0 + row, base + 3, base + 4, base + 5]
    return idx, [True, False, False, True, True, False, True]


def _build_index(team: Side, mirrored: bool) -> np.ndarray:
    """(3, 40) gather indices into [features, -features] for one team."""
    own = team_offset(team)
    opp = ROBOTS_PER_TEAM - own
    out = np.empty((ROBOTS_PER_TEAM, OBS_SIZE), dtype=np.intp)
    for k in range(ROBOTS_PER_TEAM):  # runs once at import, not per call
        idx, neg = [0, 1, 2, 3], [True, False, True, False]
        for mate in _TEAMMATE_ORDER[k]:
            i, n = _robot_cols(own + int(mate))
            idx += i
            neg += n
        for j in range(ROBOTS_PER_TEAM):
            i, n = _robot_cols(opp + j)
            idx += [i[c] for c in (0, 1, 4, 5, 6)]
            neg += [n[c] for c in (0, 1, 4, 5, 6)]
        out[k] = [i + _N_FEAT if (mirrored and n) else i for i, n in zip(idx, neg, strict=True)]
    return out


# _INDEX[team][mirrored]; _PAIR_INDEX[swapped] stacks blue over yellow (6, 40).
_INDEX: dict[str, tuple[np.ndarray, np.ndarray]] = {
    team: (_build_index(team, False), _build_index(team, True)) for team in ("blue", "yellow")
}
_PAIR_INDEX = (
    np.concatenate([_INDEX["blue"][0], _INDEX["yellow"][1]]),
    np.concatenate([_INDEX["blue"][1], _INDEX["yellow"][0]]),
)


@functools.lru_cache(maxsize=8)
def _divisor(max_speed_mps: float) -> np.ndarray:
    """Per-feature normaliser; ω in rad/s is divided by 1716 deg/s expressed in rad/s."""
    div = np.ones(_N_FEAT)
    div[0:2] = POS_NORM_M
    div[2:4] = max_speed_mps
    rob = div[4:_SIN0].reshape(_N_ROBOTS, 6)
    rob[:, 0:2] = POS_NORM_M
    rob[:, 3:5] = max_speed_mps
    rob[:, 5] = math.radians(ANG_VEL_NORM_DEGPS)
    div.setflags(write=False)
    return div


def _features(state: WorldState, max_speed_mps: float) -> np.ndarray:
    """[normalised clipped features, their negation] as float32, shape (2 * _N_FEAT,)."""
    theta = state.robots[:, 2]
    feat = np.concatenate((state.ball, state.robots.ravel(), np.sin(theta), np.cos(theta)))
    buf = np.empty(2 * _N_FEAT, dtype=np.float32)
    half = buf[:_N_FEAT]
    np.divide(feat, _divisor(max_speed_mps), out=half, casting="same_kind")
    np.maximum(half, -NORM_BOUND, out=half)
    np.minimum(half, NORM_BOUND, out=half)
    np.negative(half, out=buf[_N_FEAT:])
    return buf


def observation(
    state: WorldState, team: Side, *, max_speed_mps: float = DEFAULT_MAX_SPEED_MPS
) -> np.ndarray:
    """The (3, 40) float32 observation of one team's robots, in the team's own frame.

    Args:
        state: World state after a step.
        team: Whose observation.
        max_speed_mps: Speed normaliser (rSoccer's max_v).

    Returns:
        Row k is robot k's observation (layout in the module docstring).
    """
    mirrored = state.attack_sign(team) < 0
    return _features(state, max_speed_mps).take(_INDEX[team][mirrored])


def observations(
    state: WorldState, *, max_speed_mps: float = DEFAULT_MAX_SPEED_MPS
) -> tuple[np.ndarray, np.ndarray]:
    """Both teams' observations, computed from one shared feature vector.

    Args:
        state: World state after a step.
        max_speed_mps: Speed normaliser (rSoccer's max_v).

    Returns:
        (blue, yellow), each (3, 40) float32 in that team's own frame.
    """
    both = _features(state, max_speed_mps).take(_PAIR_INDEX[bool(state.swapped)])
    return both[:ROBOTS_PER_TEAM], both[ROBOTS_PER_TEAM:]


def batch_observations(
    ball: np.ndarray,
    robots: np.ndarray,
    swapped: np.ndarray,
    *,
    max_speed_mps: float = DEFAULT_MAX_SPEED_MPS,
) -> np.ndarray:
    """`observations` of n states at once, bit for bit: (n, 6, 40) float32, each match's
    blue rows then its yellow rows.

    Args:
        ball: (n, 4) balls; robots: (n, 6, 6) robots; swapped: (n,) bool, the states' sides.
        max_speed_mps: Speed normaliser (rSoccer's max_v).
    """
    n = len(ball)
    theta = robots[..., 2]
    feat = np.concatenate((ball, robots.reshape(n, -1), np.sin(theta), np.cos(theta)), axis=1)
    buf = np.empty((n, 2 * _N_FEAT), dtype=np.float32)
    half = buf[:, :_N_FEAT]
    np.divide(feat, _divisor(max_speed_mps), out=half, casting="same_kind")
    np.maximum(half, -NORM_BOUND, out=half)
    np.minimum(half, NORM_BOUND, out=half)
    np.negative(half, out=buf[:, _N_FEAT:])
    obs = buf.take(_PAIR_INDEX[0], axis=1)  # the usual case: nobody has swapped sides
    if swapped.any():
        obs[swapped] = buf[swapped].take(_PAIR_INDEX[1], axis=1)
    return obs


def validate_actions(actions: object, team: Side) -> np.ndarray:
    """Check a team's actions and return them as a fresh float64 (3, 2) array.

    `checked_actions` without the copy.

    Args:
        actions: Array-like of shape (3, 2), [left, right] per robot; any real numeric dtype.
        team: The team, named in error messages.

    Returns:
        A float64 copy of the actions (values are not range-checked here).

    Raises:
        ValueError: On None, a ragged or non-numeric input, or a wrong shape.
    """
    return checked_actions(actions, team).astype(np.float64)


def checked_actions(actions: object, team: Side) -> np.ndarray:
    """Check a team's actions (as `validate_actions`) and return them as an array, the input
    itself when it already is one: for a caller that copies them anyway.

    Raises:
        ValueError: On None, a ragged or non-numeric input, or a wrong shape.
    """
    if (
        type(actions) is np.ndarray
        and actions.shape == ACTION_SHAPE
        and actions.dtype.kind in "biuf"
    ):
        return actions  # the common case, checked first
    expected = f"shape {ACTION_SHAPE} (left, right wheel per robot)"
    if actions is None:
        raise ValueError(f"{team} actions must be an array of {expected}, got None")
    try:
        arr = np.asarray(actions)
    except (ValueError, TypeError) as err:
        raise ValueError(f"{team} actions must be an array of {expected}: {err}") from None
    if arr.dtype.kind not in "biuf":
        raise ValueError(
            f"{team} actions must be real numbers of {expected}, got dtype {arr.dtype}"
        )
    if arr.shape != ACTION_SHAPE:
        raise ValueError(f"{team} actions must have {expected}, got shape {arr.shape}")
    return arr


def action_to_wheels(
    actions: np.ndarray, *, mirrored: bool, cfg: ArenaConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Turn validated team-frame actions into world-order wheel rim speeds (rSoccer §4).

    Args:
        actions: (..., 2) float array of [left, right] fractions of top speed, team frame:
            a team's (3, 2), both teams' (6, 2), or a batch of matches' (n, 6, 2).
        mirrored: Whether the team's frame is the reflected world; reflection flips handedness,
            so the team's left wheel is the world robot's right wheel.
        cfg: Arena configuration (top speed and deadzone).

    Returns:
        (wheel_mps, invalid): rim speeds in m/s of the same shape, in the world robot's
        [left, right] order after clipping and deadzone, and a bool mask (the shape less its
        last axis) of robots whose command held a NaN or infinity (those values become 0).
    """
    a = np.asarray(actions, dtype=np.float64)
    if mirrored:
        a = a[..., ::-1]
    # the common case first: a finite sum means every value is finite (a huge-but-finite sum
    # that overflows only sends the call down the exact path below)
    if math.isfinite(a.sum()):
        invalid = np.zeros(a.shape[:-1], dtype=bool)
    else:
        finite = np.isfinite(a)
        invalid = ~finite.all(axis=-1)
        a = np.where(finite, a, 0.0)
    # maximum/minimum with out= is about twice as fast as np.clip on arrays this small
    v = np.maximum(a, -1.0)
    np.minimum(v, 1.0, out=v)
    v *= cfg.max_speed_mps
    v *= np.abs(v) >= cfg.wheel_deadzone_mps  # the deadzone
    return v, invalid
