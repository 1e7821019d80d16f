"""The P-HRL coach's zone predictors at play time, without torch: the networks' layout, the
numpy forward passes of SPPN, NN and SPPN-over-deceleration on a bundle's weights, the RN
ablation, zone labels, and the physics baselines a predictor is judged against
(`baseline_accuracies`).

The layout (Eq. 2, section III; see `agents.phrl.sppn` for the torch models and the choices
the paper leaves open) lives here once, for the torch models, the numpy passes and the bundle
checks. The numpy passes run in float64 on weights read from safetensors.
"""

from __future__ import annotations

import numpy as np

from arena.config import ArenaConfig
from arena.observe import DEFAULT_MAX_SPEED_MPS, OBS_SIZE, POS_NORM_M
from arena.zones import N_ZONES, ZONES_X, ZONES_Y, zone_centroid, zone_index

BALL = slice(0, 4)


HOME = slice(4, 25)


AWAY = slice(25, 40)


HIDDEN = 128


KINDS = ("sppn", "nn", "sppn-decel")

# "sppn-decel" (ours, not the paper's): the hidden size of the net giving the SPPN's weight in
# the mixture, and the initial values of that weight's logit and of the prior's spread (see
# `decel_prior`): w = sigmoid(-2) = 0.12; a spread of 5 cm plus 13 % of the travel, which the
# fit moves (phrl-s0-sd's ended at 5 mm plus 1.8 %)
MIX_HIDDEN = 64
MIX_LOGIT_INIT = -2.0
SPREAD_INIT_M = (0.05, 0.13)
SPREAD = "prior.spread"  # the state's (2,) tensor: log of the spread's metre and travel parts


# Eq. 2's experts in order (home team, away team, ball) and the part of o each one reads
EXPERTS = {"home": HOME, "away": AWAY, "ball": BALL}


def layer_specs(kind: str) -> dict[str, tuple[tuple[int, ...], bool]]:
    """Sub-network name -> (layer sizes, ReLU after the last layer) for a kind of `KINDS`:
    "sppn-decel" is the SPPN's plus `mix`, the logit of the SPPN's weight in the mixture."""
    expert = (HIDDEN, HIDDEN, HIDDEN)
    if kind in ("sppn", "sppn-decel"):
        specs = {name: ((part.stop - part.start, *expert), True) for name, part in EXPERTS.items()}
        specs["gate"] = ((OBS_SIZE, HIDDEN, len(EXPERTS)), False)
        if kind == "sppn-decel":
            specs["mix"] = ((OBS_SIZE, MIX_HIDDEN, 1), False)
    elif kind == "nn":
        specs = {"expert": ((OBS_SIZE, *expert), True)}
    else:
        raise ValueError(f"unknown predictor kind {kind!r}: expected one of {', '.join(KINDS)}")
    specs["fusion"] = ((HIDDEN, HIDDEN, HIDDEN, N_ZONES), False)
    return specs


def predictor_shapes(kind: str) -> dict[str, tuple[int, ...]]:
    """Tensor name -> shape of a predictor's state (weights (out, in), as nn.Linear keeps
    them), for checking a bundle with `agents.nets.load_tensors`."""
    shapes: dict[str, tuple[int, ...]] = {}
    for name, (sizes, _) in layer_specs(kind).items():
        for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
            shapes[f"{name}.layers.{i}.weight"] = (n_out, n_in)
            shapes[f"{name}.layers.{i}.bias"] = (n_out,)
    if kind == "sppn-decel":
        shapes[SPREAD] = (2,)
    return shapes


def zone_label(obs_or_ball_xy: np.ndarray, cfg: ArenaConfig) -> np.ndarray:
    """Zone index of the ball, from observations (..., 40) (normalised positions) or from
    team-frame ball positions (..., 2) in metres. A D2 label is this applied to the
    observation T_p steps after the one it is paired with."""
    arr = np.asarray(obs_or_ball_xy, dtype=np.float64)
    if arr.shape[-1:] == (OBS_SIZE,):
        xy = arr[..., 0:2] * POS_NORM_M
    elif arr.shape[-1:] == (2,):
        xy = arr
    else:
        raise ValueError(f"expected obs (..., {OBS_SIZE}) or ball x, y (..., 2), got {arr.shape}")
    return zone_index(xy[..., 0], xy[..., 1], cfg)


