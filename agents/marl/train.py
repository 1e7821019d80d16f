"""Training MADDPG / MATD3 teams on the arena's PettingZoo env, or on N matches at once.

The three blue robots learn against a built-in opponent driving yellow (scripted by default;
random is the easier start), in one of two games (`arena`): `rsoccer` mode (the paper's
setting: random placements, an episode ends at a goal or after 1200 steps), or `match`, the
game a league evaluates (kickoffs under the `standard` opening variation, 2000 steps, play
going on after a goal, whose transition is terminal for the TD target), with a share of the
matches playing rsoccer episodes beside it. Each env step: actors plus Gaussian noise act,
the transition goes to the replay buffer, and every `update_every` transitions the learner
does one batched update. A run may start from a clone (`init`, `agents.marl.imitate`): its
actors, and its labelled transitions as the demonstrations.

`envs` (`--envs N`) is how many matches collect: 1 (the default) is the single env
(`VsssParallelEnv`, the opponent inside it), exactly as before the option existed; N > 1 is
`arena.vector.VsssVectorEnv` (`agents.marl.collect.vector_transitions`): N blue teams act in
one forward pass and N transitions come per vector step. Either way the loop below takes the
transitions one by one, so `steps`, `update_every`, `log_every`, `eval_every` and
`checkpoint_every` count transitions, whatever N.

`--out PATH` is always a valid `mlp` bundle (written at every checkpoint and at the end), with
the run's records beside the weights in PATH/training/: metrics.csv (training), eval.csv
(periodic evaluation, `agents.marl.evaluation`: `eval_matches` perturbed match-mode games
against each of scripted, chase and random), best/ (the best evaluated policy, a bundle), and
state.safetensors + state.json, from which `resume` continues the run (learner, optimizers,
step, noise and RNG states; the replay buffer is refilled, not stored).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import time
from collections import deque
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from agents.base import Team, TeamOpponent
from agents.export import export_mlp_bundle
from agents.kinds import MlpTeam
from agents.marl.algo import AlgoConfig, Learner
from agents.marl.buffer import ReplayBuffer
from agents.marl.collect import Transition, exploration_noise, goal_of, vector_transitions
from agents.marl.evaluation import EVAL_FIELDS, EVAL_OPPONENTS, evaluate, selection_score
from agents.marl.opponents import OPPONENTS, make_opponent
from agents.marl.opponents import MixedOpponent as MixedOpponent  # re-exported: its old home
from agents.registry import make_builtin, make_team
from arena.config import ArenaConfig, Mode
from arena.env import VsssParallelEnv
from arena.events import restarted
from arena.rewards import RewardTerm
from arena.state import WorldState
from arena.variation import profile

BLUE = ("blue_0", "blue_1", "blue_2")
METRICS = ("step", "episodes", "return", "goals_for", "goals_against", "noise", "critic_loss",
           "actor_loss", "bc_loss", "updates", "steps_per_s")  # fmt: skip
ARENAS = ("rsoccer", "match")


@dataclasses.dataclass(frozen=True, slots=True)
class TrainConfig:
    """A training run; every field is a `vsss train` option."""

    algo: AlgoConfig = AlgoConfig()
    steps: int = 1_000_000  # env steps (the paper trains about 1e6)
    seed: int = 0
    opponent: str = "scripted"
    warmup_steps: int = 10_000  # uniform random actions, no updates, before learning starts
    update_every: int = 4  # env steps per gradient update
    buffer_size: int = 1_000_000
    log_every: int = 5_000
    eval_every: int = 100_000
    eval_matches: int = 20
    checkpoint_every: int = 50_000
    threads: int = 1  # torch threads for the updates
    # demonstrations (used with `algo.bc_weight`): env steps of the scripted team driving blue
    # against the training opponent, collected into a separate buffer before the run (and
    # again, identically, on resume), and the demonstration samples added to each update
    demo_steps: int = 0
    demo_batch: int = 256
    demo_noise: float = 0.1  # Gaussian noise on the demonstrated wheel commands
    envs: int = 1  # matches collected at once: 1 the single env, more the vector env
    # the game trained in: "rsoccer" (the paper's: random placements, a goal ends the
    # episode), or "match" (the evaluated game: kickoffs, the standard opening variation,
    # 2000 steps, play going on after a goal, whose transition is still terminal for the TD
    # target), with `rsoccer_share` of the `envs` matches playing rsoccer episodes beside it
    arena: str = "rsoccer"
    rsoccer_share: float = 0.25
    # start from a clone (`vsss train clone`'s bundle directory): its actors are the
    # learner's first actors, and its labelled data (INIT.data.npz) the demonstrations
    init: str = ""
    critic_warmup: int = 0  # critic-only updates before the actors move

    def __post_init__(self) -> None:
        if self.arena not in ARENAS:
            raise ValueError(f"unknown arena {self.arena!r}: expected one of {', '.join(ARENAS)}")
        if not 0.0 <= self.rsoccer_share <= 1.0:
            raise ValueError("rsoccer_share must be in [0, 1]")
        if self.init and not (Path(self.init) / "agent.toml").is_file():
            raise ValueError(f"--init {self.init}: not a bundle directory (no agent.toml)")
        if self.opponent not in OPPONENTS and not Path(self.opponent).exists():
            raise ValueError(
                f"unknown opponent {self.opponent!r}: expected one of {', '.join(OPPONENTS)} "
                "or a bundle path"
            )
        for name in ("steps", "update_every", "buffer_size", "log_every", "threads", "envs"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1")
        if self.demo_noise < 0:
            raise ValueError("demo_noise must not be negative")
        if self.demo_steps and self.demo_batch < 1:
            raise ValueError("demo_batch must be at least 1 when demo_steps is set")
        for name in ("warmup_steps", "eval_every", "eval_matches", "checkpoint_every", "seed",
                     "demo_steps", "critic_warmup"):  # fmt: skip
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must not be negative")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        return cls(**{**data, "algo": AlgoConfig(**data["algo"])})

    def rsoccer_envs(self) -> int:
        """How many of the `envs` matches play rsoccer episodes."""
        if self.arena == "rsoccer":
            return self.envs
        return int(round(self.envs * self.rsoccer_share)) if self.envs > 1 else 0


# TrainConfig / AlgoConfig fields that are `vsss train` options, by option name
_RUN_FLAGS = {"update_every": "update-every", "warmup_steps": "warmup", "threads": "threads",
              "demo_steps": "demo-steps", "demo_batch": "demo-batch",
              "demo_noise": "demo-noise", "envs": "envs", "arena": "arena",
              "rsoccer_share": "rsoccer-share", "init": "init",
              "critic_warmup": "critic-warmup", "eval_every": "eval-every",
              "eval_matches": "eval-matches"}  # fmt: skip
_ALGO_FLAGS = {"actor_hidden": "actor-hidden", "bc_weight": "bc-weight",
               "q_filter": "q-filter", "td3bc_alpha": "td3bc-alpha", "gamma": "gamma"}  # fmt: skip

ProgressCallback = Callable[[dict[str, float]], None]


class Trainer:
    def __init__(
        self, cfg: TrainConfig, out: Path, *, name: str, progress: ProgressCallback | None = None
    ) -> None:
        self.cfg = cfg
        self.out = Path(out)
        self.name = name
        self.progress = progress
        self.rng = np.random.default_rng(cfg.seed)
        self.learner = Learner(cfg.algo, seed=cfg.seed)
        if cfg.init:
            self.learner.load_actor(init_layers(cfg.init, cfg.algo.features))
        if cfg.init and cfg.demo_steps and clone_data(cfg.init) is not None:
            raise ValueError("--init brings its clone's data as demonstrations: drop --demo-steps")
        self.buffer = ReplayBuffer(min(cfg.buffer_size, cfg.steps), extra=self.buffer_extras())
        self.demos: ReplayBuffer | None = None
        self.best: tuple | None = None  # the best evaluation's selection score so far
        self.env = VsssParallelEnv(
            cfg=self.arena_cfg(rsoccer=cfg.arena == "rsoccer"),
            controlled=BLUE,
            opponent=make_opponent(cfg.opponent),
            reward_terms=self.reward_terms(),
        )
        self.step = 0
        self.episodes = 0
        self.wall_s = 0.0
        self._returns: deque[float] = deque(maxlen=100)
        self._goals: deque[tuple[int, int]] = deque(maxlen=100)
        self._losses: dict[str, float] = {}
        # the run's stages: a resume may extend the run or change its opponent (a curriculum),
        # and each stage keeps the command that ran it
        self.stages: list[dict[str, Any]] = [self._stage(0)]

    def _stage(self, start: int) -> dict[str, Any]:
        return {"from_step": start, "to_step": self.cfg.steps, "opponent": self.cfg.opponent,
                "envs": self.cfg.envs, "command": self.command(resume=start > 0)}  # fmt: skip

    # --- what a trainer built on this one changes (P-HRL's coach) ---------------------------
    metric_fields: tuple[str, ...] = METRICS
    # the arenas the run trains in, single env and vector env alike: the paper's rsoccer
    # mode, and the evaluated game (`--arena match`); tests shorten their episodes
    train_arena: ArenaConfig = ArenaConfig(mode=Mode.RSOCCER)
    match_arena: ArenaConfig = ArenaConfig(variation=profile("standard"))

    def arena_cfg(self, *, rsoccer: bool) -> ArenaConfig:
        return self.train_arena if rsoccer else self.match_arena

    @property
    def method(self) -> str:
        """The method's name in `vsss train METHOD` and in the bundle's records."""
        return self.cfg.algo.algo

    def buffer_extras(self) -> dict[str, tuple[int, ...]]:
        """Per-transition extras stored with each transition (and each demonstration)."""
        return {}

    def reward_terms(self) -> tuple[RewardTerm, ...] | None:
        """The env's reward terms (None: rSoccer's)."""
        return None

    def vector_reward_terms(self) -> tuple[RewardTerm, ...] | None:
        """The vector env's reward terms (default: `reward_terms`'s). A term the vector env
        cannot evaluate for each match apart (one holding per-match state) goes into
        `vector_rewards` instead."""
        return self.reward_terms()

    def begin_episode(self, obs: np.ndarray, *, match: int = 0) -> None:
        """Called with the first observation of each episode of match `match` (0 in the
        single env and for demonstrations)."""

    def policy(self, obs: np.ndarray, noise: float) -> np.ndarray:
        """The learner's (3, 2) exploring actions for `obs` (the single env)."""
        return self.learner.act(obs, noise=noise, rng=self.rng)

    def policy_batch(self, obs: np.ndarray, noise: float) -> np.ndarray:
        """The learner's (n, 3, 2) exploring actions for n matches' (n, 3, 40) `obs`, in one
        forward pass (the vector env)."""
        return self.learner.act_batch(obs, noise=noise, rng=self.rng)

    def vector_rewards(
        self, rewards: np.ndarray, states: list[WorldState], shaped: np.ndarray, offset: int = 0
    ) -> np.ndarray:
        """The (n, 3) rewards of a vector step: the env's `rewards`, plus what a trainer adds
        per match, where `shaped` (n,) says the reward is a sum of terms (the match was
        stepped and nobody scored); `states` are the matches' states after the step, row i
        the trainer's match `offset + i`."""
        return rewards

    def extras(
        self,
        next_obs: np.ndarray,
        done: bool,
        *,
        demo: bool,
        match: int = 0,
        restart: bool = False,
    ) -> dict[str, np.ndarray]:
        """The extras of match `match`'s transition that just ended in `next_obs` (see
        buffer_extras); `restart` when its step re-placed the bodies (`arena.events.restarted`:
        a kickoff after a goal, a free ball), so `next_obs` does not follow from the play
        before it."""
        return {}

    def update(self, demo: dict[str, Any] | None, *, actor: bool = True) -> dict[str, float]:
        """One learning step (the critic's alone with `actor=False`)."""
        batch = self.buffer.sample(self.cfg.algo.batch_size, self.rng)
        return self.learner.update(batch, demo, actor=actor)

    def eval_team(self) -> Team:
        """The current policy as a team, for the periodic evaluation."""
        return MlpTeam("learner", self.learner.actor.numpy_layers(), "relu", shared=False,
                       features=self.cfg.algo.features)  # fmt: skip

    def export(self, training: dict[str, Any], out: Path | None = None) -> None:
        """Write the bundle of the current policy into `out` (default: the run's)."""
        actors = [self.learner.actor.sequential(k) for k in range(3)]
        export_mlp_bundle(
            actors,
            out or self.out,
            name=self.name,
            version=self.version,
            author="vsss-league",
            description=f"{self.method.upper()} team trained with `{self.stages[0]['command']}`",
            training=training,
            overwrite=True,
            features=self.cfg.algo.features,
        )

    def extra_state(self) -> tuple[dict[str, Any], dict[str, Any]]:
        """Tensors and JSON-able state beyond the learner's, for checkpoints."""
        return {}, {}

    def load_extra_state(self, tensors: dict[str, Any], meta: dict[str, Any]) -> None:
        """Restore what `extra_state` saved."""

    def extra_metrics(self) -> dict[str, float]:
        """Extra columns of the metrics row (named in metric_fields)."""
        return {}

    # --- records ---------------------------------------------------------------------------
    @property
    def records(self) -> Path:
        return self.out / "training"

    def _append(self, name: str, fields: tuple[str, ...], row: dict[str, Any]) -> None:
        path = self.records / name
        new = not path.exists()
        if not new:
            upgrade_record_header(path, fields)
        with path.open("a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
            if new:
                writer.writeheader()
            writer.writerow(row)

    def checkpoint(self) -> Path:
        """Write the bundle (valid at every checkpoint) and the resumable state."""
        self.records.mkdir(parents=True, exist_ok=True)
        training = {
            "method": self.method,
            "env_steps": self.step,
            "episodes": self.episodes,
            "wall_s": round(self.wall_s, 1),
            "command": self.stages[0]["command"],
            "stages": self.stages,
            **dataclasses.asdict(self.cfg.algo),
            "opponent": self.cfg.opponent,
            "update_every": self.cfg.update_every,
            "warmup_steps": self.cfg.warmup_steps,
            "demo_steps": self.cfg.demo_steps,
            "demo_batch": self.cfg.demo_batch,
            "demo_noise": self.cfg.demo_noise,
            "envs": self.cfg.envs,
            "seed": self.cfg.seed,
            "arena": self.cfg.arena,
            "rsoccer_share": self.cfg.rsoccer_share,
            "init": self.cfg.init,
            "critic_warmup": self.cfg.critic_warmup,
        }
        self.export(training)
        tensors, meta = self.learner.state()
        more_tensors, more_meta = self.extra_state()
        tensors |= more_tensors
        meta |= {"extra": more_meta}
        meta |= {
            "config": self.cfg.to_dict(),
            "step": self.step,
            "episodes": self.episodes,
            "wall_s": self.wall_s,
            "rng": self.rng.bit_generator.state,
            "name": self.name,
            "stages": self.stages,
            "best": None if self.best is None else list(self.best),
        }
        save_file(tensors, self.records / "state.safetensors")
        (self.records / "state.json").write_text(json.dumps(meta))
        return self.out

    @property
    def version(self) -> str:
        """The bundle version: 1.0.0 for a run's first stage, 1.1.0 after one resume that
        changed the run, and so on (a league never sees two weights under one version)."""
        return f"1.{len(self.stages) - 1}.0"

    def command(self, *, resume: bool = False) -> str:
        """The `vsss train` command of this run (with `resume`, of a stage that continues it)."""
        c = self.cfg
        suffix = " --resume" if resume else ""
        # the options that differ from their defaults, so that the command reproduces the run
        extra = ""
        base, base_algo = TrainConfig(), AlgoConfig()
        for key, flag in _RUN_FLAGS.items():
            if getattr(c, key) != getattr(base, key):
                extra += f" --{flag} {getattr(c, key)}"
        for key, flag in _ALGO_FLAGS.items():
            value = getattr(c.algo, key)
            if value != getattr(base_algo, key):
                extra += f" --{flag}" if value is True else (
                    f" --no-{flag}" if value is False else f" --{flag} {value}")  # fmt: skip
        return (
            f"vsss train {self.method} --steps {c.steps} --seed {c.seed} --opponent {c.opponent}"
            f"{extra} --out {self.out.name}{suffix}"
        )

    @classmethod
    def resume(
        cls,
        out: Path,
        *,
        steps: int | None = None,
        opponent: str | None = None,
        envs: int | None = None,
        progress: ProgressCallback | None = None,
        eval_every: int | None = None,
    ) -> Trainer:
        """Continue the run saved in `out`: to `steps` env steps in all, against `opponent`
        and collecting from `envs` matches from now on, where given (a new stage of the run
        where it changes one of them), and evaluating every `eval_every` steps (0: not at
        all, for a stage whose checkpoints are evaluated by its caller)."""
        records = Path(out) / "training"
        try:
            meta = json.loads((records / "state.json").read_text())
            tensors = load_file(records / "state.safetensors")
        except (OSError, ValueError) as err:
            raise ValueError(f"{out} holds no resumable training state: {err}") from None
        cfg = TrainConfig.from_dict(meta["config"])
        if steps is not None:
            cfg = dataclasses.replace(cfg, steps=steps)
        if opponent is not None:
            cfg = dataclasses.replace(cfg, opponent=opponent)
        if envs is not None:
            cfg = dataclasses.replace(cfg, envs=envs)
        if eval_every is not None:
            cfg = dataclasses.replace(cfg, eval_every=eval_every)
        trainer = cls(cfg, Path(out), name=meta["name"], progress=progress)
        trainer.learner.load_state(tensors, meta)
        trainer.load_extra_state(tensors, meta.get("extra", {}))
        trainer.step, trainer.episodes = int(meta["step"]), int(meta["episodes"])
        if trainer.step > cfg.steps:
            raise ValueError(f"{out} is already at step {trainer.step}, past --steps {cfg.steps}")
        stages = meta.get("stages") or [
            {"from_step": 0, "to_step": meta["config"]["steps"],
             "opponent": meta["config"]["opponent"], "command": trainer.command()}
        ]  # fmt: skip
        last = stages[-1]
        planned = (last["to_step"], last["opponent"], last.get("envs", 1))
        if planned != (cfg.steps, cfg.opponent, cfg.envs):
            stages = [*stages, trainer._stage(trainer.step)]
        trainer.stages = stages
        trainer.wall_s = float(meta["wall_s"])
        trainer.rng.bit_generator.state = meta["rng"]
        trainer.best = None if meta.get("best") is None else tuple(meta["best"])
        return trainer

    # --- the loop ----------------------------------------------------------------------------
    def run(self) -> Path:
        cfg = self.cfg
        torch.set_num_threads(cfg.threads)
        self.records.mkdir(parents=True, exist_ok=True)
        # a resumed run refills its replay buffer (not stored) with the policy's own actions
        # and learns again once it holds one batch (a fine-tuning stage may be short)
        refill_until = self.step + cfg.algo.batch_size if self.step else cfg.warmup_steps
        if self.demos is None:
            data = clone_data(cfg.init) if cfg.init else None
            if data is not None:
                self.demos = ReplayBuffer(len(data["obs"]), extra={"labels": (3, 2)})
                self.demos.extend(
                    data["obs"], data["actions"], data["rewards"], data["next_obs"],
                    data["terminal"], labels=data["labels"],
                )  # fmt: skip
            elif cfg.demo_steps:
                self.demos = self._collect_demos()
        transitions = self._transitions() if cfg.envs == 1 else vector_transitions(self)
        ep_returns = [0.0] * cfg.envs  # each match's episode so far
        ep_goals = np.zeros((cfg.envs, 2), dtype=np.int64)  # and its goals (blue, yellow)
        started, last_log = time.perf_counter(), self.step
        log_clock = started
        for t in transitions:
            self.buffer.add(t.obs, t.actions, t.rewards, t.next_obs, t.terminal, **t.extras)
            ep_returns[t.match] += float(t.rewards.mean())
            self.step += 1
            if t.goal is not None:
                ep_goals[t.match, 0 if t.goal == "blue" else 1] += 1
            if t.done:
                self.episodes += 1
                self._returns.append(ep_returns[t.match])
                self._goals.append((int(ep_goals[t.match, 0]), int(ep_goals[t.match, 1])))
                ep_returns[t.match] = 0.0
                ep_goals[t.match] = 0
            learning = self.step >= refill_until and len(self.buffer) >= cfg.algo.batch_size
            if learning and self.step % cfg.update_every == 0:
                demo = None if self.demos is None else self.demos.sample(cfg.demo_batch, self.rng)
                self._losses = self.update(demo, actor=self.learner.updates >= cfg.critic_warmup)
            if self.step % cfg.log_every == 0 or self.step == cfg.steps:
                now = time.perf_counter()
                self.wall_s += now - log_clock
                rate = (self.step - last_log) / max(now - log_clock, 1e-9)
                log_clock, last_log = now, self.step
                self._log(t.noise, rate)
            if cfg.eval_every and self.step % cfg.eval_every == 0:
                self._evaluate()
            if cfg.checkpoint_every and self.step % cfg.checkpoint_every == 0:
                self.checkpoint()
        if cfg.eval_every and self.step % cfg.eval_every != 0:
            self._evaluate()
        return self.checkpoint()

    def _transitions(self) -> Iterator[Transition]:
        """The single env's transitions, until the run reaches `cfg.steps`. An episode's end
        starts the next one before its last transition is handed on (so the trainer's RNG
        draws in the order it always has: actions, the next episode's seed, the update)."""
        cfg = self.cfg
        obs = self._reset()
        while self.step < cfg.steps:
            noise = exploration_noise(self)
            if self.step < cfg.warmup_steps:
                actions = self.rng.uniform(-1.0, 1.0, size=(3, 2)).astype(np.float32)
            else:
                actions = self.policy(obs, noise)
            next_obs, rewards, done, terminal, goal, restart = self._env_step(actions)
            extras = self.extras(next_obs, done, demo=False, restart=restart)
            transition = Transition(0, obs, actions, rewards, next_obs, terminal, done, goal,
                                    noise, extras)  # fmt: skip
            obs = self._reset() if done else next_obs
            yield transition

    def _collect_demos(self) -> ReplayBuffer:
        """`demo_steps` transitions of the scripted team driving blue (its wheel commands plus
        N(0, demo_noise)) against the training opponent, from an RNG of their own, so that a
        resumed run collects the same demonstrations without moving the run's RNG."""
        cfg = self.cfg
        rng = np.random.default_rng([cfg.seed, 1])
        guide = TeamOpponent(make_builtin("scripted"))
        buffer = ReplayBuffer(cfg.demo_steps, extra=self.buffer_extras())
        while len(buffer) < cfg.demo_steps:
            observations, _ = self.env.reset(seed=int(rng.integers(2**31)))
            guide.reset(int(rng.integers(2**31)))
            obs, done = np.stack([observations[a] for a in BLUE]), False
            self.begin_episode(obs)
            while not done and len(buffer) < cfg.demo_steps:
                actions = np.asarray(guide("blue", obs, self.env.match.state), dtype=np.float32)
                if cfg.demo_noise > 0:
                    actions = actions + rng.normal(0.0, cfg.demo_noise, actions.shape)
                actions = np.clip(actions, -1.0, 1.0).astype(np.float32)
                next_obs, rewards, done, terminal, _, restart = self._env_step(actions)
                extras = self.extras(next_obs, done, demo=True, restart=restart)
                buffer.add(obs, actions, rewards, next_obs, terminal, **extras)
                obs = next_obs
        return buffer

    def _reset(self) -> np.ndarray:
        observations, _ = self.env.reset(seed=int(self.rng.integers(2**31)))
        obs = np.stack([observations[a] for a in BLUE])
        self.begin_episode(obs)
        return obs

    def _env_step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, bool, bool, str | None, bool]:
        """(next_obs, rewards, done, terminal, the team that scored, restarted) of a step."""
        observations, rewards, terminations, truncations, infos = self.env.step(
            {a: actions[i] for i, a in enumerate(BLUE)}
        )
        next_obs = np.stack([observations[a] for a in BLUE])
        reward = np.array([rewards[a] for a in BLUE], dtype=np.float32)
        events = infos[BLUE[0]].get("events", ())
        goal = goal_of(events)
        done = bool(terminations[BLUE[0]]) or bool(truncations[BLUE[0]])
        # a goal is terminal for the TD target; in match mode play goes on from the kickoff
        terminal = bool(terminations[BLUE[0]]) or goal is not None
        # in match mode a goal's kickoff is among the events (in rsoccer a goal ends the episode)
        return next_obs, reward, done, terminal, goal, restarted(events)

    def _log(self, noise: float, rate: float) -> None:
        goals = np.array(self._goals) if self._goals else np.zeros((1, 2))
        row = {
            "step": self.step,
            "episodes": self.episodes,
            "return": float(np.mean(self._returns)) if self._returns else 0.0,
            "goals_for": float(goals[:, 0].mean()),
            "goals_against": float(goals[:, 1].mean()),
            "noise": noise,
            "critic_loss": self._losses.get("critic_loss", float("nan")),
            "actor_loss": self._losses.get("actor_loss", float("nan")),
            "bc_loss": self._losses.get("bc_loss", float("nan")),
            "updates": self.learner.updates,
            "steps_per_s": rate,
            **self.extra_metrics(),
        }
        self._append("metrics.csv", self.metric_fields, row)
        if self.progress is not None:
            self.progress(row)

    def _evaluate(self) -> None:
        """`eval_matches` perturbed games against each of EVAL_OPPONENTS, into eval.csv; the
        policy is written to training/best/ (a bundle) when it is the best so far."""
        if not self.cfg.eval_matches:
            return
        results = {}
        for opponent in EVAL_OPPONENTS:
            result = evaluate(self.eval_team(), matches=self.cfg.eval_matches, opponent=opponent,
                              match_steps=self.match_arena.match_steps)  # fmt: skip
            results[opponent] = result
            row = {"step": self.step, "opponent": opponent, **result}
            self._append("eval.csv", EVAL_FIELDS, row)
            if self.progress is not None:
                self.progress({"step": self.step, "eval_opponent": opponent,
                               **{f"eval_{k}": v for k, v in result.items()}})  # fmt: skip
        score = selection_score(results, EVAL_OPPONENTS)
        if self.best is None or score > self.best:
            self.best = score
            self.export_best(results)

    def export_best(self, results: dict[str, dict[str, int]]) -> None:
        """The current policy as the run's best bundle, training/best/."""
        training = {"method": self.method, "env_steps": self.step, "selected_step": self.step,
                    "command": self.stages[0]["command"], "stages": self.stages,
                    "evaluation": results, "seed": self.cfg.seed}  # fmt: skip
        self.export(training, self.records / "best")


