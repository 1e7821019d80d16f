"""How well an actor fitted on a DAgger run's labelled states predicts the expert on a match
it never saw, by the actor's input features.

    .venv/bin/python bench/clone_holdout.py CLONE.data.npz [--features egocentric]
        [--hidden 256] [--epochs 10] [--matches-per-round 16] [--seed 0]

Reads the labelled transitions a `vsss train clone` run left (`agents.marl.imitate`), holds
out the last match of every round (whole matches: neighbouring states are nearly the same
one), fits three fresh actors (the clone's shape: two hidden layers, tanh out) on the rest
with Adam and a cosine learning-rate decay, and prints, five times during the fit and at its
end, the error on the fitted rows and on the held-out matches (squared error summed over the
two wheels, mean over robots), then the share of the held-out labels' variance explained.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from agents.features import FEATURES, input_size
from agents.marl.imitate import load_data
from agents.marl.networks import BatchedMLP

BATCH = 1024
MATCH_STEPS = 2000


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data")
    parser.add_argument("--features", choices=FEATURES, default="egocentric")
    parser.add_argument("--hidden", type=int, default=256)
    parser.add_argument("--epochs", type=float, default=10.0)
    parser.add_argument("--matches-per-round", type=int, default=16)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    data = load_data(args.data)
    obs, labels = torch.from_numpy(data["obs"]), torch.from_numpy(data["labels"])
    n = len(obs)
    # rows are (step, match) of each round, flattened: a row's match is its index mod matches
    match = np.arange(n) % (MATCH_STEPS * args.matches_per_round) % args.matches_per_round
    held = np.flatnonzero(match == args.matches_per_round - 1)
    fitted = np.flatnonzero(match != args.matches_per_round - 1)
    sizes = [input_size(args.features), args.hidden, args.hidden, 2]
    net = BatchedMLP(3, sizes, tanh_out=True, features=args.features,
                     generator=torch.Generator().manual_seed(args.seed))  # fmt: skip
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    updates = max(1, int(args.epochs * len(fitted) / BATCH))
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(opt, updates)
    rng = np.random.default_rng(args.seed)

    @torch.no_grad()
    def error(rows: np.ndarray) -> float:
        total = 0.0
        for start in range(0, len(rows), 50_000):
            idx = torch.from_numpy(rows[start : start + 50_000])
            pred = net(obs[idx].permute(1, 0, 2))
            total += float(((pred - labels[idx].permute(1, 0, 2)) ** 2).sum(-1).mean(0).sum())
        return total / len(rows)

    print(f"{args.data}: {n} rows, {len(held)} held out ({args.features}, {args.hidden} wide, "
          f"{args.epochs:g} epochs = {updates} updates)")  # fmt: skip
    print("update  fitted error  held-out error  wall s")
    started = time.perf_counter()
    for u in range(updates):
        idx = torch.from_numpy(rng.choice(fitted, BATCH))
        loss = ((net(obs[idx].permute(1, 0, 2)) - labels[idx].permute(1, 0, 2)) ** 2).sum(-1)
        opt.zero_grad(set_to_none=True)
        loss.mean().backward()
        opt.step()
        schedule.step()
        if u % max(1, updates // 5) == 0 or u == updates - 1:
            print(f"{u + 1:>6}  {error(fitted[::20]):12.3f}  {error(held):14.3f}  "
                  f"{time.perf_counter() - started:6.0f}", flush=True)  # fmt: skip
    variance = float(labels[torch.from_numpy(held)].var(dim=0).sum(-1).mean())
    print(f"held-out labels' variance {variance:.3f}; explained {1 - error(held) / variance:.0%}")


if __name__ == "__main__":
    main()
