"""`vsss train phrl-adapt`: a P-HRL team's coach fitted again, its controllers frozen."""

from __future__ import annotations

import enum
from pathlib import Path
from typing import Annotated

import typer

from cli.common import console


class CoachKind(enum.StrEnum):
    SPPN = "sppn"
    NN = "nn"
    RN = "rn"
    SPPN_DECEL = "sppn-decel"


def phrl_adapt_command(
    source: Annotated[Path, typer.Option("--from", help="the P-HRL bundle to start from")],
    opponent: Annotated[
        str, typer.Option(help="opponent(s) to adapt to: comma-separated agents or bundles")
    ],
    matches: Annotated[int, typer.Option(help="matches of 2000 steps to learn from")] = 10,
    out: Annotated[Path | None, typer.Option(help="bundle to write (default FROM-adapted)")] = (
        None
    ),
    coach: Annotated[
        CoachKind | None,
        typer.Option(
            help="coach kind (default the source's; nn and rn are the paper's ablations, "
            "sppn-decel the SPPN mixed with constant deceleration)"
        ),  # fmt: skip
    ] = None,
    stride: Annotated[
        int | None, typer.Option(help="a pair every STRIDE steps, 1 to T_p (default T_p)")
    ] = None,
    variation: Annotated[str, typer.Option(help="opening variation of every game")] = "standard",
    epochs: Annotated[int, typer.Option(help="most passes over the collected pairs")] = 30,
    patience: Annotated[
        int, typer.Option(help="stop after this many epochs without a better held-out loss")
    ] = 5,
    weight_decay: Annotated[float, typer.Option(help="Adam weight decay")] = 1e-4,
    seed: Annotated[int, typer.Option(help="seed of the matches and the training")] = 0,
    name: Annotated[str | None, typer.Option(help="bundle name (default: --out's)")] = None,
) -> None:
    """Train only the coach of a P-HRL team, its controllers frozen (the paper's RQ2): play
    MATCHES games against the opponent, then fit the coach's zone predictor to them."""
    from agents.manifest import BundleError
    from agents.phrl.adapt import AdaptConfig, adapt_coach
    from arena.config import ArenaConfig
    from arena.variation import profile

    target = out or source.with_name(f"{source.name}-adapted")
    opponents = [o.strip() for o in opponent.split(",") if o.strip()]
    try:
        if target.exists() and any(target.iterdir()):
            raise ValueError(f"{target} is not empty: choose another --out")
        path, record = adapt_coach(
            source, target, opponents=opponents, matches=matches,
            coach=None if coach is None else coach.value, name=name,
            adapt=AdaptConfig(epochs=epochs, seed=seed, patience=patience,
                              weight_decay=weight_decay),
            cfg=ArenaConfig(variation=profile(variation)), stride=stride,
        )  # fmt: skip
    except (ValueError, BundleError, OSError) as err:
        console.print(str(err), style="red", soft_wrap=True, markup=False)
        raise typer.Exit(2) from None
    held = ""
    if "after_top1" in record:
        held = (f", held-out top-1 {record['before_top1']:.2f} -> {record['after_top1']:.2f}, "
                f"top-2 {record['before_top2']:.2f} -> {record['after_top2']:.2f}")  # fmt: skip
    console.print(f"bundle written: {path} ({record['coach']} coach, {matches} matches{held})",
                  soft_wrap=True, markup=False)  # fmt: skip
    if "decel_top1" in record:
        console.print(
            f"baselines on the same pairs: persistence top-1 {record['persistence_top1']:.2f}, "
            f"top-2 {record['persistence_top2']:.2f}; constant deceleration top-1 "
            f"{record['decel_top1']:.2f}, top-2 {record['decel_top2']:.2f} (epochs run "
            f"{record['epochs_run']:.0f}, best {record['best_epoch']:.0f})",
            soft_wrap=True, markup=False,
        )  # fmt: skip
