"""Can a learned zone predictor beat constant deceleration on the D2 pairs of real play?

    .venv/bin/python bench/sppn_inputs.py [--matches 30] [--seed 11] [--bundle B] [--rival R]

Collects D2 from `matches` games of a P-HRL bundle against the rival(s) under the `standard`
variation, a window at every step (`collect_pairs(..., stride=1)`), whole matches held out,
and fits four predictors with Adam (lr 1e-3, weight decay 1e-4), early stopping on the
held-out loss (patience 5), the best epoch kept:

- `sppn`: the paper's SPPN on the observation row (`fit_predictor`, as training and
  adaptation fit it);
- `sppn+decel`: the SPPN's logits plus those of a 2 -> 128 -> 128 -> 36 net over the point
  constant deceleration predicts (`ball_extrapolation`, normalised), trained together;
- `decel-net`: that net alone;
- `sppn-decel`: the coach kind of that name (`DecelSPPN`): the SPPN mixed with a
  distribution around the deceleration point, the mixing weight and the spread learned,
  fitted as the SPPN is (`fit_predictor`).

Prints the held-out pairs, the two baselines' top-1 and top-2 on them, and each predictor's
epochs, best epoch, held-out loss, top-1 and top-2.
"""

from __future__ import annotations

import argparse
import copy

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from agents.phrl.adapt import AdaptConfig, collect_pairs, fit_predictor
from agents.phrl.predict import POS_NORM_M, ball_extrapolation, baseline_accuracies
from agents.phrl.sppn import SPPN, DecelSPPN, evaluate_predictor
from arena.config import ArenaConfig
from arena.variation import profile

FIT = AdaptConfig(epochs=40, lr=1e-3, weight_decay=1e-4, patience=5)


def point_net() -> nn.Module:
    return nn.Sequential(nn.Linear(2, 128), nn.ReLU(), nn.Linear(128, 128), nn.ReLU(),
                         nn.Linear(128, 36))  # fmt: skip


class WithDecel(nn.Module):
    """SPPN logits plus a net's over the deceleration point (the row's last two columns)."""

    def __init__(self) -> None:
        super().__init__()
        self.sppn, self.point = SPPN(FIT.seed), point_net()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.sppn(x[:, :-2]) + self.point(x[:, -2:])


def fit_arrays(model: nn.Module, x, y, hx, hy) -> tuple[int, int, dict[str, float]]:
    """`fit_predictor`'s schedule on plain arrays (its buffer holds observation rows only)."""
    opt = torch.optim.Adam(model.parameters(), lr=FIT.lr, weight_decay=FIT.weight_decay)
    rng = np.random.default_rng(FIT.seed)
    best, best_epoch, best_loss, epoch = copy.deepcopy(model.state_dict()), 0, np.inf, 0
    while epoch < FIT.epochs and epoch - best_epoch < FIT.patience:
        for _ in range(len(y) // FIT.batch):
            i = torch.from_numpy(rng.integers(0, len(y), FIT.batch))
            loss = F.cross_entropy(model(x[i]), y[i])
            opt.zero_grad()
            loss.backward()
            opt.step()
        epoch += 1
        held = evaluate_predictor(model, hx, hy)["loss"]
        if held < best_loss:
            best, best_epoch, best_loss = copy.deepcopy(model.state_dict()), epoch, held
    model.load_state_dict(best)
    return epoch, best_epoch, evaluate_predictor(model, hx, hy)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--matches", type=int, default=30)
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--bundle", default="agents/bundles/paper/phrl-s0")
    parser.add_argument("--rival", default="agents/bundles/paper/matd3-s0,scripted")
    args = parser.parse_args()
    torch.set_num_threads(1)
    cfg = ArenaConfig(variation=profile("standard"))
    data = collect_pairs(args.bundle, args.rival.split(","), args.matches, seed=args.seed,
                         cfg=cfg, stride=1)  # fmt: skip
    (x, y), (hx, hy) = data.training(), data.held_out()
    base = baseline_accuracies(hx.numpy(), hy.numpy(), cfg=cfg, t_p=30)
    matches = len(np.unique(data.episodes(held_out=True)))
    print(f"{len(y)} training pairs, {len(hy)} held out ({matches} matches); persistence "
          f"top-1 {base['persistence_top1']:.3f} (top-2 {base['persistence_top2']:.3f}), "
          f"constant deceleration {base['decel_top1']:.3f} "
          f"({base['decel_top2']:.3f})")  # fmt: skip

    def point(obs: torch.Tensor) -> torch.Tensor:
        return torch.from_numpy((ball_extrapolation(obs.numpy(), cfg, t_p=30) / POS_NORM_M)
                                .astype(np.float32))  # fmt: skip

    model = SPPN(FIT.seed)
    history = fit_predictor(model, data, FIT)
    held = evaluate_predictor(model, hx, hy)
    rows = [("sppn", history.epochs_run, history.best_epoch, held)]
    rows.append(("sppn+decel", *fit_arrays(WithDecel(), torch.cat([x, point(x)], 1), y,
                                           torch.cat([hx, point(hx)], 1), hy)))  # fmt: skip
    rows.append(("decel-net", *fit_arrays(point_net(), point(x), y, point(hx), hy)))
    mixed = DecelSPPN(FIT.seed)
    history = fit_predictor(mixed, data, FIT)
    rows.append(("sppn-decel", history.epochs_run, history.best_epoch,
                 evaluate_predictor(mixed, hx, hy)))  # fmt: skip
    for name, epochs, best, m in rows:
        print(f"{name:<11} epochs {epochs:>2} (best {best:>2})  held-out loss {m['loss']:.3f}"
              f"  top-1 {m['top1']:.3f}  top-2 {m['top2']:.3f}")  # fmt: skip


if __name__ == "__main__":
    main()
