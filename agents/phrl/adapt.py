"""Coach-only training with the controllers frozen: the paper's RQ2 adaptation to a new
opponent, and the NN and RN ablation coaches that share a P-HRL team's controllers.

A P-HRL bundle plays `matches` `match`-mode games against the opponent(s), colours
alternating; every T_p steps its observation (team frame, robot 0's row) is stored with the
zone the ball is in T_p steps later, skipping windows cut by a restart (a goal's kickoff or a
free ball's re-placement: `WindowPairs`). The coach's
predictor then trains on those pairs with cross-entropy (from the bundle's weights when the
kind is the same, else from a fresh init), every tenth pair held out for the accuracy it
reports. The new bundle keeps the controllers' file byte for byte.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.bundle import load_bundle
from agents.phrl.bundle import CONTROLLER, export_phrl_bundle, load_team
from agents.phrl.predict import zone_label
from agents.phrl.sppn import (
    SPPN,
    NNPredictor,
    PredictionBuffer,
    cross_entropy_step,
    evaluate_predictor,
    predictor_state,
)
from agents.phrl.team import COACHES
from agents.play import Fixture, play_matches
from agents.registry import make_team
from arena.config import ArenaConfig
from arena.match import StepResult


@dataclasses.dataclass(frozen=True, slots=True)
class AdaptConfig:
    """How the coach trains on the collected pairs (our choices: the paper gives none)."""

    epochs: int = 30
    batch: int = 256
    lr: float = 3e-4
    seed: int = 0

    def __post_init__(self) -> None:
        if self.epochs < 0 or self.batch < 1 or not self.lr > 0:
            raise ValueError("epochs must be >= 0, batch >= 1 and lr > 0")


def collect_pairs(
    bundle: str | Path,
    opponents: Sequence[str],
    matches: int,
    *,
    seed: int = 0,
    cfg: ArenaConfig | None = None,
) -> PredictionBuffer:
    """D2 from `matches` games of the bundle's team against the opponents in turn."""
    if matches < 1 or not opponents:
        raise ValueError("collecting the coach's data needs at least one match and opponent")
    cfg = cfg or ArenaConfig()
    team = make_team(bundle)
    t_p = team.coach.machine.t_p
    rivals = [make_team(o) for o in opponents]
    teams = [team, *rivals]
    fixtures = []
    for i in range(matches):
        rival = 1 + i % len(rivals)
        ours_blue = (i // len(rivals)) % 2 == 0
        fixtures.append(Fixture(0 if ours_blue else rival, rival if ours_blue else 0, seed + i))
    sides = ["blue" if f.blue == 0 else "yellow" for f in fixtures]
    buffer = PredictionBuffer(max(1, matches * cfg.steps_per_match // t_p + 1))
    windows = [WindowPairs(t_p, cfg, buffer) for _ in fixtures]

    def observe(i: int, result: StepResult) -> None:
        restart = result.restarted or result.goal is not None
        windows[i].see(result.state.step, result.obs(sides[i])[0], restart=restart)

    play_matches(teams, fixtures, cfg=cfg, on_step=observe)
    return buffer


class WindowPairs:
    """One match's D2 pairs: every T_p steps the observation (robot 0's row) is paired with
    the zone the ball is in T_p steps later, unless a restart came between them: a kickoff
    after a goal, or a free ball's re-placement, moves the ball, so the zone after it says
    nothing about the play before it."""

    def __init__(self, t_p: int, cfg: ArenaConfig, buffer: PredictionBuffer) -> None:
        self.t_p, self.cfg, self.buffer = t_p, cfg, buffer
        self.pending: np.ndarray | None = None

    def see(self, step: int, row: np.ndarray, *, restart: bool) -> None:
        """The observation after `step`; `restart` when that step re-placed the bodies (the
        row is then the new placement's, and may start the next window)."""
        if restart:
            self.pending = None
        if step % self.t_p:
            return
        row = np.asarray(row, dtype=np.float32)
        if self.pending is not None:
            self.buffer.add(self.pending, int(zone_label(row, self.cfg)))
        self.pending = row


def train_predictor(
    kind: str,
    data: PredictionBuffer,
    adapt: AdaptConfig,
    init: dict[str, np.ndarray] | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """Train an SPPN or NN predictor on D2; returns its state and held-out metrics before and
    after (loss, top1, top2)."""
    model = SPPN(adapt.seed) if kind == "sppn" else NNPredictor(adapt.seed)
    if init is not None:
        model.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in init.items()})
    held = data.held_out() if data.n_held_out else None
    metrics: dict[str, float] = {"pairs": float(len(data) + data.n_held_out)}
    if held is not None:
        metrics |= {f"before_{k}": v for k, v in evaluate_predictor(model, *held).items()}
    opt = torch.optim.Adam(model.parameters(), lr=adapt.lr)
    rng = np.random.default_rng(adapt.seed)
    steps = adapt.epochs * max(1, len(data) // adapt.batch)
    for _ in range(steps if len(data) else 0):
        cross_entropy_step(model, opt, *data.sample(adapt.batch, rng))
    if held is not None:
        metrics |= {f"after_{k}": v for k, v in evaluate_predictor(model, *held).items()}
    return predictor_state(model), metrics


def adapt_coach(
    source: str | Path,
    out: str | Path,
    *,
    opponents: Sequence[str],
    matches: int,
    coach: str | None = None,
    name: str | None = None,
    version: str = "1.0.0",
    adapt: AdaptConfig | None = None,
    cfg: ArenaConfig | None = None,
) -> tuple[Path, dict[str, Any]]:
    """Write a bundle with `source`'s controllers and a coach (of kind `coach`, default the
    source's) trained on `matches` games against `opponents`. Returns (path, training record)."""
    adapt = adapt or AdaptConfig()
    src = load_bundle(source)
    if src.manifest.kind != "phrl":
        raise ValueError(f"{source} is a {src.manifest.kind} bundle, not a P-HRL (phrl) one")
    arch = src.manifest.architecture
    coach = coach or arch["coach"]
    if coach not in COACHES:
        raise ValueError(f"unknown coach {coach!r}: expected one of {', '.join(COACHES)}")
    team = load_team(src.manifest, src.files)
    record: dict[str, Any] = {"method": "phrl-coach", "from": f"{src.manifest.name}@"
                              f"{src.manifest.version}", "from_sha256": src.sha256,
                              "coach": coach, "opponents": list(opponents), "matches": matches,
                              **dataclasses.asdict(adapt)}  # fmt: skip
    state = None
    if coach != "rn":
        data = collect_pairs(source, opponents, matches, seed=adapt.seed, cfg=cfg)
        init = team.predictor_state if coach == arch["coach"] else None
        state, metrics = train_predictor(coach, data, adapt, init)
        record |= {k: round(v, 4) for k, v in metrics.items()}
    layers = team.layers
    path = export_phrl_bundle(
        out, layers, coach=coach, predictor_state=state, name=name or Path(out).name,
        version=version, description=f"P-HRL team, {coach} coach on the controllers of "
        f"{record['from']}", training=record, epsilon_m=float(arch.get("epsilon_m", 0.1)),
        t_p=int(arch.get("t_p", 30)), overwrite=True,
    )  # fmt: skip
    controller = arch.get("controller", CONTROLLER)
    (Path(path) / CONTROLLER).write_bytes(src.files[controller])  # the very same bytes
    return Path(path), record
