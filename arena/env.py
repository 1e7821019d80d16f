"""PettingZoo and Gymnasium interfaces to a VSSS 3v3 match (`vsss_3v3_v0`).

Two envs over one `arena.match.Match`:

- `VsssParallelEnv` (PettingZoo parallel API): one agent per robot, any subset of the six
  robots controlled; `parallel_env(**kwargs)` builds it.
- `VsssTeamEnv` (Gymnasium, registered as "vsss/VsssTeam-v0"): the three robots of one team
  as a single (3, 2) action.

Robots nobody controls are driven by an `Opponent`: any callable
`opponent(team, obs, state) -> (3, 2)` actions in that team's frame, where `obs` is the team's
(3, 40) float32 observation and `state` the `WorldState`; only the rows of robots nobody
controls are used. If the opponent also has a `reset(seed: int)` method, the env calls it at
every reset with a seed drawn from the env's RNG, so a seeded reset makes the opponent
deterministic too. The default, `OUOpponent`, is rSoccer's: independent Ornstein–Uhlenbeck
noise per team, restarted every episode.

Rewards are rSoccer's VSSMA shaping reward (`arena.rewards`), per robot, in every mode: a goal
gives ±10 to each robot of a team and nothing else; other steps sum the reward terms. On the
first step after a reset, and on a step in which a restart (free ball, penalty, goal kick, half
time) re-placed the bodies, the terms get no previous state, so the ball teleport does not
count as ball progress. Extra terms (a trainer's subtask reward) plug in through
`reward_terms`.

Infos are cheap by default: "score" and "events" (objects the match has built anyway). The
per-term rewards ("reward_<term>") cost a float per term and robot every step, so they are
added only on request: `reward_terms_info=True`.

Episode end: in rsoccer mode a goal terminates the episode; the match clock truncates it in
every mode. In match and official modes a goal is followed by a kickoff and play continues.

Rendering: `render_mode="rgb_array"` makes `render()` return the current frame, a fresh
(H, W, 3) uint8 top-down image (`arena.render`), at `metadata["render_fps"]` = 1 / dt_s frames
a second. The renderer is built on the first `render()` call, so an env that never renders
pays nothing for it, and `step` is the same in every render mode.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from arena.config import ArenaConfig, Mode
from arena.events import restarted
from arena.match import Match, StepResult
from arena.observe import ACTION_SHAPE, NORM_BOUND, OBS_SIZE
from arena.opponent import Opponent, OUOpponent
from arena.render import RENDER_MODES, FieldRenderer, checked_render_mode, render_match
from arena.rewards import DEFAULT_TERMS, RewardFunction, RewardTerm
from arena.state import AGENTS, ROBOTS_PER_TEAM, SEED_HIGH, TEAMS, Side, WorldState
from arena.vector import VsssVectorEnv as VsssVectorEnv  # re-exported: N matches, one env

ENV_NAME = "vsss_3v3_v0"
TEAM_ENV_ID = "vsss/VsssTeam-v0"
RENDER_FPS = 40  # 1 / ArenaConfig().dt_s: one frame per step


class _Runner:
    """What both envs share: the match, the opponent, seeding and action assembly."""

    def __init__(
        self,
        cfg: ArenaConfig,
        opponent: Opponent | None,
        terms: Sequence[RewardTerm] | None,
        free_rows: dict[Side, list[int]],
        reward_teams: Sequence[int],
    ) -> None:
        self.match = Match(cfg)
        self.opponent = OUOpponent() if opponent is None else opponent
        self.terms = tuple(DEFAULT_TERMS if terms is None else terms)
        for term in self.terms:
            if not isinstance(term, RewardTerm):
                raise TypeError(f"reward term {term!r} does not satisfy arena.rewards.RewardTerm")
        self.reward_function = RewardFunction(self.terms)
        self.reward_teams = tuple(reward_teams)  # team indices whose rewards are wanted
        self._opponent_reset = getattr(self.opponent, "reset", None)
        # (team, team index, rows the opponent drives), only for teams with such rows
        self._free = [
            (team, t, _rows_index(free_rows[team]))
            for t, team in enumerate(TEAMS)
            if free_rows[team]
        ]
        self.actions = np.zeros((len(TEAMS), *ACTION_SHAPE))  # controlled rows filled by envs
        self.result: StepResult | None = None
        self._fresh = True

    def reset(self, rng: np.random.Generator) -> StepResult:
        match_seed, opponent_seed = rng.integers(SEED_HIGH, size=2).tolist()
        if self._opponent_reset is not None:
            self._opponent_reset(opponent_seed)
        self.result = self.match.reset(seed=match_seed)
        self._fresh = True
        return self.result

    def step(self) -> tuple[StepResult, WorldState | None]:
        """Step with `self.actions`; returns the result and the `prev` for the reward terms."""
        result = self.result
        if result is None:
            raise RuntimeError("call reset() before step()")
        acts = self.actions
        for team, t, rows in self._free:
            out = np.asarray(self.opponent(team, result.obs(team), result.view(team)))
            if out.shape != ACTION_SHAPE or out.dtype.kind not in "biuf":
                raise ValueError(
                    f"the opponent must return {ACTION_SHAPE} real actions for {team}, "
                    f"got shape {out.shape} dtype {out.dtype}"
                )
            acts[t, rows] = out[rows]
        new = self.match.step(acts[0], acts[1])
        prev: WorldState | None = result.state
        # after a restart the reward terms get no previous state (on a goal step the ±10 replaces
        # the terms anyway)
        if self._fresh or restarted(new.events):
            prev = None
        self._fresh = False
        self.result = new
        return new, prev

    def rewards(
        self, new: StepResult, prev: WorldState | None
    ) -> tuple[list[float], list[list[float]]]:
        """The per-robot rewards of the robots of `reward_teams` (three, or six in world
        order) and, per key of `reward_function.keys`, each term's per-robot values (Python
        floats: see `arena.rewards.RewardFunction`)."""
        function = self.reward_function
        if len(self.reward_teams) == len(TEAMS):  # both teams in one pass
            return function.all_robots(prev, new.state, new.wheel_mps, goal=new.goal)
        (t,) = self.reward_teams
        rows = slice(t * ROBOTS_PER_TEAM, (t + 1) * ROBOTS_PER_TEAM)
        return function(prev, new.state, TEAMS[t], new.wheel_mps[rows], goal=new.goal)


class _RunnerAccess:
    """Privileged access shared by both envs."""

    _runner: _Runner

    @property
    def match(self) -> Match:
        """The underlying match, for privileged access (state, possession, events)."""
        return self._runner.match

    @property
    def opponent(self) -> Opponent:
        """The policy driving the robots nobody controls."""
        return self._runner.opponent


class _Rendering:
    """`render_mode="rgb_array"` for both envs: the renderer is built on the first frame."""

    _runner: _Runner
    cfg: ArenaConfig
    metadata: dict[str, Any]
    render_mode: str | None
    _renderer: FieldRenderer | None

    def _init_render(self, render_mode: str | None) -> None:
        self.render_mode = checked_render_mode(render_mode)
        self._renderer = None
        fps = 1.0 / self.cfg.dt_s
        if fps != self.metadata["render_fps"]:  # a config with another dt_s: its own frame rate
            self.metadata = {**self.metadata, "render_fps": fps}

    def render(self) -> np.ndarray | None:
        """The current frame as a new (H, W, 3) uint8 array when render_mode is "rgb_array";
        None before the first reset (as Gymnasium's own envs do), and None with a warning when
        no render_mode was given."""
        if self.render_mode is None:
            spec = getattr(self, "spec", None)  # set by gymnasium.make
            example = (
                f'gymnasium.make("{spec.id}", render_mode="rgb_array")'
                if spec is not None
                else f'{type(self).__name__}(render_mode="rgb_array")'
            )
            gymnasium.logger.warn(
                "You are calling render method without specifying any render mode. "
                f"You can specify the render_mode at initialization, e.g. {example}"
            )
            return None
        if self._runner.result is None:
            return None
        if self._renderer is None:
            self._renderer = FieldRenderer(self.cfg)
        return render_match(self._runner.match, self._renderer)


def _rows_index(rows: list[int]) -> slice | np.ndarray:
    """An index for `rows` of a team's (3, 2) actions; a slice (cheaper) for the whole team."""
    return slice(None) if sorted(rows) == list(range(ROBOTS_PER_TEAM)) else np.array(rows)


def _obs_space() -> spaces.Box:
    return spaces.Box(-NORM_BOUND, NORM_BOUND, (OBS_SIZE,), np.float32)


def _act_space() -> spaces.Box:
    return spaces.Box(-1.0, 1.0, (2,), np.float32)


class VsssParallelEnv(_RunnerAccess, _Rendering, ParallelEnv):
    """VSSS 3v3 robot soccer, one PettingZoo agent per robot.

    ## Agents
    `possible_agents` are blue_0..blue_2, yellow_0..yellow_2; `agents` are the controlled
    ones (all six by default) while the episode runs, and [] once it has ended.

    ## Action Space
    Box(-1, 1, (2,), float32) per agent: [left, right] wheel speed as a fraction of the top
    speed (1.198 m/s), in the robot's own team frame. Out-of-range values are clipped and
    |v| < 0.05 m/s is a deadzone; NaN or infinity stops the wheel (an `invalid_action` event).

    ## Observation Space
    Box(-1.2, 1.2, (40,), float32) per agent: rSoccer's VSSMA layout in the team's frame
    (ball; the robot itself; its two teammates; the three opponents), see `arena.observe`.

    ## Rewards
    rSoccer's per-robot VSSMA reward (module docstring). `infos[agent]` holds "score" (blue,
    yellow) and "events", the step's typed match events; with `reward_terms_info=True` also
    each term as a float ("reward_goal", "reward_ball_grad", "reward_move", "reward_energy",
    and one per custom term), which sum to the reward.

    ## Episode End
    All agents terminate at a goal in rsoccer mode and truncate at the end of the match clock.

    ## Arguments
    cfg: ArenaConfig, default rsoccer mode. controlled: the agents to control (default all).
    opponent: the `Opponent` for the other robots (default `OUOpponent`). reward_terms: the
    reward terms (default `arena.rewards.DEFAULT_TERMS`). reward_terms_info: add the per-term
    rewards to the infos (default False). render_mode: None (default) or "rgb_array", for
    `render()` frames (module docstring).

    ## Version History
    v0: initial version.
    """

    metadata = {"name": ENV_NAME, "render_modes": list(RENDER_MODES), "render_fps": RENDER_FPS}

    def __init__(
        self,
        *,
        cfg: ArenaConfig | None = None,
        controlled: Sequence[str] | None = None,
        opponent: Opponent | None = None,
        reward_terms: Sequence[RewardTerm] | None = None,
        reward_terms_info: bool = False,
        render_mode: str | None = None,
    ) -> None:
        self.cfg = cfg if cfg is not None else ArenaConfig(mode=Mode.RSOCCER)
        self._init_render(render_mode)
        self.reward_terms_info = reward_terms_info
        self.possible_agents = list(AGENTS)
        chosen = set(AGENTS if controlled is None else controlled)
        unknown = sorted(chosen - set(AGENTS))
        if unknown:
            raise ValueError(f"unknown agents {unknown}: expected some of {list(AGENTS)}")
        if not chosen:
            raise ValueError("controlled must name at least one agent")
        self.controlled = [a for a in AGENTS if a in chosen]
        self.agents: list[str] = []
        # (agent, team index, row) in agent order
        self._slots = [
            (a, i // ROBOTS_PER_TEAM, i % ROBOTS_PER_TEAM)
            for i, a in enumerate(AGENTS)
            if a in chosen
        ]
        free = {team: [] for team in TEAMS}
        for i, a in enumerate(AGENTS):
            if a not in chosen:
                free[TEAMS[i // ROBOTS_PER_TEAM]].append(i % ROBOTS_PER_TEAM)
        # the rewards are computed for the teams with controlled robots; (agent, team index,
        # row, index of its robot in the runner's rewards) in agent order
        teams = sorted({t for _, t, _ in self._slots})
        self._outputs = [
            (a, t, row, row + ROBOTS_PER_TEAM * teams.index(t)) for a, t, row in self._slots
        ]
        self._runner = _Runner(self.cfg, opponent, reward_terms, free, teams)
        # the runner's actions as (6, 2) in world robot order, and the controlled agents' rows
        self._actions = self._runner.actions.reshape(len(AGENTS), 2)
        rows = [AGENTS.index(a) for a in self.controlled]
        self._rows = slice(None) if len(rows) == len(AGENTS) else np.array(rows)
        self._observation_spaces = {a: _obs_space() for a in AGENTS}
        self._action_spaces = {a: _act_space() for a in AGENTS}
        self.state_space = spaces.Box(-np.inf, np.inf, (4 + 6 * 2 * ROBOTS_PER_TEAM,), np.float32)
        self._np_random: np.random.Generator | None = None
        self._np_random_seed: int | None = None

    # --- PettingZoo API -------------------------------------------------------------------
    @property
    def np_random(self) -> np.random.Generator:
        """The env's generator (seeded by `reset(seed=...)`); match and opponent seeds come
        from it."""
        if self._np_random is None:
            self._np_random, self._np_random_seed = seeding.np_random()
        return self._np_random

    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self._action_spaces[agent]

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Start an episode; `seed` fixes placement and opponent noise, None continues the
        env's RNG stream."""
        if seed is not None:
            self._np_random, self._np_random_seed = seeding.np_random(seed)
        result = self._runner.reset(self.np_random)
        self.agents = self.controlled[:]
        obs = {a: result.obs(TEAMS[t])[row] for a, t, row in self._slots}
        infos = {a: {"score": result.score, "events": result.events} for a in self.agents}
        return obs, infos

    def step(
        self, actions: dict[str, Any]
    ) -> tuple[
        dict[str, np.ndarray],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        """Advance one 0.025 s step with an action for every live agent."""
        if not self.agents:
            raise RuntimeError("the episode is over (or never started): call reset()")
        runner = self._runner
        self._actions[self._rows] = self._stacked(actions)
        result, prev = runner.step()
        score, events = result.score, result.events
        keys = runner.reward_function.keys if self.reward_terms_info else None
        values, columns = runner.rewards(result, prev)
        team_obs = (result.obs_blue, result.obs_yellow)
        obs: dict[str, np.ndarray] = {}
        rewards: dict[str, float] = {}
        infos: dict[str, dict[str, Any]] = {}
        for agent, t, row, k in self._outputs:
            obs[agent] = team_obs[t][row]
            rewards[agent] = values[k]
            # a fresh dict per agent: a caller may keep or extend an agent's info
            if keys is None:
                infos[agent] = {"score": score, "events": events}
            else:
                info = {key: column[k] for key, column in zip(keys, columns, strict=True)}
                infos[agent] = {**info, "score": score, "events": events}
        terminations = dict.fromkeys(self.agents, result.terminated)
        truncations = dict.fromkeys(self.agents, result.truncated)
        if result.terminated or result.truncated:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def _stacked(self, actions: dict[str, Any]) -> np.ndarray:
        """The controlled agents' actions as one (n, 2) array, in `controlled` order.

        One `np.array` over the six actions costs less than half of checking and copying them
        one by one; only when it does not come out as (n, 2) real numbers are they checked one
        by one, to name the agent at fault.
        """
        try:
            rows = [actions[agent] for agent in self.controlled]
        except KeyError:
            missing = next(a for a in self.controlled if a not in actions)
            raise ValueError(f"missing action for agent {missing!r}") from None
        if len(actions) != len(rows):
            extra = sorted(map(str, set(actions) - set(self.controlled)))
            raise ValueError(f"actions for agents that are not controlled: {extra}")
        try:
            stacked = np.array(rows)
        except (ValueError, TypeError):  # ragged or not numbers: named below
            stacked = None
        if stacked is None or stacked.shape != (len(rows), 2) or stacked.dtype.kind not in "biuf":
            checked = zip(self.controlled, rows, strict=True)
            stacked = np.array([_robot_action(agent, action) for agent, action in checked])
        return stacked

    def state(self) -> np.ndarray:
        """Global state, world frame SI units, float32 (40,): ball x, y, vx, vy, then per
        robot (blue_0..yellow_2) x, y, theta, vx, vy, omega."""
        s = self.match.state
        return np.concatenate((s.ball, s.robots.ravel())).astype(np.float32)

    def close(self) -> None:
        pass


def _robot_action(agent: str, action: Any) -> np.ndarray:
    a = np.asarray(action)
    if a.shape != (2,) or a.dtype.kind not in "biuf":
        raise ValueError(
            f"action for agent {agent!r} must be 2 real numbers [left, right], "
            f"got shape {a.shape} dtype {a.dtype}"
        )
    return a


def parallel_env(**kwargs: Any) -> VsssParallelEnv:
    """PettingZoo's constructor convention: `VsssParallelEnv(**kwargs)`."""
    return VsssParallelEnv(**kwargs)


class VsssTeamEnv(_RunnerAccess, _Rendering, gymnasium.Env[np.ndarray, np.ndarray]):
    """VSSS 3v3 robot soccer for one team's three robots as a single Gymnasium agent.

    ## Action Space
    Box(-1, 1, (3, 2), float32): row k is robot k's [left, right] wheel speed fraction in the
    team's frame (see `VsssParallelEnv`).

    ## Observation Space
    Box(-1.2, 1.2, (3, 40), float32): row k is robot k's observation (`arena.observe`).

    ## Rewards
    The mean of the three robots' rSoccer rewards. `info["rewards"]` is the (3,) per-robot
    reward, plus "score" and "events"; with `reward_terms_info=True` also
    `info["reward_<term>"]`, each term's (3,) contribution.

    ## Episode End
    terminated at a goal in rsoccer mode; truncated at the end of the match clock (the match
    keeps its own clock, so no TimeLimit is needed).

    ## Arguments
    cfg (default rsoccer mode), team ("blue"), opponent (drives the other team, default
    `OUOpponent`), reward_terms (default `arena.rewards.DEFAULT_TERMS`), reward_terms_info
    (add the per-term rewards to the info, default False), render_mode (None or "rgb_array",
    for `render()` frames, see the module docstring; `gymnasium.make` passes it through).

    ## Version History
    v0: initial version.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": RENDER_FPS}

    def __init__(
        self,
        *,
        cfg: ArenaConfig | None = None,
        team: Side = "blue",
        opponent: Opponent | None = None,
        reward_terms: Sequence[RewardTerm] | None = None,
        reward_terms_info: bool = False,
        render_mode: str | None = None,
    ) -> None:
        if team not in TEAMS:
            raise ValueError(f"unknown team {team!r}: expected 'blue' or 'yellow'")
        self.cfg = cfg if cfg is not None else ArenaConfig(mode=Mode.RSOCCER)
        self._init_render(render_mode)
        self.team: Side = team
        self.reward_terms_info = reward_terms_info
        self._t = TEAMS.index(team)
        rows = list(range(ROBOTS_PER_TEAM))
        free: dict[Side, list[int]] = {tm: ([] if tm == team else rows) for tm in TEAMS}
        self._runner = _Runner(self.cfg, opponent, reward_terms, free, [self._t])
        self.action_space = spaces.Box(-1.0, 1.0, ACTION_SHAPE, np.float32)
        self.observation_space = spaces.Box(
            -NORM_BOUND, NORM_BOUND, (ROBOTS_PER_TEAM, OBS_SIZE), np.float32
        )

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        result = self._runner.reset(self.np_random)
        return result.obs(self.team), {"score": result.score, "events": result.events}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        runner = self._runner
        runner.actions[self._t] = _team_action(action)
        result, prev = runner.step()
        reward, columns = runner.rewards(result, prev)
        info: dict[str, Any] = {"rewards": np.array(reward)}
        if self.reward_terms_info:
            keys = runner.reward_function.keys
            info.update((k, np.array(c)) for k, c in zip(keys, columns, strict=True))
        info["score"] = result.score
        info["events"] = result.events
        return (
            result.obs(self.team),
            sum(reward) / ROBOTS_PER_TEAM,  # the mean, without numpy's overhead
            result.terminated,
            result.truncated,
            info,
        )


def _team_action(action: Any) -> np.ndarray:
    a = np.asarray(action)
    if a.shape != ACTION_SHAPE or a.dtype.kind not in "biuf":
        raise ValueError(
            f"action must be {ACTION_SHAPE} real numbers ([left, right] per robot), "
            f"got shape {a.shape} dtype {a.dtype}"
        )
    return a


if TEAM_ENV_ID not in gymnasium.registry:
    gymnasium.register(id=TEAM_ENV_ID, entry_point="arena.env:VsssTeamEnv")
