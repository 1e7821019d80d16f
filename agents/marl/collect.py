"""Collecting a trainer's transitions: from the single env, or from N matches at once.

A trainer takes its transitions one at a time (`Transition`), whoever collected them, and
does all its bookkeeping per transition: the step count, episode ends, the update schedule,
logs, evaluations and checkpoints. So `--steps` counts transitions, and `--update-every 4`
means one update every four transitions, with any number of matches.

`vector_transitions` collects from `arena.vector.VsssVectorEnv`: each vector step the
learner's actor acts for the N blue teams in one forward pass (`Trainer.policy_batch`) and
`agents.marl.opponents.VectorOpponent` drives the N yellow teams. Match i plays the episodes
the single env plays after `reset(seed=seed + i)`, its opponent seeded as the single env
seeds it (`EpisodeSeeds`). The env's next-step autoreset is handled per match: the step
that ends a match's episode gives its last transition (terminal where a goal ended it, not
where the clock did); the next step resets that match, gives no transition, and starts its
next episode there (the opponent's restart and `Trainer.begin_episode`). A privileged
opponent reads each match's true state (`VsssVectorEnv.state`), which is what it sees in
the single env too: the trainers' arena has no vision noise.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Sequence
from typing import Any, Protocol

import numpy as np

from agents.marl.algo import noise_std
from agents.marl.opponents import EpisodeSeeds, VectorOpponent
from arena.config import ArenaConfig
from arena.events import Event, restarted
from arena.state import ROBOTS_PER_TEAM, Side
from arena.vector import VsssVectorEnv


class Trainer(Protocol):
    """What collection needs of `agents.marl.train.Trainer` (which imports this module)."""

    cfg: Any  # the run's TrainConfig
    step: int
    rng: np.random.Generator

    def arena_cfg(self, *, rsoccer: bool) -> ArenaConfig: ...
    def vector_reward_terms(self) -> Any: ...
    def vector_rewards(
        self, rewards: np.ndarray, states: Any, shaped: Any, offset: int = 0
    ) -> np.ndarray: ...
    def begin_episode(self, obs: np.ndarray, *, match: int = 0) -> None: ...
    def extras(
        self,
        next_obs: np.ndarray,
        done: bool,
        *,
        demo: bool,
        match: int = 0,
        restart: bool = False,
    ) -> dict[str, np.ndarray]: ...
    def policy_batch(self, obs: np.ndarray, noise: float) -> np.ndarray: ...


BLUE_ROWS = slice(0, ROBOTS_PER_TEAM)  # the learning team's rows of the vector env's agents
YELLOW_ROWS = slice(ROBOTS_PER_TEAM, 2 * ROBOTS_PER_TEAM)


@dataclasses.dataclass(frozen=True, slots=True)
class Transition:
    """One transition of the three learning robots, from match `match` (0 in the single env).

    `terminal`: the episode ended in a terminal state (a goal: no bootstrapping); `done`: it
    ended (a goal or the clock); `goal`: the team that scored; `noise`: the exploration noise
    the actions were drawn with; `extras`: the trainer's per-transition extras.
    """

    match: int
    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_obs: np.ndarray
    terminal: bool
    done: bool
    goal: Side | None
    noise: float
    extras: dict[str, np.ndarray]


def exploration_noise(trainer: Trainer) -> float:
    """The exploration noise std at the trainer's current step."""
    a = trainer.cfg.algo
    return noise_std(trainer.step, start=a.noise_start, decay=a.noise_decay, minimum=a.noise_min)


def goal_of(events: Sequence[Event]) -> Side | None:
    """The team that scored in these events, if one did."""
    for event in events:
        if event.kind == "goal":
            return event.team
    return None