def adjacent_zones(index: int) -> np.ndarray:
    """The zones around `index` (8-neighbourhood inside the 6 x 6 grid, itself excluded),
    ascending: 3 for a corner zone, 5 on an edge, 8 inside."""
    index = int(index)
    if not 0 <= index < N_ZONES:
        raise ValueError(f"zone index must be 0..{N_ZONES - 1}, got {index}")
    col, row = divmod(index, ZONES_Y)
    out = [
        c * ZONES_Y + r
        for c in range(max(col - 1, 0), min(col + 2, ZONES_X))
        for r in range(max(row - 1, 0), min(row + 2, ZONES_Y))
        if (c, r) != (col, row)
    ]
    return np.array(out, dtype=np.int64)


def ball_extrapolation(obs: np.ndarray, cfg: ArenaConfig, *, t_p: int) -> np.ndarray:
    """Team-frame ball (x, y) in metres `t_p` steps after observations (..., 40), under the
    arena's ball model: a rolling ball slows at a constant `ball_decel_mps2` along its
    velocity and stops (the match zeroes it) once below `ball_stop_speed_mps`; the point is
    clamped to the field. Walls, robots and a struck ball's short slide before it rolls are
    left out, and the velocity is the observation's, clipped at 1.2 x 1.198 m/s per axis: a
    finite difference over the last step, half a step's deceleration above the ball's own,
    which puts a rolling ball about 1.3 mm too far after 30 steps."""
    arr = np.asarray(obs, dtype=np.float64)
    if arr.shape[-1:] != (OBS_SIZE,) or t_p < 0:
        raise ValueError(f"expected obs (..., {OBS_SIZE}) and t_p >= 0, got {arr.shape}, {t_p}")
    xy = arr[..., 0:2] * POS_NORM_M
    v = arr[..., 2:4] * DEFAULT_MAX_SPEED_MPS  # the normaliser `observations` uses
    speed = np.linalg.norm(v, axis=-1, keepdims=True)
    decel = cfg.ball_decel_mps2
    # time it rolls before the stop: until t_p steps are up or its speed is down to the stop's
    rolling_s = np.minimum(t_p * cfg.dt_s, np.maximum(speed - cfg.ball_stop_speed_mps, 0) / decel)
    travel_m = speed * rolling_s - 0.5 * decel * rolling_s**2
    heading = np.divide(v, speed, out=np.zeros_like(v), where=speed > 0)
    end = xy + heading * travel_m
    half = np.array([cfg.half_length_m, cfg.half_width_m])
    return np.clip(end, -half, half)


def nearest_zones(xy: np.ndarray, cfg: ArenaConfig) -> np.ndarray:
    """The two zones nearest team-frame points (..., 2): the point's own, then the other zone
    whose rectangle is closest to it (ties to the lower index); shape (..., 2)."""
    xy = np.asarray(xy, dtype=np.float64)
    own = zone_index(xy[..., 0], xy[..., 1], cfg)
    half_zone = np.array([cfg.field_length_m / ZONES_X, cfg.field_width_m / ZONES_Y]) / 2
    # distance from each point to each zone's rectangle: (..., 36)
    gap = np.abs(xy[..., None, :] - zone_centroid(np.arange(N_ZONES), cfg)) - half_zone
    dist = np.linalg.norm(np.maximum(gap, 0.0), axis=-1)
    np.put_along_axis(dist, own[..., None], np.inf, axis=-1)
    return np.stack([own, dist.argmin(axis=-1)], axis=-1)


def decel_point(obs: np.ndarray, cfg: ArenaConfig, *, t_p: int) -> tuple[np.ndarray, np.ndarray]:
    """`ball_extrapolation`'s point (..., 2) and its distance from the ball (...), metres."""
    arr = np.asarray(obs, dtype=np.float64)
    point = ball_extrapolation(arr, cfg, t_p=t_p)
    return point, np.linalg.norm(point - arr[..., 0:2] * POS_NORM_M, axis=-1)


