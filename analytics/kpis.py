"""Match KPIs from a match's event stream and trajectory, and bootstrap summaries per agent.

The inputs are what the league stores for a match: the events as a DataFrame (`events_frame`
builds it from typed events), the `Trajectory` arrays and the `ArenaConfig` it was played with.

Rules, following the definitions in arena/events.py:

- possession (the clock-time method): the detector counts, for each step 1..T, the team of the
  robot in control of the ball after that step's physics and before its rules. Replayed from the
  events, a `possession` event at step s hands control to its team from step s inclusive; the
  next `possession` event at step e ends it at e - 1; a restart (`kickoff`, `free_ball`,
  `penalty`, `goal_kick`) at step r ends it at r inclusive, because the detector counts step r
  before the rules re-place the bodies and clear the holder. A goal in rSoccer mode ends the
  episode at that step, and a goal or half time in the other modes comes with a kickoff at the
  same step, so neither needs a rule of its own. Possession is steps held / T.
- goals: `goal` events by their `team`, the side credited on the scoreboard (an own goal is
  emitted for the side it counts for, with `own_goal` set), checked against the final score.
- ball thirds and zones: the ball's recorded position after each step 1..T, in the team's own
  frame (it attacks +x: blue's frame is the world when `swapped` is False, mirrored in x when
  True; yellow's is blue's mirrored in x), binned by arena/zones.py. At a restart step the
  recorded position is the re-placed one.
- distance_m: the sum of each robot's step-to-step xy displacement, leaving out re-placements:
  steps with a restart event, and any displacement over `TELEPORT_FACTOR` times what top speed
  covers in one step (a body pushed hard can exceed top speed briefly, never by that much).

A match with no steps (a forfeit before the first) has 0 for every fraction, as in
`agents.play.team_summary`, so the rows stay storable in non-null columns.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from statistics import NormalDist
from typing import Literal

import numpy as np
import pandas as pd

from arena.config import ArenaConfig
from arena.events import Event
from arena.state import ROBOTS_PER_TEAM, TEAMS
from arena.trajectory import Trajectory
from arena.zones import N_ZONES, THIRDS, third_index, zone_index

EVENT_COLUMNS = ("step", "sim_time_s", "kind", "team", "robot", "x", "y", "details")
TEAM_KPIS = (
    "side",
    "goals",
    "goals_against",
    "possession",
    "passes",
    "interceptions",
    "shots",
    "touches",
    "faults",
    "ball_defensive",
    "ball_middle",
    "ball_attacking",
    "zones",
)
ROBOT_KPIS = ("side", "robot", "touches", "passes", "receptions", "interceptions", "distance_m")
SUMMARY_KPIS = TEAM_KPIS[1:8]  # goals, goals_against, possession, ... touches: the per-match counts

# events after which the rules re-place the bodies and nobody controls the ball
RESTART_KINDS = frozenset({"kickoff", "free_ball", "penalty", "goal_kick"})
FAULT_KINDS = frozenset({"agent_error", "timeout"})
TELEPORT_FACTOR = 3.0
_COUNTED = {"passes": "pass", "interceptions": "interception", "shots": "shot", "touches": "touch"}
_EVENT_DTYPES = {
    "step": "int64",
    "sim_time_s": "float64",
    "robot": "Int64",
    "x": "float64",
    "y": "float64",
}
_MAX_BOOT_CELLS = 2_000_000  # resampled values held at once by bootstrap_mean
SUMMARY_METHODS = ("bootstrap", "normal")


def events_frame(events: Sequence[Event]) -> pd.DataFrame:
    """The events as a DataFrame with `EVENT_COLUMNS`, one row per event, in order.

    `team` holds 'blue', 'yellow' or None; `robot` is a nullable integer; `details` is the
    event's dict of extra fields (`Event.details`).
    """
    events = list(events)
    records = [e.to_dict() for e in events]
    columns = {
        name: pd.Series([r[name] for r in records], dtype=_EVENT_DTYPES.get(name, object))
        for name in EVENT_COLUMNS[:-1]
    }
    columns["details"] = pd.Series([e.details for e in events], dtype=object)
    return pd.DataFrame(columns, columns=list(EVENT_COLUMNS))


def team_kpis(events: pd.DataFrame, trajectory: Trajectory, cfg: ArenaConfig) -> pd.DataFrame:
    """One row per side ('blue', 'yellow') with the `TEAM_KPIS` columns.

    Counts come from the events, fractions are over the trajectory's T steps (see the module
    docstring for each rule). Raises ValueError when the events lack a column or their goals
    disagree with the trajectory's final score.
    """
    events = _ordered(events)
    steps = trajectory.steps
    held = possession_steps(events, steps=steps)
    goals = _goals(events, trajectory)
    rows = []
    for i, side in enumerate(TEAMS):
        mine = events["team"] == side
        row: dict[str, object] = {
            "side": side,
            "goals": goals[i],
            "goals_against": goals[1 - i],
            "possession": held[i] / steps if steps else 0.0,
        }
        for column, kind in _COUNTED.items():
            row[column] = int((mine & (events["kind"] == kind)).sum())
        row["faults"] = int((mine & events["kind"].isin(FAULT_KINDS)).sum())
        thirds, zones = _ball_presence(trajectory, side, cfg)
        row["ball_defensive"], row["ball_middle"], row["ball_attacking"] = thirds
        row["zones"] = zones
        rows.append(row)
    return pd.DataFrame(rows, columns=list(TEAM_KPIS))


def robot_kpis(events: pd.DataFrame, trajectory: Trajectory, cfg: ArenaConfig) -> pd.DataFrame:
    """Six rows (blue 0..2, then yellow 0..2) with the `ROBOT_KPIS` columns.

    `passes` counts a robot as the passer, `receptions` as the pass's `to_robot`,
    `interceptions` as the robot that won the ball; `distance_m` is described in the module
    docstring.
    """
    events = _ordered(events)
    distance = robot_distances(trajectory, cfg, restart_steps=_restart_steps(events))
    rows = []
    for t, side in enumerate(TEAMS):
        mine = events[(events["team"] == side) & events["robot"].notna()]
        robots = mine["robot"].astype("int64")
        passes = events[(events["team"] == side) & (events["kind"] == "pass")]
        receivers = [_detail(d, "to_robot") for d in passes["details"]]
        for rid in range(ROBOTS_PER_TEAM):
            own = mine[robots == rid]
            rows.append(
                {
                    "side": side,
                    "robot": rid,
                    "touches": int((own["kind"] == "touch").sum()),
                    "passes": int((own["kind"] == "pass").sum()),
                    "receptions": sum(1 for r in receivers if r == rid),
                    "interceptions": int((own["kind"] == "interception").sum()),
                    "distance_m": float(distance[t * ROBOTS_PER_TEAM + rid]),
                }
            )
    return pd.DataFrame(rows, columns=list(ROBOT_KPIS))


def match_kpis(
    events: pd.DataFrame, trajectory: Trajectory, cfg: ArenaConfig
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """`team_kpis` and `robot_kpis` of one match."""
    return team_kpis(events, trajectory, cfg), robot_kpis(events, trajectory, cfg)


def possession_steps(events: pd.DataFrame, *, steps: int) -> tuple[int, int]:
    """Steps (of 1..`steps`) in which blue / yellow controlled the ball, replayed from the
    events by the rule in the module docstring; equals `Match.possession_steps`."""
    events = _ordered(events)
    held = dict.fromkeys(TEAMS, 0)
    holder, since = None, 0
    marks = events[(events["kind"] == "possession") | events["kind"].isin(RESTART_KINDS)]
    for step, kind, team in zip(marks["step"], marks["kind"], marks["team"], strict=True):
        step = min(int(step), steps + 1)
        if kind == "possession":
            if holder is not None:
                held[holder] += step - since
            holder, since = team, step
        else:
            if holder is not None:
                held[holder] += min(step, steps) - since + 1
            holder = None
    if holder is not None:
        held[holder] += max(steps - since + 1, 0)
    return held["blue"], held["yellow"]


def robot_distances(
    trajectory: Trajectory, cfg: ArenaConfig, *, restart_steps: Iterable[int] = ()
) -> np.ndarray:
    """(6,) metres each robot moved, world robot order, without re-placements: the
    displacement into any of `restart_steps` and any over `TELEPORT_FACTOR` * max speed * dt."""
    xy = trajectory.robots[:, :, :2].astype(np.float64)
    moved = np.hypot(*np.moveaxis(np.diff(xy, axis=0), -1, 0))  # (T, 6); row i is step i + 1
    limit = TELEPORT_FACTOR * cfg.max_speed_mps * cfg.dt_s
    moved[moved > limit] = 0.0
    rows = np.array([s - 1 for s in restart_steps if 1 <= s <= trajectory.steps], dtype=np.int64)
    moved[rows] = 0.0
    return moved.sum(axis=0)


def bootstrap_mean(
    values: np.ndarray,
    *,
    rng: np.random.Generator,
    n_boot: int = 1000,
    confidence: float = 0.95,
) -> tuple[float, float, float]:
    """(mean, low, high): the sample mean and its percentile-bootstrap confidence interval.

    One value gives (v, v, v); no values give three NaNs. `values` must be one-dimensional.
    """
    if not isinstance(n_boot, int) or n_boot < 1:
        raise ValueError(f"n_boot must be a positive integer, got {n_boot!r}")
    data, trivial = _sample(values, confidence)
    if trivial is not None:
        return trivial
    n, mean = data.size, float(data.mean())
    means = np.empty(n_boot)
    chunk = max(1, _MAX_BOOT_CELLS // n)  # bound the memory of the resample block
    for start in range(0, n_boot, chunk):
        stop = min(start + chunk, n_boot)
        means[start:stop] = data[rng.integers(0, n, size=(stop - start, n))].mean(axis=1)
    tail = (1.0 - confidence) / 2.0
    low, high = np.quantile(means, [tail, 1.0 - tail])
    return mean, float(low), float(high)


def normal_mean(values: np.ndarray, *, confidence: float = 0.95) -> tuple[float, float, float]:
    """(mean, low, high): the sample mean and its normal interval mean +- z sd / sqrt(n), with
    the sample standard deviation (ddof 1) and z the normal quantile.

    No scipy here, so z is the normal quantile rather than Student's t with n - 1 degrees of
    freedom: a few matches give an interval too narrow (t is 2.78 at n = 5, 2.09 at n = 20; z
    is 1.96), as the percentile bootstrap's is. One value gives (v, v, v); no values give three
    NaNs. `values` must be one-dimensional.
    """
    data, trivial = _sample(values, confidence)
    if trivial is not None:
        return trivial
    n, mean = data.size, float(data.mean())
    half = NormalDist().inv_cdf(0.5 + confidence / 2) * float(data.std(ddof=1)) / n**0.5
    return mean, mean - half, mean + half


def _sample(
    values: np.ndarray, confidence: float
) -> tuple[np.ndarray, tuple[float, float, float] | None]:
    """The values as a float64 vector, checked, and the interval when it needs no method:
    three NaNs for no values, (v, v, v) for one; None otherwise."""
    data = np.asarray(values, dtype=np.float64)
    if data.ndim != 1:
        raise ValueError(f"values must be one-dimensional, got shape {data.shape}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    if data.size == 0:
        return data, (float("nan"), float("nan"), float("nan"))
    if data.size == 1:
        only = float(data[0])
        return data, (only, only, only)
    return data, None


def agent_kpi_summary(
    team_rows: pd.DataFrame,
    *,
    kpis: Sequence[str] | None = None,
    n_boot: int = 1000,
    seed: int = 0,
    method: Literal["bootstrap", "normal"] = "bootstrap",
) -> pd.DataFrame:
    """Per agent: `matches` and, for each KPI, its mean over matches with a 95 % interval
    (`<kpi>`, `<kpi>_low`, `<kpi>_high`); indexed by `agent`, sorted.

    `team_rows` has one row per (match, agent): an `agent` column and numeric KPI columns
    (`SUMMARY_KPIS` by default). NaN values (a KPI missing for a match) are left out of that KPI.
    `method="bootstrap"` (`bootstrap_mean`) resamples every agent and KPI from a Generator
    seeded with `seed`, so an agent's intervals depend only on its own rows;
    `method="normal"` (`normal_mean`) is the cheap analytic interval, ignoring n_boot and seed.
    """
    if method not in SUMMARY_METHODS:
        raise ValueError(f"method must be one of {', '.join(SUMMARY_METHODS)}; got {method!r}")
    names = tuple(SUMMARY_KPIS if kpis is None else kpis)
    if not names:
        raise ValueError("kpis must name at least one column")
    _require_columns(team_rows, ("agent", *names), what="team_rows")
    bad = [k for k in names if not pd.api.types.is_numeric_dtype(team_rows[k])]
    if bad:
        raise ValueError(f"team_rows KPI columns must be numeric: {', '.join(bad)}")
    columns = ["matches"] + [f"{k}{s}" for k in names for s in ("", "_low", "_high")]
    records, agents = [], []
    for agent, group in team_rows.groupby("agent", sort=True):
        record: dict[str, float] = {"matches": len(group)}
        for kpi in names:
            values = group[kpi].to_numpy(dtype=np.float64)
            values = values[~np.isnan(values)]
            if method == "normal":
                stats = normal_mean(values)
            else:
                stats = bootstrap_mean(values, rng=np.random.default_rng(seed), n_boot=n_boot)
            record[kpi], record[f"{kpi}_low"], record[f"{kpi}_high"] = stats
        records.append(record)
        agents.append(agent)
    out = pd.DataFrame(records, columns=columns, index=pd.Index(agents, name="agent"))
    return out.astype({"matches": "int64"})


# --- internals ---------------------------------------------------------------------------
def _require_columns(frame: pd.DataFrame, names: Iterable[str], *, what: str) -> None:
    if not isinstance(frame, pd.DataFrame):
        raise ValueError(f"{what} must be a pandas DataFrame, got {type(frame).__name__}")
    missing = [n for n in dict.fromkeys(names) if n not in frame.columns]
    if missing:
        raise ValueError(f"{what} is missing columns: {', '.join(missing)}")


def _ordered(events: pd.DataFrame) -> pd.DataFrame:
    """The events checked and sorted by step, keeping the recorded order within a step (a
    possession change precedes the same step's restart)."""
    _require_columns(events, EVENT_COLUMNS, what="events")
    return events.sort_values("step", kind="stable").reset_index(drop=True)


def _restart_steps(events: pd.DataFrame) -> list[int]:
    return sorted({int(s) for s in events.loc[events["kind"].isin(RESTART_KINDS), "step"]})


def _detail(details: object, key: str) -> object:
    return details.get(key) if isinstance(details, dict) else None


def _goals(events: pd.DataFrame, trajectory: Trajectory) -> tuple[int, int]:
    scored = events.loc[events["kind"] == "goal", "team"]
    goals = (int((scored == "blue").sum()), int((scored == "yellow").sum()))
    final = tuple(int(v) for v in trajectory.score[-1])
    if goals != final:
        raise ValueError(
            f"the events' goals {goals[0]}-{goals[1]} disagree with the trajectory's final "
            f"score {final[0]}-{final[1]}: are they from the same match?"
        )
    return goals


def _ball_presence(
    trajectory: Trajectory, side: str, cfg: ArenaConfig
) -> tuple[tuple[float, float, float], list[float]]:
    """Fractions of steps 1..T with the ball in each third and each zone, in `side`'s frame."""
    steps = trajectory.steps
    if steps == 0:
        return (0.0, 0.0, 0.0), [0.0] * N_ZONES
    ball = trajectory.ball[1:].astype(np.float64)
    blue_sign = np.where(trajectory.swapped[1:], -1.0, 1.0)
    x = ball[:, 0] * (blue_sign if side == "blue" else -blue_sign)
    zones = np.bincount(zone_index(x, ball[:, 1], cfg), minlength=N_ZONES) / steps
    thirds = np.bincount(third_index(x, cfg), minlength=len(THIRDS)) / steps
    return (float(thirds[0]), float(thirds[1]), float(thirds[2])), [float(z) for z in zones]
