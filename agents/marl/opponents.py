"""The trainers' opponents: who drives yellow in one env (`make_opponent`) or in N at once.

In the single env the opponent is an `arena.opponent.Opponent` the env calls each step and
resets with a seed from its own RNG at every episode. Over `VsssVectorEnv`'s N matches the
trainer drives yellow itself: `VectorOpponent` gives the same team the N matches'
observations each step and restarts one match's team when that match starts a new episode,
with the seed the single env would have given it (`EpisodeSeeds`), so that match i's
episodes are, opponent included, the single env's after `reset(seed=seed + i)`.

How a team plays N matches: one `act_batch` call for all of them where the team can restart
one row of its lockstep batch by itself (`reset_rows`, which `agents.scripted.ScriptedTeam`
has); otherwise one copy of the team per match, each reset and asked (`reset`, `act`) as the
single env's `agents.base.TeamOpponent` does, since the Team protocol's `reset_batch` restarts
every match at once.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from gymnasium.utils import seeding

from agents.base import Team, TeamObservation, TeamOpponent
from agents.registry import make_builtin, make_team
from arena.observe import ACTION_SHAPE
from arena.state import SEED_HIGH, Side, WorldState

OPPONENTS = ("scripted", "random", "still", "mixed")
MIXED = ("scripted", "random")  # the teams of the "mixed" opponent, in the order it picks them
SIDE: Side = "yellow"  # the trainers' opponent drives yellow


def mixed_pick(seed: int | None, teams: int = len(MIXED)) -> tuple[int, int]:
    """The "mixed" opponent's episode: which of `MIXED` (or of a pool of `teams` teams) plays
    it (even odds) and that team's seed, both from the episode's opponent seed."""
    rng = np.random.default_rng(seed)
    return int(rng.integers(teams)), int(rng.integers(2**31))


class MixedOpponent:
    """Each episode, the scripted team or the random team (even odds, from the reset seed):
    the random episodes give a learning team early successes, the scripted ones a real test."""

    def __init__(self) -> None:
        self.choices = [TeamOpponent(make_builtin(name)) for name in MIXED]
        self.current = self.choices[0]

    def reset(self, seed: int | None = None) -> None:
        pick, team_seed = mixed_pick(seed)
        self.current = self.choices[pick]
        self.current.reset(team_seed)

    def __call__(self, side: str, obs: np.ndarray, state: Any) -> np.ndarray:
        return self.current(side, obs, state)


def make_opponent(name: str) -> TeamOpponent | MixedOpponent:
    """The training opponent by name: a built-in team, "mixed" (scripted or random), or a
    bundle path (fine-tuning against a learned team)."""
    if name == "mixed":
        return MixedOpponent()
    if name in OPPONENTS:
        return TeamOpponent(make_builtin(name))
    return TeamOpponent(make_team(name))


class EpisodeSeeds:
    """The opponent seed of every episode of `VsssVectorEnv.reset(seed=seed)`'s matches.

    Match i plays the single env's episodes after `reset(seed=seed + i)`: its RNG stream is
    seeded so, and each episode's reset draws (match seed, opponent seed) from it (the vector
    env draws the opponent seed and leaves it unused, since it drives no robot itself). This
    replays the same stream, so `next(i)` is the seed the single env would give match i's
    opponent at its next episode (tests/agents/test_marl_vector.py checks it against the
    single env's own calls).
    """

    def __init__(self, seed: int, n: int) -> None:
        self._rngs = [seeding.np_random(seed + i)[0] for i in range(n)]

    def next(self, i: int) -> int:
        """The opponent seed of match i's next episode."""
        _match_seed, opponent_seed = self._rngs[i].integers(SEED_HIGH, size=2).tolist()
        return int(opponent_seed)


class _Lockstep:
    """One team for all n matches: one `act_batch` call, rows restarted by `reset_rows`."""

    def __init__(self, team: Any, n: int) -> None:
        self.team, self.n = team, n
        self.privileged = bool(getattr(team, "privileged", False))

    def start(self, seeds: Sequence[int]) -> None:
        self.team.reset_batch(list(seeds))

    def restart(self, i: int, seed: int) -> None:
        # the only team with `reset_rows` (ScriptedTeam) has no randomness: no seed to give it
        self.team.reset_rows([i])

    def act(self, rows: np.ndarray, observe: Callable[[int, bool], TeamObservation]) -> np.ndarray:
        """(len(rows), 3, 2): the team acts for every match (its batch is all n), and the
        actions of `rows` are kept."""
        observations = [observe(i, self.privileged) for i in range(self.n)]
        return np.asarray(self.team.act_batch(observations), dtype=np.float32)[rows]


class _Copies:
    """One copy of the team per match, reset and asked one by one as `TeamOpponent` does."""

    def __init__(self, first: Team, factory: Callable[[], Team], n: int) -> None:
        self.teams = [first, *(factory() for _ in range(n - 1))]
        self.privileged = bool(getattr(self.teams[0], "privileged", False))

    def start(self, seeds: Sequence[int]) -> None:
        for team, seed in zip(self.teams, seeds, strict=True):
            team.reset(seed)

    def restart(self, i: int, seed: int) -> None:
        self.teams[i].reset(seed)

    def act(self, rows: np.ndarray, observe: Callable[[int, bool], TeamObservation]) -> np.ndarray:
        out = np.zeros((len(rows), *ACTION_SHAPE), dtype=np.float32)
        for k, i in enumerate(rows.tolist()):
            out[k] = self.teams[i].act(observe(i, self.privileged))
        return out


def _group(factory: Callable[[], Team], n: int) -> _Lockstep | _Copies:
    team = factory()
    if callable(getattr(team, "reset_rows", None)):
        return _Lockstep(team, n)
    return _Copies(team, factory, n)


class VectorOpponent:
    """`make_opponent(name)` driving yellow in n lockstep matches (module docstring).

    `start(seeds)` begins every match's first episode, `restart(i, seed)` a new episode of
    match i alone; `act(obs, states)` gives the (n, 3, 2) actions, in the team's frame, for
    the team's (n, 3, 40) observations and the matches' (world-frame) states.

    `name` is an opponent of `OPPONENTS` or a bundle path; or, with `pool`, the teams (built-in
    names or bundle paths) of which one, drawn at even odds from each episode's seed as
    "mixed" draws, plays each episode. `side` is the colour the team drives (yellow, the
    trainers' opponent; blue for an expert driving or labelling the learning team's robots).
    """

    def __init__(self, name: str, n: int, *, pool: Sequence[str] = (), side: Side = SIDE) -> None:
        if pool:
            names: tuple[str, ...] = tuple(pool)
        elif name in OPPONENTS:
            names = MIXED if name == "mixed" else (name,)
        else:  # a bundle
            names = (name,)
        self.groups = [_group(lambda team=team: make_team(team), n) for team in names]
        self.mixed = len(names) > 1
        self.side = side
        self.n = n
        self.playing = np.zeros(n, dtype=np.int64)  # the group that plays each match

    def _pick(self, seed: int) -> tuple[int, int]:
        return mixed_pick(seed, len(self.groups)) if self.mixed else (0, seed)

    def start(self, seeds: Sequence[int]) -> None:
        """The first episode of every match, with these opponent seeds."""
        if len(seeds) != self.n:
            raise ValueError(f"{len(seeds)} seeds for {self.n} matches")
        picks = [self._pick(int(s)) for s in seeds]
        self.playing[:] = [p for p, _ in picks]
        for g, group in enumerate(self.groups):
            # every group starts all n rows; a row another group plays restarts when it is
            # this group's turn again
            group.start([s if p == g else 0 for p, s in picks])

    def restart(self, i: int, seed: int) -> None:
        """A new episode of match i, with this opponent seed."""
        pick, team_seed = self._pick(int(seed))
        self.playing[i] = pick
        self.groups[pick].restart(i, team_seed)

    def act(self, obs: np.ndarray, states: Sequence[WorldState]) -> np.ndarray:
        """(n, 3, 2) float32 actions for yellow's (n, 3, 40) observations."""
        frames: dict[int, WorldState] = {}

        side = self.side

        def observe(i: int, privileged: bool) -> TeamObservation:
            state = states[i]
            seen = None
            if privileged:
                seen = frames.get(i)
                if seen is None:
                    seen = frames[i] = state.in_frame(side)
            return TeamObservation(side=side, step=state.step, obs=obs[i], state=seen)

        out = np.zeros((self.n, *ACTION_SHAPE), dtype=np.float32)
        for g, group in enumerate(self.groups):
            rows = np.flatnonzero(self.playing == g)
            if len(rows):
                out[rows] = group.act(rows, observe)
        return out