def zone_log_masses(point, scale, cfg: ArenaConfig, *, tanh, log, asarray):
    """Unnormalised log-probabilities (..., 36) of a logistic distribution of scale `scale`
    (...) on each axis around `point` (..., 2), cut to the field: the log of each zone's
    mass, the product of its column's and its row's. Written once for numpy and torch (the
    caller passes its library's `tanh`, `log` and a float64 `asarray`), as the torch model
    needs the gradient in `scale`; the CDF is written with tanh, which cannot overflow."""
    log_mass = []
    for axis, (half, n) in enumerate(((cfg.half_length_m, ZONES_X), (cfg.half_width_m, ZONES_Y))):
        edges = asarray(np.linspace(-half, half, n + 1))
        cdf = 0.5 * (1 + tanh((edges - point[..., axis : axis + 1]) / (2 * scale[..., None])))
        log_mass.append(log(cdf[..., 1:] - cdf[..., :-1] + 1e-12))
    lx, ly = log_mass
    return (lx[..., :, None] + ly[..., None, :]).reshape(*lx.shape[:-1], N_ZONES)


def decel_prior(
    obs: np.ndarray, log_spread: np.ndarray, cfg: ArenaConfig, *, t_p: int
) -> np.ndarray:
    """Log-probabilities (..., 36) over the zones from constant deceleration, for
    observations (..., 40): a logistic distribution on each axis around the point
    `ball_extrapolation` gives, of scale s = a + b d (a, b = exp(`log_spread`), d the metres
    from the ball to that point), cut to the field and renormalised (`zone_log_masses`). As
    the zones are equal, the point's own zone is always the most likely, so the prior ranks
    first what the deceleration baseline does; the spread says how far to trust it, growing
    with the distance the ball has to roll."""
    point, travel = decel_point(obs, cfg, t_p=t_p)
    a, b = np.exp(np.asarray(log_spread, dtype=np.float64))
    logp = zone_log_masses(point, a + b * travel, cfg, tanh=np.tanh, log=np.log,
                           asarray=np.asarray)  # fmt: skip
    top = logp.max(axis=-1, keepdims=True)
    return logp - top - np.log(np.exp(logp - top).sum(axis=-1, keepdims=True))


def baseline_hits(
    obs: np.ndarray, labels: np.ndarray, *, cfg: ArenaConfig, t_p: int
) -> dict[str, np.ndarray]:
    """Per D2 pair (observations (N, 40), labels (N,)), whether each of the two baselines a
    zone predictor must beat has the label in its top 1 and top 2 (keys persistence_top1,
    persistence_top2, decel_top1, decel_top2): persistence (the ball stays where it is) and
    constant deceleration (`ball_extrapolation` over `t_p` steps). Each ranks the zone of its
    point first and then the zone nearest that point (`nearest_zones`): the zone across the
    closest border, where a small error in the travel puts the ball, and defined for a ball
    at rest, unlike the next zone along the motion."""
    obs, labels = np.asarray(obs, dtype=np.float64), np.asarray(labels)
    if obs.shape[1:] != (OBS_SIZE,) or labels.shape != obs.shape[:1] or len(labels) == 0:
        raise ValueError(f"expected obs (N, {OBS_SIZE}) and labels (N,), N > 0, "
                         f"got {obs.shape} and {labels.shape}")  # fmt: skip
    points = {
        "persistence": obs[:, 0:2] * POS_NORM_M,
        "decel": ball_extrapolation(obs, cfg, t_p=t_p),
    }
    out = {}
    for name, xy in points.items():
        hit = nearest_zones(xy, cfg) == labels[:, None]
        out[f"{name}_top1"], out[f"{name}_top2"] = hit[:, 0], hit.any(axis=1)
    return out


def baseline_accuracies(
    obs: np.ndarray, labels: np.ndarray, *, cfg: ArenaConfig, t_p: int
) -> dict[str, float]:
    """Top-1 and top-2 accuracy of the two baselines on D2 pairs: `baseline_hits`' means."""
    return {k: float(v.mean()) for k, v in baseline_hits(obs, labels, cfg=cfg, t_p=t_p).items()}


