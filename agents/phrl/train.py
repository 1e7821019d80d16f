"""Training P-HRL (paper Algorithm 1): the coach's SPPN and the robot controllers in parallel.

`PhrlTrainer` is the MADDPG trainer (`agents.marl.train.Trainer`) with the coach plugged into
its hooks, so the loop, records, evaluation, checkpoints and resume are the same code:

- Each step the coach decides from the team's observation (`agents.phrl.coach.Coach`, with
  the live SPPN as its predictor); the controllers act on (o_k, g_k) (Eq. 5).
- The env's reward gets Eq. 1's subtask reward as an extra term (`SubtaskReward`), so each
  transition's reward is r + r^g, the target of Eq. 4; D1 (the replay buffer) stores g and
  the next step's g' with each transition.
- At every step of an episode (`d2_stride`) the observation goes to D2 (`PredictionBuffer`),
  labelled with the zone the ball is in T_p steps later. Every tenth episode is held out
  whole (pairs of one episode are correlated, so holding out single pairs flattered the
  accuracy). Every `sppn_fit_every` env steps the SPPN is refitted on D2 from its current
  weights (`agents.phrl.adapt.fit_predictor`: Adam with weight decay, stopped early on the
  held-out loss, the best epoch's weights kept); the metrics record its held-out loss and
  top-1 / top-2 accuracy beside the persistence and constant-deceleration baselines' top-1
  on the same pairs. Runs saved before these settings resume as they trained: one pair per
  T_p window and one SPPN step on a D2 minibatch with every controller update.

- In the evaluated game (`--arena match`, the default) play goes on after goals and free
  balls, whose restarts re-place the bodies: no D2 pair spans one (`WindowPairs`, as in coach
  adaptation).
- Demonstrations (the scripted team driving, `--demo-steps`) are relabelled when sampled:
  their g, g' and r^g become what the current coach would set
  (`agents.phrl.coach.relabel_demonstrations`), rather than the untrained coach's of
  collection time.

With `--envs N` (the vector env) each match has its own coach, decisions and D2 chain, and
r^g is added by the trainer (`vector_rewards`, the same formula as the term's) rather than by
the env, since the targets differ from match to match.

What is not in a checkpoint, as for the controllers' replay buffer: D2 (refilled after a
resume). The SPPN's weights and its Adam state are.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.base import Team
from agents.marl.algo import load_adam, save_adam
from agents.marl.train import METRICS, ProgressCallback, TrainConfig, Trainer
from agents.phrl.adapt import AdaptConfig, fit_predictor
from agents.phrl.bundle import export_phrl_bundle
from agents.phrl.coach import (
    COND_DIM,
    EPSILON_M,
    T_P,
    Coach,
    CoachState,
    SubtaskReward,
    relabel_demonstrations,
)
from agents.phrl.d2 import PredictionBuffer, WindowPairs
from agents.phrl.predict import baseline_accuracies
from agents.phrl.sppn import (
    PREDICTOR_CLASSES,
    cross_entropy_step,
    evaluate_predictor,
    new_predictor,
)
from agents.phrl.sppn import predictor_state as sppn_state
from agents.phrl.team import PhrlTeam
from arena.config import ArenaConfig
from arena.rewards import DEFAULT_TERMS, RewardTerm
from arena.state import WorldState

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True, slots=True)
class PhrlConfig:
    """The coach's settings; the paper's where it gives them (T_p, the zones, the SPPN's size)."""

    t_p: int = T_P
    epsilon_m: float = EPSILON_M
    # the coach's predictor: the paper's SPPN, or ours, the SPPN mixed with constant
    # deceleration ("sppn-decel", `agents.phrl.sppn.DecelSPPN`); "nn" is the paper's ablation
    coach: str = "sppn"
    subtask_weight: float = 1.0  # Eq. 4 adds r^g to r unweighted
    sppn_lr: float = 1e-3  # ours: the paper gives none for the SPPN
    sppn_batch: int = 256  # ours
    d2_capacity: int = 200_000
    # relabel each sampled demonstration with the current coach (`relabel_demonstrations`);
    # runs saved before it existed kept the labels of collection time
    relabel_demos: bool = True
    # a D2 window starts every `d2_stride` steps (`WindowPairs`): 1, every step, gives T_p
    # times the pairs of the one-per-window stride T_p that runs saved before it used
    d2_stride: int = 1
    # every `sppn_fit_every` env steps the SPPN is refitted on D2 (`fit_predictor`: up to
    # `sppn_epochs` epochs, Adam with `sppn_weight_decay`, stopped once the held-out loss has
    # gone `sppn_patience` epochs without a new best, the best epoch kept); 0: one step on a
    # D2 minibatch with every controller update and no hold-out check, as runs saved before
    sppn_fit_every: int = 2500
    sppn_epochs: int = 30
    sppn_weight_decay: float = 1e-4
    sppn_patience: int = 5

    def __post_init__(self) -> None:
        if self.coach not in PREDICTOR_CLASSES:
            raise ValueError(f"the coach must be one of {', '.join(PREDICTOR_CLASSES)}, got "
                             f"{self.coach!r}")  # fmt: skip
        if self.t_p < 1 or not self.epsilon_m > 0 or self.sppn_batch < 1 or self.d2_capacity < 1:
            raise ValueError("t_p, epsilon_m, sppn_batch and d2_capacity must be positive")
        if not 1 <= self.d2_stride <= self.t_p:
            raise ValueError(f"d2_stride must be between 1 and t_p, got {self.d2_stride}")
        if self.sppn_fit_every < 0 or self.sppn_epochs < 1 or self.sppn_patience < 1:
            raise ValueError("sppn_fit_every must be >= 0, sppn_epochs and sppn_patience >= 1")
        if not (math.isfinite(self.sppn_weight_decay) and self.sppn_weight_decay >= 0):
            raise ValueError(f"sppn_weight_decay must be a finite number >= 0, got "
                             f"{self.sppn_weight_decay}")  # fmt: skip
        if not (math.isfinite(self.subtask_weight) and self.subtask_weight >= 0):
            raise ValueError(f"subtask_weight must be a finite number >= 0, got "
                             f"{self.subtask_weight}")  # fmt: skip
        if not (math.isfinite(self.sppn_lr) and self.sppn_lr > 0):
            raise ValueError(f"sppn_lr must be a finite number > 0, got {self.sppn_lr}")


class PhrlTrainer(Trainer):
    """Algorithm 1 on the MADDPG trainer's loop (see the module docstring)."""

    metric_fields = (*METRICS, "sppn_loss", "sppn_top1", "sppn_top2", "d2_pairs",
                     "persistence_top1", "decel_top1")  # fmt: skip

    def __init__(
        self,
        cfg: TrainConfig,
        out: Path,
        *,
        name: str,
        progress: ProgressCallback | None = None,
        phrl: PhrlConfig | None = None,
    ) -> None:
        if cfg.algo.algo != "maddpg":
            raise ValueError("P-HRL's controllers are MADDPG (paper II.D)")
        if cfg.init:
            raise ValueError("P-HRL's controllers take a subtask input: --init cannot start them")
        cfg = dataclasses.replace(cfg, algo=dataclasses.replace(cfg.algo, cond_dim=COND_DIM))
        self.phrl = phrl or PhrlConfig()
        self.subtask_term = SubtaskReward(team="blue", weight=self.phrl.subtask_weight)
        self.sppn = new_predictor(self.phrl.coach, cfg.seed, t_p=self.phrl.t_p)
        self.sppn_opt = torch.optim.Adam(self.sppn.parameters(), lr=self.phrl.sppn_lr)
        self.d2 = PredictionBuffer(self.phrl.d2_capacity)
        self.arena = ArenaConfig()
        # one coach per match (match 0 alone in the single env), and each match's state
        self.coaches = [self._coach() for _ in range(cfg.envs)]
        self.decisions: list[CoachState | None] = [None] * cfg.envs
        self._sppn_loss = float("nan")
        self._next_fit = self.phrl.sppn_fit_every  # the env step of the next refit
        self._fits = 0  # refits so far, for the fit's seed
        self._episode_t = [0] * cfg.envs
        # each match's D2 pairs of its current episode (cut at restarts in match mode)
        self._windows: list[WindowPairs | None] = [None] * cfg.envs
        super().__init__(cfg, out, name=name, progress=progress)

    def _coach(self) -> Coach:
        return Coach(self._predict, epsilon_m=self.phrl.epsilon_m, t_p=self.phrl.t_p,
                     cfg=self.arena)  # fmt: skip

    @torch.no_grad()
    def _predict(self, row: np.ndarray) -> np.ndarray:
        x = torch.from_numpy(np.asarray(row, dtype=np.float32)[None])
        return self.sppn.probs(x)[0].double().numpy()

    def command(self, *, resume: bool = False) -> str:
        """The MADDPG trainer's command, with the coach's options that differ from their
        defaults (a new run's: a resumed stage keeps its run's)."""
        out = super().command(resume=resume)
        if resume:
            return out
        base = PhrlConfig()
        extra = "".join(f" --{key.replace('_', '-')} {getattr(self.phrl, key)}"
                        for key in ("coach", "subtask_weight")
                        if getattr(self.phrl, key) != getattr(base, key))  # fmt: skip
        return out.replace(" --out ", f"{extra} --out ", 1)

    # --- the hooks ---------------------------------------------------------------------------
    @property
    def method(self) -> str:
        return "phrl"

    def buffer_extras(self) -> dict[str, tuple[int, ...]]:
        return {"cond": (3, COND_DIM), "next_cond": (3, COND_DIM)}

    def reward_terms(self) -> tuple[RewardTerm, ...]:
        return (*DEFAULT_TERMS, self.subtask_term)

    def vector_reward_terms(self) -> tuple[RewardTerm, ...]:
        return DEFAULT_TERMS  # r^g: `vector_rewards`

    def begin_episode(self, obs: np.ndarray, *, match: int = 0) -> None:
        # D2 holds out whole episodes: each match's pairs carry the id of its episode
        window = WindowPairs(self.phrl.t_p, self.arena, self.d2, episode=self.d2.new_episode(),
                             stride=self.phrl.d2_stride)  # fmt: skip
        window.see(0, obs[0], restart=False)
        self._windows[match] = window
        self.coaches[match].reset()
        self._decide(obs, match)
        self._episode_t[match] = 0

    def _decide(self, obs: np.ndarray, match: int) -> CoachState:
        decision = self.decisions[match] = self.coaches[match].step(obs)
        if match == 0:  # the single env's r^g of the coming step (and the demonstrations')
            self.subtask_term.targets = decision.targets
        return decision

    def _decision(self, match: int) -> CoachState:
        decision = self.decisions[match]
        assert decision is not None, "begin_episode first"
        return decision

    def policy(self, obs: np.ndarray, noise: float) -> np.ndarray:
        cond = self._decision(0).cond
        return self.learner.act(obs, noise=noise, rng=self.rng, cond=cond)

    def policy_batch(self, obs: np.ndarray, noise: float) -> np.ndarray:
        cond = np.stack([self._decision(i).cond for i in range(len(obs))])
        return self.learner.act_batch(obs, noise=noise, rng=self.rng, cond=cond)

    def vector_rewards(
        self, rewards: np.ndarray, states: list[WorldState], shaped: np.ndarray, offset: int = 0
    ) -> np.ndarray:
        # Eq. 4's r + r^g, with each match's targets of the step just taken (the term adds
        # r^g after the default terms in the single env: the same sum, in the same order)
        out = np.array(rewards, dtype=np.float64)
        for i in np.flatnonzero(shaped).tolist():
            out[i] += self.subtask_term.value(states[i], self._decision(offset + i).targets)
        return out

    def extras(
        self,
        next_obs: np.ndarray,
        done: bool,
        *,
        demo: bool,
        match: int = 0,
        restart: bool = False,
    ) -> dict[str, np.ndarray]:
        cond = self._decision(match).cond
        nxt = self._decide(next_obs, match)
        self._episode_t[match] += 1
        window = self._windows[match]
        if not demo and window is not None:  # T_p-step pairs, none across a restart
            window.see(self._episode_t[match], next_obs[0], restart=restart)
        return {"cond": cond, "next_cond": nxt.cond}

    def update(self, demo: dict[str, Any] | None, *, actor: bool = True) -> dict[str, float]:
        if demo is not None and self.phrl.relabel_demos:
            demo = self._relabelled(demo)
        losses = super().update(demo, actor=actor)
        if not self.phrl.sppn_fit_every:
            if len(self.d2) >= self.phrl.sppn_batch:
                obs, labels = self.d2.sample(self.phrl.sppn_batch, self.rng)
                self._sppn_loss = cross_entropy_step(self.sppn, self.sppn_opt, obs, labels)
        elif self.step >= self._next_fit:
            self._refit()
        return losses

    def _refit(self) -> None:
        """Refit the SPPN on D2 (`fit_predictor`, from its current weights), or wait for the
        next update while D2 holds no held-out episode or less than a batch to train on: early
        stopping needs the one and an epoch the other."""
        if not self.d2.n_held_out or len(self.d2) < self.phrl.sppn_batch:
            return
        fit = AdaptConfig(epochs=self.phrl.sppn_epochs, batch=self.phrl.sppn_batch,
                          lr=self.phrl.sppn_lr, seed=self.cfg.seed * 1_000_003 + self._fits,
                          weight_decay=self.phrl.sppn_weight_decay,
                          patience=self.phrl.sppn_patience)  # fmt: skip
        history = fit_predictor(self.sppn, self.d2, fit)
        self._sppn_loss = history.held_losses[history.best_epoch]
        self._fits += 1
        self._next_fit = self.step + self.phrl.sppn_fit_every
        log.info("step %d: SPPN refitted on %d pairs, %d epochs (kept %d), held-out loss "
                 "%.3f -> %.3f", self.step, len(self.d2), history.epochs_run,
                 history.best_epoch, history.held_losses[0], self._sppn_loss)  # fmt: skip

    @torch.no_grad()
    def _relabelled(self, demo: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The demonstration minibatch with g, g' and r^g of the current coach."""
        probs = self.sppn.probs(demo["obs"][:, 0]).double().numpy()
        next_probs = self.sppn.probs(demo["next_obs"][:, 0]).double().numpy()
        arrays = {k: v.numpy() for k, v in demo.items()}
        out = relabel_demonstrations(arrays, probs, next_probs, weight=self.phrl.subtask_weight,
                                     epsilon_m=self.phrl.epsilon_m, cfg=self.arena)  # fmt: skip
        return {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in out.items()}

    def extra_metrics(self) -> dict[str, float]:
        nan = float("nan")
        out = {"sppn_loss": self._sppn_loss, "sppn_top1": nan, "sppn_top2": nan,
               "d2_pairs": len(self.d2) + self.d2.n_held_out}  # fmt: skip
        out |= {"persistence_top1": nan, "decel_top1": nan}
        if self.d2.n_held_out:
            obs, labels = self.d2.held_out()
            held = evaluate_predictor(self.sppn, obs, labels)
            out |= {"sppn_top1": held["top1"], "sppn_top2": held["top2"]}
            base = baseline_accuracies(obs.numpy(), labels.numpy(), cfg=self.arena,
                                       t_p=self.phrl.t_p)  # fmt: skip
            out |= {k: base[k] for k in ("persistence_top1", "decel_top1")}
        return out

    def eval_team(self) -> Team:
        return PhrlTeam("learner", self.learner.actor.numpy_layers(), coach=self.phrl.coach,
                        predictor_state=sppn_state(self.sppn), epsilon_m=self.phrl.epsilon_m,
                        t_p=self.phrl.t_p)  # fmt: skip

    def export(self, training: dict[str, Any], out: Path | None = None) -> None:
        training = {**training, **dataclasses.asdict(self.phrl)}
        export_phrl_bundle(
            out or self.out,
            self.learner.actor.numpy_layers(),
            coach=self.phrl.coach,
            predictor_state=sppn_state(self.sppn),
            name=self.name,
            version=self.version,
            description=f"P-HRL team ({self.phrl.coach} coach) trained with "
            f"`{self.stages[0]['command']}`",
            training=training,
            epsilon_m=self.phrl.epsilon_m,
            t_p=self.phrl.t_p,
            overwrite=True,
        )

    def extra_state(self) -> tuple[dict[str, Any], dict[str, Any]]:
        tensors = {f"sppn.{k}": v.detach().clone().contiguous()
                   for k, v in self.sppn.state_dict().items()}  # fmt: skip
        meta = {"phrl": dataclasses.asdict(self.phrl),
                "sppn_opt": save_adam(self.sppn_opt, "sppn_opt", tensors),
                "sppn_fits": self._fits, "sppn_next_fit": self._next_fit}  # fmt: skip
        return tensors, meta

    def load_extra_state(self, tensors: dict[str, Any], meta: dict[str, Any]) -> None:
        if "phrl" not in meta:
            raise ValueError("this run's state holds no P-HRL coach: resume it with its method")
        # what a run saved before a setting existed did: keep it on resume
        before = {"relabel_demos": False, "d2_stride": meta["phrl"].get("t_p", T_P),
                  "sppn_fit_every": 0}  # fmt: skip
        self.phrl = PhrlConfig(**{**before, **meta["phrl"]})
        self._fits = int(meta.get("sppn_fits", 0))
        self._next_fit = int(meta.get("sppn_next_fit", self.phrl.sppn_fit_every))
        self.subtask_term.weight = self.phrl.subtask_weight
        self.sppn = new_predictor(self.phrl.coach, self.cfg.seed, t_p=self.phrl.t_p)
        self.sppn.load_state_dict(
            {k[len("sppn.") :]: v for k, v in tensors.items() if k.startswith("sppn.")}
        )
        self.sppn_opt = torch.optim.Adam(self.sppn.parameters(), lr=self.phrl.sppn_lr)
        load_adam(self.sppn_opt, "sppn_opt", tensors, meta["sppn_opt"])
        self.coaches = [self._coach() for _ in range(self.cfg.envs)]