def init_team(path: str | Path) -> MlpTeam:
    """The `mlp` bundle at `path` (a clone to start from), checked to be one the learner's
    actors can start from."""
    team = make_team(str(path))
    if not isinstance(team, MlpTeam):
        raise ValueError(f"--init {path}: an mlp bundle is needed, got a {type(team).__name__}")
    if team.activation != "relu":
        raise ValueError(f"--init {path}: the learner's actors use relu, not {team.activation}")
    return team


def init_layers(path: str | Path, features: str = "rsoccer") -> list[tuple[np.ndarray, np.ndarray]]:
    """The actor layers of the clone at `path`, as (weights (n, in, out), biases (n, 1, out))
    with n = 3 robots (a shared net repeated); `features` must be the clone's."""
    team = init_team(path)
    if team.features != features:
        raise ValueError(
            f"--init {path}: its actors take {team.features} features, the learner's {features}"
        )
    layers = team.layers
    if len(layers[0][0]) == 1:
        layers = [(np.repeat(w, 3, axis=0), np.repeat(b, 3, axis=0)) for w, b in layers]
    return layers


def clone_data(path: str | Path) -> dict[str, np.ndarray] | None:
    """The labelled data a clone run left beside its bundle directory, or None if none."""
    from agents.marl.imitate import data_path, load_data

    data = data_path(path)
    return load_data(data) if data.is_file() else None


def upgrade_record_header(path: Path, fields: tuple[str, ...]) -> None:
    """Rewrite the CSV record at `path` under the header `fields` if it was written before a
    column was added, filling the new column (eval.csv had no `opponent` column: those
    evaluations were all against scripted); a record already headed `fields` is left alone."""
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        if tuple(reader.fieldnames or ()) == fields:
            return
        rows = list(reader)
    defaults = {"opponent": "scripted"}
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: row.get(k, defaults.get(k, "")) for k in fields})
