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

The N matches are one `arena.batch.MatchBatch`: each match has its own pymunk space, and
everything else (action decoding, the drive, the snapshot, observations, and which matches may
see an event this step) is done for all N at once in numpy, as are the default reward terms
(`arena.rewards.DEFAULT_TERMS`), computed from the stacked states. Other reward terms are
called per match and team, as the single env does.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from arena.batch import BatchStep, MatchBatch
from arena.config import ArenaConfig, Mode
from arena.observe import NORM_BOUND, OBS_SIZE
from arena.render import RENDER_MODES, FieldRenderer, checked_render_mode
from arena.rewards import (
    DEFAULT_TERMS,
    GOAL_REWARD,
    POTENTIAL_X_M,
    BallGradient,
    Energy,
    Move,
    RewardTerm,
)
from arena.state import AGENTS, ROBOTS_PER_TEAM, SEED_HIGH, TEAMS, WorldState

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
    the terms computed per match, and are None when every term is batched.
    """

    states: list[WorldState] | None
    prevs: list[WorldState | None] | None
    ball: np.ndarray
    robots: np.ndarray
    prev_ball: np.ndarray
    swapped: np.ndarray
    wheel_mps: np.ndarray
    goal: np.ndarray
    has_prev: np.ndarray
    stepped: np.ndarray

    @classmethod
    def of(cls, out: BatchStep, swapped: np.ndarray, *, prev_ball: np.ndarray,
           has_prev: np.ndarray, stepped: np.ndarray, states: list[WorldState] | None,
           prevs: list[WorldState | None] | None) -> StepBatch:  # fmt: skip
        """The batch's step `out`; `prev_ball` is the last batch's `ball`."""
        return cls(
            states=states,
            prevs=prevs,
            ball=out.ball,
            robots=out.robots,
            prev_ball=prev_ball,
            swapped=swapped,
            wheel_mps=out.wheel_mps,
            goal=out.goal,
            has_prev=has_prev,
            stepped=stepped,
        )


def stacked(arrays: list[np.ndarray]) -> np.ndarray:
    """`np.stack` of equal-shaped arrays, about three times cheaper for small ones."""
    return np.concatenate(arrays).reshape(len(arrays), *arrays[0].shape)


def team_potentials(ball: np.ndarray, swapped: np.ndarray) -> np.ndarray:
    """(N, 2) ball potential φ of each match seen from blue and from yellow: the formula of
    `arena.rewards.ball_potential` on arrays (IEEE sums, products and square roots, so the
    same floats)."""
    sign = np.where(swapped, -1.0, 1.0)  # WorldState.attack_sign("blue")
    x = np.stack((sign * ball[:, 0], -sign * ball[:, 0]), axis=1)
    dy = ball[:, 1, None] * 100.0
    dy2 = 2.0 * (dy * dy)
    dx_a = (POTENTIAL_X_M - x) * 100.0
    dx_d = (POTENTIAL_X_M + x) * 100.0
    return ((-np.sqrt(dx_a * dx_a + dy2) + np.sqrt(dx_d * dx_d + dy2)) / 150.0 - 1.0) / 2.0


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
        # whether a term needs each match's WorldStates (one not evaluated on arrays)
        self.per_match = any(type(t) not in (BallGradient, Move, Energy) for t in self.terms)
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
            dist = np.sqrt(dx * dx + dy * dy)  # Move's own formula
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
        assert batch.states is not None and batch.prevs is not None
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
    rewards to the infos (default False, as the single env). render_mode: None (default) or
    "rgb_array": `render()` then returns one frame per match. No opponent: every robot is an
    agent; `state(i)` gives match i's world state to a caller that drives some robots itself.
    """

    metadata = {
        "autoreset_mode": AutoresetMode.NEXT_STEP,
        "render_modes": list(RENDER_MODES),
        "render_fps": 40,  # 1 / ArenaConfig().dt_s: one frame per step
    }

    def __init__(
        self,
        num_envs: int,
        *,
        mode: Mode | str | None = None,
        cfg: ArenaConfig | None = None,
        reward_terms: Sequence[RewardTerm] | None = None,
        reward_terms_info: bool = False,
        render_mode: str | None = None,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if cfg is None:
            cfg = ArenaConfig(mode=Mode.RSOCCER if mode is None else Mode(mode))
        elif mode is not None and Mode(mode) is not cfg.mode:
            raise ValueError(f"mode={mode!r} contradicts cfg.mode={cfg.mode.value!r}")
        self.cfg = cfg
        self.num_envs = num_envs
        self.render_mode = checked_render_mode(render_mode)
        self._renderer: FieldRenderer | None = None  # built on the first frame
        if 1.0 / cfg.dt_s != self.metadata["render_fps"]:
            self.metadata = {**self.metadata, "render_fps": 1.0 / cfg.dt_s}
        self.reward_terms_info = reward_terms_info
        self.possible_agents = list(AGENTS)
        self.agents = list(AGENTS)
        self.single_observation_space = spaces.Box(
            -NORM_BOUND, NORM_BOUND, (N_AGENTS, OBS_SIZE), np.float32
        )
        self.single_action_space = spaces.Box(-1.0, 1.0, (N_AGENTS, 2), np.float32)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.batch = MatchBatch(cfg, num_envs)
        terms = DEFAULT_TERMS if reward_terms is None else reward_terms
        self._rewards = BatchRewards(terms, num_envs)
        self._rngs: list[np.random.Generator | None] = [None] * num_envs
        self._started = False
        self._states: list[WorldState] | None = None  # for per-match reward terms only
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
        self._reset_matches(list(range(self.num_envs)), seeds)
        self._started = True
        self._autoreset[:] = False
        out = self.batch.last
        self._ball = out.ball
        self._states = self._all_states()
        return out.obs, self._base_infos(out)

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Advance every match 0.025 s (or reset it: next-step autoreset)."""
        if not self._started:
            raise RuntimeError("call reset() before step()")
        acts = self._validate(actions)
        stepped = ~self._autoreset
        batch = self.batch
        out = batch.step(acts[:, :ROBOTS_PER_TEAM], acts[:, ROBOTS_PER_TEAM:], stepped)
        has_prev = stepped & ~self._fresh & ~out.restarted
        self._fresh &= ~stepped
        again = np.flatnonzero(self._autoreset).tolist()
        if again:  # next-step autoreset: these matches start afresh instead of stepping
            self._reset_matches(again, [None] * len(again))
            out = batch.last
        prevs = states = None
        if self._rewards.per_match:
            old = self._states
            assert old is not None
            states = self._all_states()
            prevs = [old[i] if has_prev[i] else None for i in range(self.num_envs)]
            self._states = states
        swapped = batch.swapped.copy()
        step = StepBatch.of(out, swapped, prev_ball=self._ball, has_prev=has_prev,
                            stepped=stepped, states=states, prevs=prevs)  # fmt: skip
        self._ball = out.ball
        rewards, terms = self._rewards(step)
        terminated, truncated = out.terminated.copy(), out.truncated.copy()
        terminated[again] = truncated[again] = False
        self._autoreset = terminated | truncated
        infos = self._base_infos(out)
        if self.reward_terms_info:
            for key, value in terms.items():
                infos[key] = value
                infos[f"_{key}"] = stepped
        return out.obs, rewards, terminated, truncated, infos

    def state(self, i: int) -> WorldState:
        """Match i's current world state (privileged: for an opponent that reads it)."""
        return self.batch.state(i)

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One new (H, W, 3) uint8 frame per match, as `SyncVectorEnv.render` returns them,
        when render_mode is "rgb_array"; None before the first reset or without a render_mode
        (with a warning)."""
        if self.render_mode is None:
            gymnasium.logger.warn(
                "You are calling render method without specifying any render mode: "
                'VsssVectorEnv(..., render_mode="rgb_array")'
            )
            return None
        if not self._started:
            return None
        if self._renderer is None:
            self._renderer = FieldRenderer(self.cfg)
        return tuple(self._renderer.frame(self.batch.state(i)) for i in range(self.num_envs))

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

    def _reset_matches(self, indices: list[int], seeds: Sequence[int | None]) -> None:
        """Reset matches `indices` as `VsssParallelEnv.reset(seed)` resets its match."""
        match_seeds = []
        for i, seed in zip(indices, seeds, strict=True):
            if seed is not None or self._rngs[i] is None:
                self._rngs[i], _ = seeding.np_random(seed)
            rng = self._rngs[i]
            assert rng is not None
            # the single env draws an opponent seed too: drawn (and unused, every robot being
            # an agent) so that the stream's next match seed is the single env's
            match_seed, _opponent_seed = rng.integers(SEED_HIGH, size=2).tolist()
            match_seeds.append(match_seed)
        self._fresh[indices] = True
        self.batch.reset(indices, match_seeds)

    def _all_states(self) -> list[WorldState] | None:
        if not self._rewards.per_match:
            return None
        return [self.batch.state(i) for i in range(self.num_envs)]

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

    def _base_infos(self, out: BatchStep) -> dict[str, Any]:
        events = np.empty(self.num_envs, dtype=object)
        for i, e in enumerate(out.events):  # one by one: a slice assignment would unpack tuples
            events[i] = e
        every = np.ones(self.num_envs, dtype=bool)
        return {
            "score": self.batch.score.copy(),
            "_score": every,
            "events": events,
            "_events": every.copy(),
        }