def vector_transitions(trainer: Trainer) -> Iterator[Transition]:
    """The trainer's transitions from `trainer.cfg.envs` matches (module docstring), until
    the trainer reaches `cfg.steps`: the last vector step gives only the transitions still
    wanted, in match order.

    In the `match` arena the matches are two vector envs, stepped one after the other: the
    first `envs - k` play match mode and the last k (`cfg.rsoccer_envs()`) rsoccer episodes.
    The trainer's RNG seeds each vector env (once) and draws the warm-up actions and the
    exploration noise; the vector step in which the warm-up ends is random for every match.
    """
    cfg = trainer.cfg
    k = cfg.rsoccer_envs()
    parts = [(cfg.envs - k, False), (k, True)]
    collectors, offset = [], 0
    for n, rsoccer in parts:
        if n:
            arena = trainer.arena_cfg(rsoccer=rsoccer)
            collectors.append(VectorCollector(trainer, n=n, arena=arena, offset=offset))
            offset += n
    while trainer.step < trainer.cfg.steps:
        out = [t for c in collectors for t in c.step()]
        yield from out[: trainer.cfg.steps - trainer.step]


class VectorCollector:
    """The N matches a trainer collects from: the vector env, the opponent driving yellow in
    every match, and each match's episode seeds. Built at the start of a run: it seeds the
    env from the trainer's RNG and starts every match's first episode. Its matches are the
    trainer's matches `offset` to `offset + n - 1` (in its transitions and episode calls)."""

    def __init__(self, trainer: Trainer, *, n: int, arena: ArenaConfig, offset: int = 0) -> None:
        self.trainer = trainer
        self.n = n
        self.offset = offset
        self.env = VsssVectorEnv(num_envs=n, cfg=arena,
                                 reward_terms=trainer.vector_reward_terms())  # fmt: skip
        self.opponent = VectorOpponent(trainer.cfg.opponent, n)
        seed = int(trainer.rng.integers(2**31))
        self.seeds = EpisodeSeeds(seed, n)
        self.obs, _ = self.env.reset(seed=seed)
        self.opponent.start([self.seeds.next(i) for i in range(n)])
        for i in range(n):
            trainer.begin_episode(self.obs[i, BLUE_ROWS], match=offset + i)
        self.states = [self.env.state(i) for i in range(n)]
        self.resetting = np.zeros(n, dtype=bool)  # the env resets these at the next step

    def step(self) -> list[Transition]:
        """One vector step: the transitions of the matches it stepped, in match order."""
        trainer, n, resetting = self.trainer, self.n, self.resetting
        noise = exploration_noise(trainer)
        blue = self.obs[:, BLUE_ROWS]
        actions = self._actions(blue, noise)
        yellow = self.opponent.act(self.obs[:, YELLOW_ROWS], self.states)
        obs, rewards, terminated, truncated, infos = self.env.step(
            np.concatenate((actions, yellow), axis=1)
        )
        self.states = [self.env.state(i) for i in range(n)]
        goals = [None if resetting[i] else goal_of(infos["events"][i]) for i in range(n)]
        # the matches whose reward is a sum of terms: stepped, and nobody scored
        shaped = np.array([not resetting[i] and goals[i] is None for i in range(n)])
        reward = trainer.vector_rewards(rewards[:, BLUE_ROWS], self.states, shaped, self.offset)
        reward = reward.astype(np.float32)
        next_blue = obs[:, BLUE_ROWS]
        out = []
        for i in range(n):
            m = self.offset + i
            if resetting[i]:  # next-step autoreset: match i's next episode starts here
                self.opponent.restart(i, self.seeds.next(i))
                trainer.begin_episode(next_blue[i], match=m)
                continue
            done = bool(terminated[i] or truncated[i])
            restart = restarted(infos["events"][i])  # a goal's kickoff is among them
            extras = trainer.extras(next_blue[i], done, demo=False, match=m, restart=restart)
            # a goal is terminal for the TD target (in match mode play goes on after it)
            terminal = bool(terminated[i]) or goals[i] is not None
            out.append(Transition(m, blue[i], actions[i], reward[i], next_blue[i], terminal,
                                  done, goals[i], noise, extras))  # fmt: skip
        self.resetting = terminated | truncated
        self.obs = obs
        return out

    def _actions(self, blue: np.ndarray, noise: float) -> np.ndarray:
        """The learning teams' (n, 3, 2) actions: uniform in the warm-up, else the policy's."""
        trainer = self.trainer
        if trainer.step < trainer.cfg.warmup_steps:
            shape = (self.n, ROBOTS_PER_TEAM, 2)
            return trainer.rng.uniform(-1.0, 1.0, size=shape).astype(np.float32)
        return trainer.policy_batch(blue, noise)
