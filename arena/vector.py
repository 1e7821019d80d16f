"""N VSSS 3v3 matches in one Gymnasium vector env, six agents each (`VsssVectorEnv`).

env = VsssVectorEnv(num_envs=8, mode="rsoccer")
obs, infos = env.reset(seed=7)                 # obs (8, 6, 40) float32
obs, rewards, terminated, truncated, infos = env.step(actions)  # actions (8, 6, 2)

Each match is what `arena.env.VsssParallelEnv` plays with all six robots controlled: agent j
of a match is `AGENTS[j]` (blue_0..blue_2, yellow_0..yellow_2), its observation row is that
agent's (40,) observation and its reward that agent's reward, bit for bit. `reset(seed=s)`
seeds match i as the single env's `reset(seed=s + i)` (Gymnasium's `SyncVectorEnv`
convention), so match i plays exactly what that single env plays under the same actions.

Autoreset is Gymnasium 1.x's next-step mode (`AutoresetMode.NEXT_STEP`), as `SyncVectorEnv`
does it by default: the step that ends a match's episode returns its last observation with
terminated or truncated set; the next `step` resets that match instead of stepping it,
ignores its actions and returns its first observation with reward 0 and both flags False.
The reset continues the match's own RNG stream, as the single env's `reset()` without a seed.

Each match is one `Match`, stepped through its public API: its physics, rules, events, action
decoding and observations stay per match. Done for the N matches at once in numpy: the action
checks, the stacking of observations and states, and the default reward terms
(`arena.rewards.DEFAULT_TERMS`), computed from the stacked states. Other reward terms are
called per match and team, as the single env does.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from arena.config import ArenaConfig, Mode
from arena.events import FreeBall, GoalKick, HalfTime, Kickoff, Penalty
from arena.match import Match, StepResult
from arena.observe import NORM_BOUND, OBS_SIZE
from arena.rewards import (
    DEFAULT_TERMS,
    GOAL_REWARD,
    BallGradient,
    Energy,
    Move,
    RewardTerm,
    ball_potential,
)
from arena.state import ROBOTS_PER_TEAM, TEAMS, WorldState

# The single env's agent order, its range of match seeds and the events after which its reward
# terms get no previous state. arena.env is to re-export this module's env, so importing them
# from there would make an import cycle; tests/arena/test_vector.py checks that they agree with
# arena.env's (AGENTS directly, the other two through the trajectories).
AGENTS: tuple[str, ...] = tuple(f"{team}_{i}" for team in TEAMS for i in range(ROBOTS_PER_TEAM))
SEED_HIGH = 2**63 - 1
RESTART_EVENTS = (FreeBall, Penalty, GoalKick, HalfTime, Kickoff)

N_AGENTS = len(AGENTS)
NO_GOAL = -1  # in StepBatch.goal: no goal this step; else the scoring team's index
TEAM_OF_AGENT = np.repeat(np.arange(len(TEAMS)), ROBOTS_PER_TEAM)


@dataclasses.dataclass(frozen=True, slots=True)
class StepBatch:
    """The stacked outcome of one vector step, what the batched reward terms read.

    Arrays, one row per match: `ball` (N, 4) and `robots` (N, 6, 6) of the new states,
    `prev_ball` (N, 4) of the previous ones, `swapped` (N,), `wheel_mps` (N, 6, 2), `goal`
    (N,) int (`NO_GOAL` or the scoring team's index), `has_prev` (N,): the terms get a
    previous state (not on the first step after a reset, nor on a step whose restart re-placed
    the bodies), `stepped` (N,): the match was stepped (False where it was reset instead).
    `states` and `prevs` hold the `WorldState`s (a prev is None where `has_prev` is False) for
    the terms computed per match.
    """

    states: list[WorldState]
    prevs: list[WorldState | None]
    ball: np.ndarray
    robots: np.ndarray
    prev_ball: np.ndarray
    swapped: np.ndarray
    wheel_mps: np.ndarray
    goal: np.ndarray
    has_prev: np.ndarray
    stepped: np.ndarray

    @classmethod
    def of(cls, results: list[StepResult], prevs: list[WorldState | None], *,
           prev_ball: np.ndarray, stepped: np.ndarray) -> StepBatch:  # fmt: skip
        """Stack the new `results`; `prev_ball` is the last batch's `ball`."""
        states = [r.state for r in results]
        return cls(
            states=states,
            prevs=prevs,
            ball=stacked([s.ball for s in states]),
            robots=stacked([s.robots for s in states]),
            prev_ball=prev_ball,
            swapped=np.array([s.swapped for s in states]),
            wheel_mps=stacked([r.wheel_mps for r in results]),
            goal=np.array([NO_GOAL if r.goal is None else TEAMS.index(r.goal) for r in results]),
            has_prev=np.array([p is not None for p in prevs]),
            stepped=stepped,
        )


def stacked(arrays: list[np.ndarray]) -> np.ndarray:
    """`np.stack` of equal-shaped arrays, about three times cheaper for small ones."""
    return np.concatenate(arrays).reshape(len(arrays), *arrays[0].shape)


def team_potentials(ball: np.ndarray, swapped: np.ndarray) -> np.ndarray:
    """(N, 2) ball potential φ of each match seen from blue and from yellow.

    Calls `arena.rewards.ball_potential` on each value rather than restating it in numpy: numpy's
    square and libm's `pow` (Python's `**`) differ in the last bit for about one value in a
    thousand, and the rewards must equal the single env's. A plain loop: two calls a match.
    """
    phi = []
    for (bx, by), blue_attacks_minus_x in zip(ball[:, :2].tolist(), swapped.tolist(), strict=True):
        sign = -1.0 if blue_attacks_minus_x else 1.0  # WorldState.attack_sign("blue")
        phi.append((ball_potential(sign * bx, by), ball_potential(-sign * bx, by)))
    return np.array(phi).reshape(len(phi), 2)


class BatchRewards:
    """The single env's per-robot rewards (`arena.rewards.compute_rewards`) for N matches.

    `BallGradient`, `Move` and `Energy` (exactly those classes, any weights) are evaluated on
    the stacked states; any other term is called per match and team with that match's states.
    Each step's ball potentials are kept: they are the next step's previous potentials (the
    same inputs give the same floats), unless the sides swapped in between.
    """

    def __init__(self, terms: Sequence[RewardTerm], num_envs: int) -> None:
        for term in terms:
            if not isinstance(term, RewardTerm):
                raise TypeError(f"reward term {term!r} does not satisfy arena.rewards.RewardTerm")
        self.terms = tuple(terms)
        self.keys = ("reward_goal", *(f"reward_{t.name}" for t in self.terms))
        # the last step's potentials, and the sides they were taken from
        self._phi = np.zeros((num_envs, 2))
        self._phi_swapped = np.zeros(num_envs, dtype=bool)

    def __call__(self, batch: StepBatch) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """(rewards (N, 6), {"reward_<term>": (N, 6)}); rows of matches not stepped are 0."""
        phi = team_potentials(batch.ball, batch.swapped)
        phi_prev = self._phi
        swapped = batch.has_prev & (batch.swapped != self._phi_swapped)
        if swapped.any():  # sides swapped without a restart: the previous ball in the new frame
            phi_prev[swapped] = team_potentials(batch.prev_ball[swapped], batch.swapped[swapped])
        values = [self._term(term, batch, phi, phi_prev) for term in self.terms]
        self._phi, self._phi_swapped = phi, batch.swapped
        n = len(batch.goal)
        reward = np.zeros((n, N_AGENTS))
        for value in values:
            reward += value
        info = {"reward_goal": np.zeros((n, N_AGENTS))}
        info.update(zip(self.keys[1:], values, strict=True))
        scored = batch.goal != NO_GOAL
        if scored.any():
            # +10 to each robot of the scoring team, -10 to the other's, and no term
            goal = np.where(batch.goal[scored, None] == TEAM_OF_AGENT, GOAL_REWARD, -GOAL_REWARD)
            reward[scored] = goal
            for key in self.keys[1:]:
                info[key][scored] = 0.0
            info["reward_goal"][scored] = goal
        if not batch.stepped.all():
            reward[~batch.stepped] = 0.0
            for value in info.values():
                value[~batch.stepped] = 0.0
        return reward, info

    def _term(
        self, term: RewardTerm, batch: StepBatch, phi: np.ndarray, phi_prev: np.ndarray
    ) -> np.ndarray:
        """One term's (N, 6) weighted values, the formulas of `arena.rewards` on arrays."""
        kind = type(term)
        if kind is BallGradient:
            grad = (phi - phi_prev) * 3.0 / term.dt_s
            grad = term.weight * np.minimum(np.maximum(grad, -5.0), 5.0)
            grad[~batch.has_prev] = 0.0  # no previous potential right after a (re)start
            return np.repeat(grad, ROBOTS_PER_TEAM, axis=1)
        if kind is Move:
            robots = batch.robots
            dx = batch.ball[:, 0, None] - robots[..., 0]
            dy = batch.ball[:, 1, None] - robots[..., 1]
            # math.hypot, not np.hypot: the two differ in the last bit for some inputs
            dist = np.fromiter(
                map(math.hypot, dx.ravel().tolist(), dy.ravel().tolist()), np.float64, dx.size
            ).reshape(dx.shape)
            with np.errstate(divide="ignore", invalid="ignore"):
                move = (dx * robots[..., 3] + dy * robots[..., 4]) / dist / 0.4
            move = np.where(dist > 0.0, move, 0.0)  # a robot on the ball centre: 0, not NaN
            return term.weight * np.minimum(np.maximum(move, -5.0), 5.0)
        if kind is Energy:
            w = batch.wheel_mps
            return (np.abs(w[..., 0]) + np.abs(w[..., 1])) * (-term.weight / term.wheel_radius_m)
        return self._per_match(term, batch)

    @staticmethod
    def _per_match(term: RewardTerm, batch: StepBatch) -> np.ndarray:
        """A term the batch does not know, called as the single env calls it (not on goals)."""
        out = np.zeros((len(batch.goal), N_AGENTS))
        for i in np.flatnonzero(batch.stepped & (batch.goal == NO_GOAL)).tolist():
            for t, team in enumerate(TEAMS):
                rows = slice(t * ROBOTS_PER_TEAM, (t + 1) * ROBOTS_PER_TEAM)
                value = np.asarray(
                    term(batch.prevs[i], batch.states[i], team, batch.wheel_mps[i, rows]),
                    dtype=np.float64,
                )
                if value.shape != (ROBOTS_PER_TEAM,):
                    raise ValueError(
                        f"reward term {term.name!r} returned shape {value.shape}, "
                        f"expected ({ROBOTS_PER_TEAM},)"
                    )
                out[i, rows] = value
        return out


class VsssVectorEnv(VectorEnv):
    """`num_envs` VSSS 3v3 matches, all six robots of each controlled (module docstring).

    ## Spaces
    single_action_space Box(-1, 1, (6, 2), float32): row j is agent j's [left, right] wheel
    speed fraction in its team's frame (as `VsssParallelEnv`); action_space (N, 6, 2).
    single_observation_space Box(-1.2, 1.2, (6, 40), float32); observation_space (N, 6, 40).

    ## Step
    `step(actions)` returns observations (N, 6, 40) float32, rewards (N, 6) float64,
    terminated (N,) and truncated (N,) bool, and infos: "score" (N, 2) int and "events" (N,)
    object (each match's tuple of typed events); with `reward_terms_info=True` also
    "reward_goal" and "reward_<term>" (N, 6), which sum to the rewards. Each key comes with
    Gymnasium's "_<key>" mask of the matches that have it (the reward terms are masked out
    for matches that were reset on this step).

    ## Arguments
    num_envs: the number of matches. mode: the arena mode (default rsoccer), a shorthand for
    `cfg=ArenaConfig(mode=...)`. cfg: the ArenaConfig of every match. reward_terms: as the
    single env's (default `arena.rewards.DEFAULT_TERMS`). reward_terms_info: add the per-term
    rewards to the infos (default False, as the single env). No opponent: every robot is an
    agent.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int,
        *,
        mode: Mode | str | None = None,
        cfg: ArenaConfig | None = None,
        reward_terms: Sequence[RewardTerm] | None = None,
        reward_terms_info: bool = False,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if cfg is None:
            cfg = ArenaConfig(mode=Mode.RSOCCER if mode is None else Mode(mode))
        elif mode is not None and Mode(mode) is not cfg.mode:
            raise ValueError(f"mode={mode!r} contradicts cfg.mode={cfg.mode.value!r}")
        self.cfg = cfg
        self.num_envs = num_envs
        self.reward_terms_info = reward_terms_info
        self.possible_agents = list(AGENTS)
        self.agents = list(AGENTS)
        self.single_observation_space = spaces.Box(
            -NORM_BOUND, NORM_BOUND, (N_AGENTS, OBS_SIZE), np.float32
        )
        self.single_action_space = spaces.Box(-1.0, 1.0, (N_AGENTS, 2), np.float32)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.matches = [Match(cfg) for _ in range(num_envs)]
        terms = DEFAULT_TERMS if reward_terms is None else reward_terms
        self._rewards = BatchRewards(terms, num_envs)
        self._rngs: list[np.random.Generator | None] = [None] * num_envs
        self._results: list[StepResult] | None = None
        self._ball = np.zeros((num_envs, 4))  # the last step's balls, stacked
        self._fresh = np.ones(num_envs, dtype=bool)  # no previous state for the reward terms
        self._autoreset = np.zeros(num_envs, dtype=bool)

    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every match. `seed`: an int s seeds match i with s + i, a list one seed per
        match, None (or a None entry) continues that match's RNG stream (fresh entropy the
        first time). `options` is accepted and ignored, as by the single env."""
        seeds = self._seeds(seed)
        results = [self._reset_match(i, s) for i, s in enumerate(seeds)]
        self._results = results
        self._ball = stacked([r.state.ball for r in results])
        self._autoreset[:] = False
        return self._stack_obs(results), self._base_infos(results)

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Advance every match 0.025 s (or reset it: next-step autoreset)."""
        if self._results is None:
            raise RuntimeError("call reset() before step()")
        acts = self._validate(actions)
        old = self._results
        stepped = ~self._autoreset
        results: list[StepResult] = []
        prevs: list[WorldState | None] = []
        for i, match in enumerate(self.matches):
            if stepped[i]:
                new = match.step(acts[i, :ROBOTS_PER_TEAM], acts[i, ROBOTS_PER_TEAM:])
                restarted = new.events and any(isinstance(e, RESTART_EVENTS) for e in new.events)
                prevs.append(None if self._fresh[i] or restarted else old[i].state)
                self._fresh[i] = False
            else:
                new = self._reset_match(i, None)
                prevs.append(None)
            results.append(new)
        batch = StepBatch.of(results, prevs, prev_ball=self._ball, stepped=stepped)
        self._ball = batch.ball
        rewards, terms = self._rewards(batch)
        terminated = np.array([r.terminated for r in results])
        truncated = np.array([r.truncated for r in results])
        self._results = results
        self._autoreset = terminated | truncated
        infos = self._base_infos(results)
        if self.reward_terms_info:
            for key, value in terms.items():
                infos[key] = value
                infos[f"_{key}"] = stepped
        return self._stack_obs(results), rewards, terminated, truncated, infos

    def close_extras(self, **kwargs: Any) -> None:
        """Nothing to release: each match's pymunk space goes with the match."""

    # --- internals ----------------------------------------------------------------------
    def _seeds(self, seed: int | Sequence[int | None] | None) -> list[int | None]:
        n = self.num_envs
        if seed is None:
            return [None] * n
        if isinstance(seed, int | np.integer) and not isinstance(seed, bool):
            return [int(seed) + i for i in range(n)]
        seeds = list(seed)
        if len(seeds) != n:
            raise ValueError(f"a list of seeds must have num_envs={n} entries, got {len(seeds)}")
        return seeds

    def _reset_match(self, i: int, seed: int | None) -> StepResult:
        """Reset match i as `VsssParallelEnv.reset(seed)` resets its match."""
        if seed is not None or self._rngs[i] is None:
            self._rngs[i], _ = seeding.np_random(seed)
        rng = self._rngs[i]
        assert rng is not None
        # the single env draws an opponent seed too: drawn (and unused, every robot being an
        # agent) so that the stream's next match seed is the single env's
        match_seed, _opponent_seed = rng.integers(SEED_HIGH, size=2).tolist()
        self._fresh[i] = True
        return self.matches[i].reset(seed=match_seed)

    def _validate(self, actions: Any) -> np.ndarray:
        """The (N, 6, 2) actions as float64, checked once for all matches (each match's own
        check then takes its fast path on the slices)."""
        a = np.asarray(actions)
        expected = (self.num_envs, N_AGENTS, 2)
        if a.shape != expected or a.dtype.kind not in "biuf":
            raise ValueError(
                f"actions must be real numbers of shape {expected} ([left, right] per agent), "
                f"got shape {a.shape} dtype {a.dtype}"
            )
        return a.astype(np.float64)

    def _stack_obs(self, results: list[StepResult]) -> np.ndarray:
        """(N, 6, 40): each match's blue rows, then its yellow rows."""
        halves = [obs for r in results for obs in (r.obs_blue, r.obs_yellow)]
        return np.concatenate(halves).reshape(self.num_envs, N_AGENTS, OBS_SIZE)

    def _base_infos(self, results: list[StepResult]) -> dict[str, Any]:
        events = np.empty(self.num_envs, dtype=object)
        for i, r in enumerate(results):  # one by one: a slice assignment would unpack tuples
            events[i] = r.events
        every = np.ones(self.num_envs, dtype=bool)
        return {
            "score": np.array([r.score for r in results], dtype=np.int64),
            "_score": every,
            "events": events,
            "_events": every.copy(),
        }
