"""Coach-only training with the controllers frozen: the paper's RQ2 adaptation to a new
opponent, the NN and RN ablation coaches that share a P-HRL team's controllers, and our
SPPN-over-deceleration coach on them.

A P-HRL bundle plays `matches` `match`-mode games against the opponent(s), colours
alternating; every T_p steps (or every `stride`) its observation (team frame, robot 0's
row) is stored with the zone the ball is in T_p steps later, skipping windows cut by a
restart (a goal's kickoff or a free ball's re-placement: `WindowPairs`). Each match is one
episode of D2, and whole matches are held out (one in ten, one in `matches` below ten,
chosen by the seed), since the pairs of one match are correlated. The coach's predictor then
trains on the other matches' pairs with cross-entropy and Adam with weight decay (from the
bundle's weights when the kind is the same, else from a fresh init), stopping early once the
held-out loss has not improved for `patience` epochs and keeping the best epoch's weights.
The record reports its held-out accuracy before and after, beside two physics baselines on
the same pairs (`baseline_accuracies`). The new bundle keeps the controllers' file byte for
byte.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.bundle import load_bundle
from agents.phrl.bundle import CONTROLLER, export_phrl_bundle, load_team
from agents.phrl.d2 import PredictionBuffer, WindowPairs
from agents.phrl.predict import baseline_accuracies
from agents.phrl.sppn import (
    cross_entropy_step,
    evaluate_predictor,
    new_predictor,
    predictor_state,
)
from agents.phrl.team import COACHES
from agents.play import Fixture, play_matches
from agents.registry import make_team
from arena.config import ArenaConfig
from arena.match import StepResult
from arena.variation import profile_name

log = logging.getLogger(__name__)

# matches per held-out match, fewer when fewer are played (see `collect_pairs`)
HOLDOUT_EVERY = 10


@dataclasses.dataclass(frozen=True, slots=True)
class AdaptConfig:
    """How the coach trains on the collected pairs (our choices: the paper gives none).

    `epochs` is a ceiling: training stops once the held-out loss has gone `patience` epochs
    without a new best. `weight_decay` is Adam's (an L2 term added to the gradient).
    """

    epochs: int = 30
    batch: int = 256
    lr: float = 3e-4
    seed: int = 0
    weight_decay: float = 1e-4
    patience: int = 5

    def __post_init__(self) -> None:
        for name, low in (("epochs", 0), ("batch", 1), ("patience", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"AdaptConfig.{name} must be an integer >= {low}, got {value!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ValueError(f"AdaptConfig.seed must be an integer, got {self.seed!r}")
        for name in ("lr", "weight_decay"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"AdaptConfig.{name} must be a number, got {value!r}")
        if not (math.isfinite(self.lr) and self.lr > 0):
            raise ValueError(f"AdaptConfig.lr must be finite and > 0, got {self.lr!r}")
        if not (math.isfinite(self.weight_decay) and self.weight_decay >= 0):
            raise ValueError(
                f"AdaptConfig.weight_decay must be finite and >= 0, got {self.weight_decay!r}"
            )


def collect_pairs(
    bundle: str | Path,
    opponents: Sequence[str],
    matches: int,
    *,
    seed: int = 0,
    cfg: ArenaConfig | None = None,
    stride: int | None = None,
) -> PredictionBuffer:
    """D2 from `matches` games of the bundle's team against the opponents in turn, each
    match an episode. Every `HOLDOUT_EVERY`-th match is held out (every `matches`-th when
    fewer are played, so that two or more give a held-out set); which matches those are is
    a permutation drawn from `seed`, so they are not all against the same opponent or in the
    same colours. One match gives no held-out pairs. A window starts every `stride` steps
    (`WindowPairs`; default every T_p)."""
    if matches < 1 or not opponents:
        raise ValueError("collecting the coach's data needs at least one match and opponent")
    cfg = cfg or ArenaConfig()
    team = make_team(bundle)
    t_p = team.coach.machine.t_p
    stride = t_p if stride is None else stride
    if isinstance(stride, bool) or not isinstance(stride, int) or not 1 <= stride <= t_p:
        raise ValueError(f"stride must be an integer between 1 and T_p = {t_p}, got {stride!r}")
    rivals = [make_team(o) for o in opponents]
    teams = [team, *rivals]
    fixtures = []
    for i in range(matches):
        rival = 1 + i % len(rivals)
        ours_blue = (i // len(rivals)) % 2 == 0
        fixtures.append(Fixture(0 if ours_blue else rival, rival if ours_blue else 0, seed + i))
    sides = ["blue" if f.blue == 0 else "yellow" for f in fixtures]
    capacity = max(1, matches * cfg.steps_per_match // stride + 1)
    every = max(2, min(HOLDOUT_EVERY, matches))
    buffer = PredictionBuffer(capacity, holdout_every=every, held_capacity=capacity)
    episodes = np.random.default_rng(seed).permutation(matches).tolist()
    windows = [WindowPairs(t_p, cfg, buffer, episode=e, stride=stride) for e in episodes]

    def observe(i: int, result: StepResult) -> None:
        restart = result.restarted or result.goal is not None
        windows[i].see(result.state.step, result.obs(sides[i])[0], restart=restart)

    play_matches(teams, fixtures, cfg=cfg, on_step=observe)
    return buffer


@dataclasses.dataclass(frozen=True, slots=True)
class FitHistory:
    """How `fit_predictor` went: epochs trained, the epoch whose weights were kept (0: the
    initial ones, when no epoch ran), and the held-out loss before training and after each
    epoch (empty without held-out pairs)."""

    epochs_run: int
    best_epoch: int
    held_losses: tuple[float, ...]


def predictor_optimizer(model: torch.nn.Module, adapt: AdaptConfig) -> torch.optim.Adam:
    """Adam over the model's parameters with `adapt`'s learning rate and weight decay."""
    return torch.optim.Adam(model.parameters(), lr=adapt.lr, weight_decay=adapt.weight_decay)


def fit_predictor(model: torch.nn.Module, data: PredictionBuffer, adapt: AdaptConfig) -> FitHistory:
    """Train `model` in place on D2's training pairs, up to `adapt.epochs` epochs of
    len(data) // batch minibatches (drawn with replacement), with early stopping: after each
    epoch the held-out loss is measured, training stops once `adapt.patience` epochs in a row
    have not beaten the best epoch so far, and that epoch's weights are loaded back. The
    initial weights are not a candidate (adapting always trains; the loss before training is
    `held_losses[0]`, to compare). Without held-out pairs every epoch runs and the last
    weights stay."""
    opt = predictor_optimizer(model, adapt)
    rng = np.random.default_rng(adapt.seed)
    held = data.held_out() if data.n_held_out else None
    steps = max(1, len(data) // adapt.batch) if len(data) else 0
    losses = [] if held is None else [evaluate_predictor(model, *held)["loss"]]
    best_epoch, best_loss, best = 0, math.inf, _snapshot(model)
    epoch = 0
    while steps and epoch < adapt.epochs and (held is None or epoch - best_epoch < adapt.patience):
        for _ in range(steps):
            cross_entropy_step(model, opt, *data.sample(adapt.batch, rng))
        epoch += 1
        if held is not None:
            losses.append(evaluate_predictor(model, *held)["loss"])
            if losses[-1] < best_loss:
                best_epoch, best_loss, best = epoch, losses[-1], _snapshot(model)
    if held is None:
        log.warning("no held-out pairs: the predictor trained %d epochs without early stopping",
                    epoch)  # fmt: skip
        return FitHistory(epochs_run=epoch, best_epoch=epoch, held_losses=())
    model.load_state_dict(best)
    return FitHistory(epochs_run=epoch, best_epoch=best_epoch, held_losses=tuple(losses))


def _snapshot(model: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in model.state_dict().items()}


def train_predictor(
    kind: str,
    data: PredictionBuffer,
    adapt: AdaptConfig,
    init: dict[str, np.ndarray] | None = None,
    *,
    t_p: int = 30,
) -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """Train an SPPN, NN or SPPN-over-deceleration predictor (of `t_p` steps) on D2
    (`fit_predictor`); returns its state and metrics: the pairs, held-out loss, top1 and top2
    before and after, the epochs run and the epoch kept."""
    model = new_predictor(kind, adapt.seed, t_p=t_p)
    if init is not None:
        model.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in init.items()})
    held = data.held_out() if data.n_held_out else None
    metrics: dict[str, float] = {
        "pairs": float(len(data) + data.n_held_out),
        "held_out_pairs": float(data.n_held_out),
        "held_out_episodes": float(len(np.unique(data.episodes(held_out=True)))),
    }
    if held is not None:
        metrics |= {f"before_{k}": v for k, v in evaluate_predictor(model, *held).items()}
    history = fit_predictor(model, data, adapt)
    metrics |= {"epochs_run": float(history.epochs_run), "best_epoch": float(history.best_epoch)}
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
    stride: int | None = None,
) -> tuple[Path, dict[str, Any]]:
    """Write a bundle with `source`'s controllers and a coach (of kind `coach`, default the
    source's) trained on `matches` games against `opponents`, a D2 window every `stride` steps
    (`collect_pairs`; default every T_p). Returns (path, training record)."""
    adapt, cfg = adapt or AdaptConfig(), cfg or ArenaConfig()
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
                              "stride": stride or team.coach.machine.t_p,
                              "variation": profile_name(cfg.variation) or "custom",
                              **dataclasses.asdict(adapt)}  # fmt: skip
    state = None
    if coach != "rn":
        data = collect_pairs(source, opponents, matches, seed=adapt.seed, cfg=cfg, stride=stride)
        init = team.predictor_state if coach == arch["coach"] else None
        state, metrics = train_predictor(coach, data, adapt, init, t_p=team.coach.machine.t_p)
        if data.n_held_out:  # the baselines, on the pairs the predictor is scored on
            obs, labels = (t.numpy() for t in data.held_out())
            metrics |= baseline_accuracies(obs, labels, cfg=cfg, t_p=team.coach.machine.t_p)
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
