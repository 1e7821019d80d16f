"""Cloning an expert team into the three robots' actors with DAgger (`vsss train clone`).

DAgger (Ross, Gordon and Bagnell 2011, "A reduction of imitation learning and structured
prediction to no-regret online learning"): iteration 0 lets the expert drive and records, for
every state, the expert's wheel commands; every later iteration lets the student drive (the
actors trained so far, plus exploration noise), asks the expert what it would have done in the
states the student reached, adds those labelled states to the data and fits the student again
on all of it. Plain behaviour cloning only ever sees the expert's own states, so the student
drifts off them and never learns the way back; DAgger's data covers the student's mistakes.

The games are the evaluated game: `match` mode, 2000 steps, the `standard` opening variation,
against a pool of opponents (one drawn per match); `matches` of them a round, played in
lockstep on `arena.vector.VsssVectorEnv`. The expert is any team (built-in or bundle) and
may be privileged: it only labels. After each iteration the student plays `eval_matches`
perturbed matches against each evaluation opponent (`agents.marl.evaluation`); the bundle in
`out` is the best iteration's student (`agents.marl.evaluation.selection_score`: the mean
goal difference over the evaluation opponents), and `out/training/clone.csv` the whole curve.

For the reinforcement-learning stage that starts from the clone (`vsss train matd3 --init
OUT`), the run keeps every labelled transition (observation, the commands applied, the
expert's label, the default rewards, the next observation and whether a goal ended it) in
`data_path(out)`, `OUT.data.npz` beside the bundle directory: hundreds of MB, far past what a
bundle may hold, so outside it. `out/training/clone.json` has the run's configuration and
results.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.export import export_mlp_bundle
from agents.features import check as check_features
from agents.features import input_size
from agents.kinds import MlpTeam
from agents.marl.collect import goal_of
from agents.marl.evaluation import EVAL_OPPONENTS, eval_arena, evaluate, selection_score
from agents.marl.networks import BatchedMLP
from agents.marl.opponents import VectorOpponent
from arena.config import ArenaConfig
from arena.observe import OBS_SIZE
from arena.state import ROBOTS_PER_TEAM
from arena.vector import VsssVectorEnv

N_ROBOTS = ROBOTS_PER_TEAM
CURVE_FIELDS = ("iteration", "samples", "driver", "fit_mse", "holdout_mse", "opponent", "matches",
                "wins", "draws", "losses", "goals_for", "goals_against", "wall_s")  # fmt: skip
DATA_KEYS = ("obs", "actions", "labels", "rewards", "next_obs", "terminal")

# the CloneConfig fields `vsss train clone` has an option for, beside --expert and --seed
CLI_FIELDS = ("opponents", "iterations", "matches", "variation", "hidden", "features", "epochs",
              "noise", "beta", "weight_decay", "eval_matches", "threads")  # fmt: skip

ProgressCallback = Callable[[dict[str, Any]], None]


@dataclasses.dataclass(frozen=True, slots=True)
class CloneConfig:
    """A DAgger run: `expert`, `seed` and the CLI_FIELDS are `vsss train clone` options, the
    rest (the fitting's lr and batch, the evaluation opponents, the match length) are set
    from Python."""

    expert: str = "scripted"  # a built-in team or a bundle path
    opponents: tuple[str, ...] = ("scripted", "chase", "random")  # one drawn per match
    iterations: int = 8
    matches: int = 16  # matches collected per iteration, in lockstep
    variation: str = "standard"
    hidden: int = 256  # the actors' two hidden layers
    features: str = "egocentric"  # what the actors' first layer takes (agents.features)
    lr: float = 1e-3
    weight_decay: float = 0.0
    batch_size: int = 1024
    epochs: float = 3.0  # passes over the aggregated data per iteration
    noise: float = 0.1  # Gaussian noise on the driver's wheel commands
    # the probability that the expert drives a match at a step, per iteration: beta_i =
    # beta ** i (0 gives Ross et al.'s beta_i = [i = 0]: the expert drives only iteration 0)
    beta: float = 0.0
    eval_matches: int = 40
    eval_opponents: tuple[str, ...] = EVAL_OPPONENTS
    seed: int = 0
    threads: int = 1
    match_steps: int = 2000  # tests shorten the games

    def __post_init__(self) -> None:
        for name in ("iterations", "matches", "hidden", "batch_size", "threads", "match_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1")
        for name in ("lr", "epochs"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive")
        if self.weight_decay < 0 or self.noise < 0 or self.eval_matches < 0:
            raise ValueError("weight_decay, noise and eval_matches must not be negative")
        if not 0.0 <= self.beta <= 1.0:
            raise ValueError("beta must be in [0, 1]")
        if not self.opponents:
            raise ValueError("give at least one opponent")
        check_features(self.features)
        eval_arena(self.variation)  # an unknown profile fails here, not after the first round

    def arena(self) -> ArenaConfig:
        return eval_arena(self.variation, self.match_steps)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


class Dataset:
    """The aggregated transitions, grown by whole rounds (arrays of DATA_KEYS)."""

    def __init__(self) -> None:
        self.parts: dict[str, list[np.ndarray]] = {k: [] for k in DATA_KEYS}
        self.arrays: dict[str, np.ndarray] = {}

    def add(self, round_data: dict[str, np.ndarray]) -> None:
        for key in DATA_KEYS:
            self.parts[key].append(round_data[key])
        self.arrays = {k: np.concatenate(v) for k, v in self.parts.items()}

    def __len__(self) -> int:
        return len(self.arrays["obs"]) if self.arrays else 0

    def save(self, path: Path) -> None:
        """Into `path` whole: written beside it, then moved over it."""
        partial = path.with_name(f"{path.name}.partial.npz")
        np.savez(partial, **self.arrays)
        partial.replace(path)


def data_path(out: str | Path) -> Path:
    """Where the clone run writing the bundle `out` keeps its data: OUT.data.npz beside it."""
    out = Path(out)
    return out.with_name(f"{out.name}.data.npz")


def load_data(path: Path) -> dict[str, np.ndarray]:
    """A clone run's data.npz, checked to hold every key with matching lengths."""
    try:
        with np.load(path) as data:
            arrays = {k: data[k] for k in DATA_KEYS}
    except (OSError, KeyError, ValueError) as err:
        raise ValueError(f"{path} is not a clone run's data: {err}") from None
    n = len(arrays["obs"])
    if any(len(v) != n for v in arrays.values()) or arrays["obs"].shape[1:] != (N_ROBOTS, OBS_SIZE):
        raise ValueError(f"{path} holds arrays of mismatched shapes")
    return arrays


class Cloner:
    """A DAgger run into `out` (module docstring)."""

    def __init__(
        self, cfg: CloneConfig, out: Path, *, name: str, progress: ProgressCallback | None = None
    ) -> None:
        self.cfg = cfg
        self.out = Path(out)
        self.name = name
        self.progress = progress
        self.rng = np.random.default_rng(cfg.seed)
        generator = torch.Generator().manual_seed(cfg.seed)
        sizes = [input_size(cfg.features), cfg.hidden, cfg.hidden, 2]
        self.actor = BatchedMLP(N_ROBOTS, sizes, tanh_out=True, generator=generator,
                                features=cfg.features)  # fmt: skip
        self.opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr,
                                    weight_decay=cfg.weight_decay)  # fmt: skip
        self.data = Dataset()
        self.env = VsssVectorEnv(num_envs=cfg.matches, cfg=cfg.arena())
        self.expert = VectorOpponent(cfg.expert, cfg.matches, side="blue")
        self.opponent = VectorOpponent("", cfg.matches, pool=cfg.opponents)
        self.best: tuple | None = None
        self.results: list[dict[str, Any]] = []
        self.wall_s = 0.0

    @property
    def records(self) -> Path:
        return self.out / "training"

    def command(self) -> str:
        """The `vsss train clone` command of this run: its options that differ from the
        defaults (fields with no option, set from Python, are in the manifest's training
        table, not here)."""
        c, base = self.cfg, CloneConfig()
        extra = ""
        for field in dataclasses.fields(c):
            if field.name not in CLI_FIELDS:
                continue
            value = getattr(c, field.name)
            if value != getattr(base, field.name):
                shown = ",".join(value) if isinstance(value, tuple) else value
                extra += f" --{field.name.replace('_', '-')} {shown}"
        return f"vsss train clone --expert {c.expert} --seed {c.seed}{extra} --out {self.out.name}"

    # --- the loop ----------------------------------------------------------------------------
    def run(self) -> Path:
        torch.set_num_threads(self.cfg.threads)
        self.records.mkdir(parents=True, exist_ok=True)
        for iteration in range(self.cfg.iterations):
            started = time.perf_counter()
            beta = self.cfg.beta**iteration  # 0 ** 0 is 1: the expert drives iteration 0
            round_data, driver = self.collect(beta)
            holdout = self.mse(round_data) if len(self.data) else float("nan")
            self.data.add(round_data)
            fit = self.fit()
            results = self.evaluate()
            self.wall_s += time.perf_counter() - started
            self._record(iteration, driver, fit, holdout, results)
            score = selection_score(results, self.cfg.eval_opponents)
            # without evaluations the latest student; else the first, or a better one
            if not results or self.best is None or score > self.best:
                self.best = score
                self.export(iteration, results)
            # every round, so that a run stopped midway still leaves `--init` its data
            self.data.save(data_path(self.out))
            self._write_summary()
        return self.out

    def collect(self, beta: float) -> tuple[dict[str, np.ndarray], str]:
        """One round: `matches` full games, blue driven per step and match by the expert
        (probability `beta`) or the student, every state labelled by the expert."""
        cfg, n, steps = self.cfg, self.cfg.matches, self.cfg.match_steps
        seeds = self.rng.integers(2**31, size=(3, n)).tolist()
        obs, _ = self.env.reset(seed=seeds[0])
        self.expert.start(seeds[1])
        self.opponent.start(seeds[2])
        shape = (steps, n, N_ROBOTS)
        out = {"obs": np.zeros((*shape, OBS_SIZE), np.float32),
               "actions": np.zeros((*shape, 2), np.float32),
               "labels": np.zeros((*shape, 2), np.float32),
               "rewards": np.zeros(shape, np.float32),
               "next_obs": np.zeros((*shape, OBS_SIZE), np.float32),
               "terminal": np.zeros((steps, n), bool)}  # fmt: skip
        for t in range(steps):
            states = [self.env.state(i) for i in range(n)]
            blue, yellow = obs[:, :N_ROBOTS], obs[:, N_ROBOTS:]
            labels = self.expert.act(blue, states)
            drive = labels
            if beta < 1.0:
                student = self.student(blue)
                expert_drives = self.rng.random(n) < beta
                drive = np.where(expert_drives[:, None, None], labels, student)
            if cfg.noise > 0:
                drive = drive + self.rng.normal(0.0, cfg.noise, drive.shape)
            drive = np.clip(drive, -1.0, 1.0).astype(np.float32)
            acts = np.concatenate((drive, self.opponent.act(yellow, states)), axis=1)
            next_obs, rewards, _, _, infos = self.env.step(acts)
            out["obs"][t], out["labels"][t], out["actions"][t] = blue, labels, drive
            out["rewards"][t] = rewards[:, :N_ROBOTS]
            out["next_obs"][t] = next_obs[:, :N_ROBOTS]
            # a goal ends the TD target's horizon; play goes on from the kickoff
            out["terminal"][t] = [goal_of(e) is not None for e in infos["events"]]
            obs = next_obs
        flat = {k: v.reshape(steps * n, *v.shape[2:]) for k, v in out.items()}
        driver = "expert" if beta >= 1.0 else ("student" if beta == 0.0 else f"mixed {beta:.3g}")
        return flat, driver

    @torch.no_grad()
    def student(self, obs: np.ndarray) -> np.ndarray:
        """The student's (n, 3, 2) commands for (n, 3, 40) observations."""
        x = torch.from_numpy(np.ascontiguousarray(obs.transpose(1, 0, 2), dtype=np.float32))
        return self.actor(x).numpy().transpose(1, 0, 2)

    def fit(self) -> float:
        """`epochs` passes of minibatch MSE over the aggregated data; the last pass's mean."""
        cfg, data = self.cfg, self.data.arrays
        n = len(self.data)
        updates = max(1, int(cfg.epochs * n / cfg.batch_size))
        obs = torch.from_numpy(data["obs"])
        labels = torch.from_numpy(data["labels"])
        last, tail = 0.0, max(1, int(n / cfg.batch_size))
        for u in range(updates):
            idx = torch.from_numpy(self.rng.integers(n, size=cfg.batch_size))
            pred = self.actor(obs[idx].permute(1, 0, 2))
            loss = ((pred - labels[idx].permute(1, 0, 2)) ** 2).sum(-1).mean()
            self.opt.zero_grad(set_to_none=True)
            loss.backward()
            self.opt.step()
            if u >= updates - tail:
                last += loss.item() / min(tail, updates)
        return last

    @torch.no_grad()
    def mse(self, data: dict[str, np.ndarray]) -> float:
        """The student's error on labelled data it has not been fitted on (a new round)."""
        pred = self.student(data["obs"])
        return float(((pred - data["labels"]) ** 2).sum(-1).mean())

    def evaluate(self) -> dict[str, dict[str, int]]:
        """The student's `eval_matches` perturbed games against each evaluation opponent."""
        cfg = self.cfg
        if not cfg.eval_matches:
            return {}
        return {name: evaluate(self.team(), matches=cfg.eval_matches, opponent=name,
                               variation=cfg.variation, match_steps=cfg.match_steps)
                for name in cfg.eval_opponents}  # fmt: skip

    def team(self) -> MlpTeam:
        return MlpTeam("student", self.actor.numpy_layers(), "relu", shared=False,
                       features=self.cfg.features)  # fmt: skip

    # --- records ------------------------------------------------------------------------------
    def _record(self, iteration: int, driver: str, fit: float, holdout: float,
                results: dict[str, dict[str, int]]) -> None:  # fmt: skip
        base = {"iteration": iteration, "samples": len(self.data), "driver": driver,
                "fit_mse": round(fit, 6), "holdout_mse": round(holdout, 6),
                "wall_s": round(self.wall_s, 1)}  # fmt: skip
        rows = [{**base, "opponent": name, **r} for name, r in results.items()] or [base]
        path = self.records / "clone.csv"
        new = not path.exists()
        with path.open("a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=CURVE_FIELDS, extrasaction="ignore")
            if new:
                writer.writeheader()
            writer.writerows(rows)
        self.results.append({**base, "results": results})
        if self.progress is not None:
            self.progress({**base, "results": results})

    def export(self, iteration: int, results: dict[str, dict[str, int]]) -> None:
        """The student now as the run's bundle (the best so far)."""
        training = {
            "method": "dagger",
            "command": self.command(),
            "iteration": iteration,
            "samples": len(self.data),
            "wall_s": round(self.wall_s, 1),
            "evaluation": {name: dict(r) for name, r in results.items()},
            **{k: (",".join(v) if isinstance(v, tuple) else v)
               for k, v in self.cfg.to_dict().items()},
        }  # fmt: skip
        actors = [self.actor.sequential(k) for k in range(N_ROBOTS)]
        description = f"DAgger clone of {self.cfg.expert}: `{self.command()}`"
        export_mlp_bundle(actors, self.out, name=self.name, version=f"1.{iteration}.0",
                          author="vsss-league", overwrite=True, training=training,
                          description=description, features=self.cfg.features)  # fmt: skip

    def _write_summary(self) -> None:
        summary = {"config": self.cfg.to_dict(), "command": self.command(),
                   "wall_s": round(self.wall_s, 1), "samples": len(self.data),
                   "data": str(data_path(self.out).resolve()),
                   "iterations": self.results}  # fmt: skip
        (self.records / "clone.json").write_text(json.dumps(summary, indent=1))
