"""Mutual training (`vsss train rarl`): two saved training runs take turns, each learning
against the other's frozen policy, as the paper trains P-HRL and MATD3 after convergence
(section III, after Pinto et al. 2017, "Robust adversarial reinforcement learning"): in the
first stage the first run trains while the second stays unchanged, in the next the second
trains against the first, and so on.

Each stage resumes a run (`Trainer.resume`, its replay buffer refilled) for `steps` more env
steps with the other run's directory, itself a bundle of its last export, as the opponent; the
run records the stage in its own state (`stages`), so a bundle says what it was trained
against. The method of a run is read from its state, so any two of MADDPG, MATD3 and P-HRL can
be paired.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from pathlib import Path

MAX_STAGES = 20


@dataclasses.dataclass(frozen=True, slots=True)
class Stage:
    """One stage: `learner` trained from `from_step` to `to_step` against `opponent`."""

    index: int
    learner: Path
    opponent: Path
    from_step: int
    to_step: int
    wall_s: float


def run_state(run: Path) -> dict:
    """The saved state of a training run (its training/state.json)."""
    path = Path(run) / "training" / "state.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise ValueError(f"{run} holds no resumable training run: {err}") from None


def run_method(run: Path) -> str:
    """ "maddpg", "matd3" or "phrl": the method of the run saved in `run`."""
    meta = run_state(run)
    if "phrl" in meta.get("extra", {}):
        return "phrl"
    return str(meta["config"]["algo"]["algo"])


def alternate(
    first: Path,
    second: Path,
    *,
    stages: int,
    steps: int,
    on_stage: Callable[[Stage], None] | None = None,
) -> list[Stage]:
    """Train `first` and `second` in turn, `stages` stages of `steps` env steps each, `first`
    learning in stages 0, 2, ... against `second`, and `second` in stages 1, 3, ... against
    `first`. Both must be resumable runs; `on_stage` hears of each stage as it ends."""
    from agents.marl.train import Trainer
    from agents.phrl.train import PhrlTrainer

    first, second = Path(first).resolve(), Path(second).resolve()
    if first == second:
        raise ValueError("mutual training needs two different runs")
    if not 1 <= stages <= MAX_STAGES:
        raise ValueError(f"stages must be between 1 and {MAX_STAGES}, got {stages}")
    if steps < 1:
        raise ValueError(f"steps per stage must be at least 1, got {steps}")
    methods = {run: run_method(run) for run in (first, second)}  # both checked before training
    done = []
    for k in range(stages):
        learner, rival = (first, second) if k % 2 == 0 else (second, first)
        start = int(run_state(learner)["step"])
        cls = PhrlTrainer if methods[learner] == "phrl" else Trainer
        clock = time.perf_counter()
        trainer = cls.resume(learner, steps=start + steps, opponent=str(rival))
        trainer.run()
        stage = Stage(k, learner, rival, start, trainer.step, time.perf_counter() - clock)
        done.append(stage)
        if on_stage is not None:
            on_stage(stage)
    return done
