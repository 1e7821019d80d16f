"""Tournament formats and the matches they plan.

Every pairing is played as colour-swapped pairs on one seed: agent A blue against B yellow,
then B blue against A yellow, from the same kickoff and the same randomness, so that neither
the colour nor the seed's luck favours either side (the way chess-engine testing plays each
opening with both colours). Scores of such pairs are what the pentanomial statistics count.

- `round-robin`: every two participants meet `matches_per_pair` times.
- `gauntlet`: the first participant meets each of the others `matches_per_pair` times.
- `sprt`: two participants play pairs until the sequential test decides, or `max_pairs`.
- `ladder`: the league's standing ladder (`league.ladder`), never scheduled by a user: its
  roster is whoever is on it now (its `agents` are empty), and it plans colour-swapped pairs
  as it plays (`plan_ladder_pairs`), chosen by `analytics.ladder.next_pairs`.

Seeds derive from the tournament seed alone through numpy's SeedSequence, keyed by the
pairing and the pair number, so the same tournament config always plans the same matches.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Iterator, Sequence
from typing import Any, Literal

import numpy as np

from arena.config import ArenaConfig, Mode
from arena.variation import PROFILES

Format = Literal["round-robin", "gauntlet", "sprt", "ladder"]  # every stored tournament's
FORMATS: tuple[str, ...] = ("round-robin", "gauntlet", "sprt")  # those a user may schedule
LADDER = "ladder"
ALL_FORMATS: tuple[str, ...] = (*FORMATS, LADDER)
MAX_SEED = 2**31 - 1  # fits a 32-bit INTEGER column in every database
MAX_MATCHES = 1_000_000


class ScheduleError(ValueError):
    """A tournament that cannot be planned; the message says what to change."""


@dataclasses.dataclass(frozen=True, slots=True)
class TournamentConfig:
    """Everything that defines a tournament; stored with it as JSON."""

    format: Format
    # agent ids in seat order (gauntlet: the first is the challenger); a ladder's are empty
    # (its roster changes as it plays: `league.ladder.roster`)
    agents: tuple[int, ...]
    matches_per_pair: int = 10  # a ladder's is unused (it plays pairs)
    seed: int = 1
    mode: Mode = Mode.MATCH
    match_steps: int | None = None  # None: the mode's length
    step_budget_s: float = 0.025
    max_faults: int = 20
    # SPRT (format "sprt"): Elo bounds, error rates, and the cap on colour-swapped pairs
    elo0: float = 0.0
    elo1: float = 5.0
    alpha: float = 0.05
    beta: float = 0.05
    max_pairs: int = 500
    # the arena.variation profile every match plays under; None: `standard` for match and
    # official tournaments, `deterministic` in rsoccer mode (rSoccer's own random placement)
    variation: str | None = None

    def __post_init__(self) -> None:
        if self.format not in ALL_FORMATS:
            raise ScheduleError(f"unknown format {self.format!r}: expected one of {FORMATS}")
        object.__setattr__(self, "agents", tuple(int(a) for a in self.agents))
        object.__setattr__(self, "mode", Mode(self.mode))
        if self.variation is None:
            default = "deterministic" if self.mode is Mode.RSOCCER else "standard"
            object.__setattr__(self, "variation", default)
        if self.variation not in PROFILES:
            raise ScheduleError(
                f"unknown variation profile {self.variation!r}: expected one of "
                f"{', '.join(PROFILES)}"
            )
        if len(set(self.agents)) != len(self.agents):
            raise ScheduleError("an agent appears twice in the participant list")
        ladder = self.format == LADDER
        if len(self.agents) < 2 and not ladder:
            raise ScheduleError(f"a {self.format} tournament needs at least 2 agents")
        if self.format == "sprt" and len(self.agents) != 2:
            raise ScheduleError("an sprt match-up is between exactly two agents")
        if not 1 <= self.matches_per_pair <= 10_000 and not ladder:
            raise ScheduleError("matches_per_pair must be between 1 and 10000")
        if not 0 <= self.seed <= MAX_SEED:
            raise ScheduleError(f"seed must be between 0 and {MAX_SEED}")
        if self.step_budget_s <= 0 or self.max_faults < 1:
            raise ScheduleError("step_budget_s must be positive and max_faults at least 1")
        if self.format == "sprt":
            if not self.elo0 < self.elo1:
                raise ScheduleError("sprt needs elo0 < elo1")
            if not (0 < self.alpha < 1 and 0 < self.beta < 1):
                raise ScheduleError("sprt alpha and beta must be between 0 and 1")
            if not 1 <= self.max_pairs <= MAX_MATCHES // 2:
                raise ScheduleError(f"max_pairs must be between 1 and {MAX_MATCHES // 2}")
        if self.planned_total() > MAX_MATCHES:
            raise ScheduleError(f"{self.planned_total()} matches is over {MAX_MATCHES}")
        self.arena_config()  # validates mode and match_steps

    def arena_config(self) -> ArenaConfig:
        try:
            return ArenaConfig(
                mode=self.mode, match_steps=self.match_steps, variation=PROFILES[self.variation]
            )
        except (TypeError, ValueError) as err:
            raise ScheduleError(f"bad arena settings: {err}") from None

    def pairings(self) -> list[tuple[int, int]]:
        """The (seat, seat) pairings that meet (a ladder's: none fixed)."""
        n = len(self.agents)
        if self.format == LADDER:
            return []
        if self.format == "gauntlet":
            return [(0, j) for j in range(1, n)]
        return list(itertools.combinations(range(n), 2))

    def planned_total(self) -> int:
        """Matches the tournament will play (for sprt: at most; a ladder plans as it plays,
        without end: none up front)."""
        if self.format == "sprt":
            return 2 * self.max_pairs
        if self.format == LADDER:
            return 0
        return len(self.pairings()) * self.matches_per_pair

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["agents"] = list(self.agents)
        out["mode"] = self.mode.value
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TournamentConfig:
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - fields
        if unknown:
            raise ScheduleError(f"unknown tournament settings: {sorted(unknown)}")
        # a tournament stored before variation existed keeps playing as it was created
        data = {"variation": "deterministic", **data}
        try:
            return cls(**data)
        except TypeError as err:
            raise ScheduleError(f"bad tournament settings: {err}") from None


@dataclasses.dataclass(frozen=True, slots=True)
class PlannedMatch:
    ordinal: int
    pair: int  # colour-swapped pair number, unique within the tournament
    blue: int  # agent ids
    yellow: int
    seed: int


def derive_seed(tournament_seed: int, *key: int) -> int:
    """A match seed from the tournament seed and a key (pairing seats, pair number)."""
    state = np.random.SeedSequence(tournament_seed, spawn_key=tuple(key)).generate_state(1)
    return int(state[0]) & MAX_SEED


def plan(config: TournamentConfig) -> list[PlannedMatch]:
    """The whole plan of a round robin or gauntlet; nothing for an sprt or a ladder, which
    plan as they play (`plan_sprt_pairs`, `plan_ladder_pairs`)."""
    if config.format in ("sprt", LADDER):
        return []
    return list(_plan_pairings(config))


def _plan_pairings(config: TournamentConfig) -> Iterator[PlannedMatch]:
    ordinal = pair = 0
    for i, j in config.pairings():
        a, b = config.agents[i], config.agents[j]
        for k in range((config.matches_per_pair + 1) // 2):
            seed = derive_seed(config.seed, i, j, k)
            yield PlannedMatch(ordinal, pair, a, b, seed)
            ordinal += 1
            if 2 * k + 1 < config.matches_per_pair:  # an odd count leaves the last one single
                yield PlannedMatch(ordinal, pair, b, a, seed)
                ordinal += 1
            pair += 1


def plan_sprt_pairs(config: TournamentConfig, first_pair: int, count: int) -> list[PlannedMatch]:
    """Pairs `first_pair` .. `first_pair + count - 1` of an sprt match-up (capped at
    `max_pairs`), two matches each."""
    if config.format != "sprt":
        raise ScheduleError("plan_sprt_pairs is for sprt match-ups")
    a, b = config.agents
    out: list[PlannedMatch] = []
    for pair in range(first_pair, min(first_pair + count, config.max_pairs)):
        seed = derive_seed(config.seed, 0, 1, pair)
        out.append(PlannedMatch(2 * pair, pair, a, b, seed))
        out.append(PlannedMatch(2 * pair + 1, pair, b, a, seed))
    return out


def plan_ladder_pairs(
    config: TournamentConfig, first_pair: int, pairs: Sequence[tuple[int, int]]
) -> list[PlannedMatch]:
    """A ladder's pairs `first_pair`, `first_pair + 1`, ... between the agents of `pairs`
    (ids, (a, b): a blue first), two matches each on one opening seed derived from the
    ladder's seed and the pair number alone, so the ladder's openings replay exactly."""
    if config.format != LADDER:
        raise ScheduleError("plan_ladder_pairs is for ladders")
    out: list[PlannedMatch] = []
    for pair, (a, b) in enumerate(pairs, start=first_pair):
        if a == b:
            raise ScheduleError(f"a ladder pair of agent {a} against itself")
        seed = derive_seed(config.seed, pair)
        out.append(PlannedMatch(2 * pair, pair, a, b, seed))
        out.append(PlannedMatch(2 * pair + 1, pair, b, a, seed))
    return out