class RandomNearest:
    """The paper's RN ablation coach: two random zones adjacent to the ball's current zone.

    `ranked` shuffles all the adjacent zones; top-1 is its first entry and top-2 its first
    two. `probs` puts 1/2 on each of the first two (every zone has at least 3 neighbours);
    as they tie, a top-1 read from `probs` picks one by index, while `ranked` keeps it random.
    """

    def __init__(self, cfg: ArenaConfig) -> None:
        self.cfg = cfg

    def ranked(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The zones adjacent to the ball's zone in one observation (40,), in random order."""
        obs = np.asarray(obs)
        if obs.shape != (OBS_SIZE,):
            raise ValueError(f"expected one observation of shape ({OBS_SIZE},), got {obs.shape}")
        return rng.permutation(adjacent_zones(int(zone_label(obs, self.cfg))))

    def probs(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Zone distribution (36,) for one observation (40,)."""
        out = np.zeros(N_ZONES)
        out[self.ranked(obs, rng)[:2]] = 0.5
        return out


def _check_state(state: dict[str, np.ndarray], kind: str) -> None:
    """ValueError unless `state` holds exactly the tensors of `kind`, in the right shapes."""
    expected = predictor_shapes(kind)
    missing, extra = sorted(set(expected) - set(state)), sorted(set(state) - set(expected))
    if missing or extra:
        raise ValueError(f"{kind} predictor state: missing {missing}, unexpected {extra}")
    for name, shape in expected.items():
        if np.shape(state[name]) != shape:
            raise ValueError(
                f"{kind} predictor state: {name} must have shape {shape}, "
                f"got {np.shape(state[name])}"
            )


def _numpy_mlp(state: dict[str, np.ndarray], name: str, kind: str, x: np.ndarray) -> np.ndarray:
    sizes, relu_out = layer_specs(kind)[name]
    last = len(sizes) - 2
    for i in range(last + 1):
        w = np.asarray(state[f"{name}.layers.{i}.weight"], dtype=np.float64)
        b = np.asarray(state[f"{name}.layers.{i}.bias"], dtype=np.float64)
        x = x @ w.T + b
        if i < last or relu_out:
            x = np.maximum(x, 0.0)
    return x


def _softmax(x: np.ndarray) -> np.ndarray:
    e = np.exp(x - x.max(axis=-1, keepdims=True))
    return e / e.sum(axis=-1, keepdims=True)


def _numpy_input(state: dict[str, np.ndarray], obs: np.ndarray, kind: str) -> np.ndarray:
    _check_state(state, kind)
    x = np.asarray(obs, dtype=np.float64)
    if x.ndim not in (1, 2) or x.shape[-1] != OBS_SIZE:
        raise ValueError(f"obs must have shape ({OBS_SIZE},) or (B, {OBS_SIZE}), got {x.shape}")
    return x


def numpy_gates(state: dict[str, np.ndarray], obs: np.ndarray, kind: str) -> np.ndarray:
    """Gating weights in float64: (..., 3) for "sppn" and "sppn-decel" (home, away, ball),
    ones (..., 1) for "nn"; obs is (40,) or (B, 40)."""
    x = _numpy_input(state, obs, kind)
    if kind == "nn":
        return np.ones((*x.shape[:-1], 1))
    return _softmax(_numpy_mlp(state, "gate", kind, x))


def numpy_probs(
    state: dict[str, np.ndarray],
    obs: np.ndarray,
    kind: str,
    *,
    t_p: int = 30,
    cfg: ArenaConfig | None = None,
) -> np.ndarray:
    """Zone probabilities in float64, the torch model's `probs` without torch: obs (40,)
    -> (36,), (B, 40) -> (B, 36). `t_p` and `cfg` (default the standard field) are the
    deceleration prior's, for "sppn-decel": (1 - w) prior + w SPPN, w = sigmoid(mix(o))."""
    x = _numpy_input(state, obs, kind)
    if kind == "nn":
        feats = _numpy_mlp(state, "expert", kind, x)
    else:
        g = _softmax(_numpy_mlp(state, "gate", kind, x))
        feats = sum(
            g[..., k : k + 1] * _numpy_mlp(state, name, kind, x[..., part])
            for k, (name, part) in enumerate(EXPERTS.items())
        )
    probs = _softmax(_numpy_mlp(state, "fusion", kind, feats))
    if kind != "sppn-decel":
        return probs
    w = 1.0 / (1.0 + np.exp(-_numpy_mlp(state, "mix", kind, x)))
    prior = np.exp(decel_prior(x, state[SPREAD], cfg or ArenaConfig(), t_p=t_p))
    return (1.0 - w) * prior + w * probs
