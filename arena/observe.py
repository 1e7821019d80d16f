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
from arena.jit import jit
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
# the same for `_observe`, by whether the state is swapped: (2, 6, 40) both teams, and (2, 3, 40)
# per team (blue is mirrored once swapped, yellow until then)
_PAIRS = np.stack(_PAIR_INDEX)
_TEAM_INDEX = {
    "blue": np.stack([_INDEX["blue"][0], _INDEX["blue"][1]]),
    "yellow": np.stack([_INDEX["yellow"][1], _INDEX["yellow"][0]]),
}
_SWAPPED = (np.zeros(1, dtype=bool), np.ones(1, dtype=bool))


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


@jit
def _observe(balls, robots, divisor, bound, index, swapped, out) -> None:
    """Observations of n states into out (n, R, 40) float32: each state's feature vector
    [ball, robots.ravel(), sin theta, cos theta], divided by `divisor` (in float64, rounded to
    float32), clipped to +-bound (NaN kept, as np.maximum and np.minimum do), and its
    negation, gathered by index[swapped[i]] (R, 40). The C library's sin and cos, as
    CPython's math (and numpy's on machines without AVX-512)."""
    n_robots = robots.shape[1]
    n_feat = 4 + 8 * n_robots
    buf = np.empty(2 * n_feat, dtype=np.float32)
    low, high = np.float32(-bound), np.float32(bound)
    for i in range(len(balls)):
        for f in range(n_feat):
            if f < 4:
                value = balls[i, f]
            elif f < 4 + 6 * n_robots:
                value = robots[i, (f - 4) // 6, (f - 4) % 6]
            elif f < 4 + 7 * n_robots:
                value = math.sin(robots[i, f - 4 - 6 * n_robots, 2])
            else:
                value = math.cos(robots[i, f - 4 - 7 * n_robots, 2])
            q = np.float32(value / divisor[f])
            if q < low:
                q = low
            elif q > high:
                q = high
            buf[f] = q
            buf[n_feat + f] = -q
        gather = index[1 if swapped[i] else 0]
        for r in range(gather.shape[0]):
            for c in range(gather.shape[1]):
                out[i, r, c] = buf[gather[r, c]]


def _observed(state: WorldState, max_speed_mps: float, index: np.ndarray) -> np.ndarray:
    """One state's rows gathered by `index` (2, R, 40): [unswapped, swapped]."""
    out = np.empty((1, index.shape[1], OBS_SIZE), dtype=np.float32)
    _observe(
        state.ball[None], state.robots[None], _divisor(max_speed_mps), NORM_BOUND, index,
        _SWAPPED[bool(state.swapped)], out,
    )  # fmt: skip
    return out[0]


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
    return _observed(state, max_speed_mps, _TEAM_INDEX[team])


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
    both = _observed(state, max_speed_mps, _PAIRS)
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
    obs = np.empty((len(ball), 2 * ROBOTS_PER_TEAM, OBS_SIZE), dtype=np.float32)
    _observe(
        np.asarray(ball, dtype=np.float64), np.asarray(robots, dtype=np.float64),
        _divisor(max_speed_mps), NORM_BOUND, _PAIRS, np.asarray(swapped, dtype=bool), obs,
    )  # fmt: skip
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
    v = np.empty(a.shape)
    invalid = np.empty(a.shape[:-1], dtype=bool)
    _wheels(a.reshape(-1, 2), cfg.max_speed_mps, cfg.wheel_deadzone_mps, v.reshape(-1, 2),
            invalid.reshape(-1))  # fmt: skip
    return v, invalid


@jit
def _wheels(pairs, max_speed, deadzone, out, invalid) -> None:
    """`action_to_wheels` on (n, 2) pairs: a pair with a NaN or an infinity counts as
    invalid and its values as 0; each value clipped to [-1, 1] (a NaN-free clip: the same
    floats as np.clip), scaled to m/s, and zeroed below the deadzone."""
    for k in range(len(pairs)):
        left, right = pairs[k, 0], pairs[k, 1]
        bad = not (math.isfinite(left) and math.isfinite(right))
        invalid[k] = bad
        for j, value in ((0, left), (1, right)):
            if not math.isfinite(value):
                value = 0.0
            value = -1.0 if value < -1.0 else 1.0 if value > 1.0 else value
            value *= max_speed
            out[k, j] = value if abs(value) >= deadzone else value * 0.0
