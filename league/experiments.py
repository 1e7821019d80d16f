"""The paper's experiments on our arena (`vsss experiment paper`), as league tournaments.

Each comparison is a gauntlet tournament recorded in the league database (colour-swapped
pairs of 2000-step `match`-mode games), read back through `league.queries` and summarised by
`analytics`: W/D/L with Wilson intervals, per-match means with bootstrap intervals.

Training seeds: `PaperSetup.phrl` and `PaperSetup.matd3` hold one bundle per training seed,
paired by position (P-HRL seed i plays MATD3 seed i). Figures pooled over seeds come with an
interval from a bootstrap nested in two levels (`analytics.repeats.nested_bootstrap_mean`):
the seeds, and within each seed its colour-swapped pairs, so the spread between training
runs is in the interval rather than hidden by the number of games.

- RQ1: P-HRL against MATD3, per seed pair and pooled: W/D/L, goals, possession, passes,
  interceptions.
- RQ2: adaptation to a new opponent, MADDPG, for every seed: P-HRL trains only its coach
  (`agents.phrl.adapt`) and MATD3 its whole network (its training run resumed against the
  MADDPG bundle, a match's length of env steps per match, the replay buffer refilled),
  checkpoints after 0, 5 and 10 matches, each evaluated over `matches` games.
- RQ3 (Table II): the SPPN, NN and RN coaches on the same controllers (the first P-HRL seed's)
  against the first MATD3 seed, and ours, the SPPN mixed with constant deceleration
  (`agents.phrl.sppn.DecelSPPN`): score and the coach's top-1 / top-2 accuracy on the zone the
  ball is in T_p steps later, measured on a separate set of matches (one pass of
  `collect_pairs` per coach), beside two physics baselines on the same pairs (persistence and
  constant deceleration, `agents.phrl.predict.baseline_hits`), each with an interval from a
  bootstrap over whole matches (`accuracy_ci`).
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd

from agents.phrl.predict import baseline_hits
from analytics.matchups import matchup_table
from analytics.repeats import (
    clustered_bootstrap_mean,
    distinct_count,
    nested_bootstrap_mean,
    resampling_units,
)
from analytics.stats import wilson_interval

BUNDLES = Path(__file__).resolve().parent.parent / "agents" / "bundles"
PAPER_BUNDLES = BUNDLES / "paper"  # the training seeds of the experiments
RQ2_CHECKPOINTS = (0, 5, 10)
RQ2_METHODS = ("P-HRL (coach adapted)", "MATD3 (fine-tuned)")
# the zone predictors of RQ3: the coach, then the baselines of `baseline_accuracies`
PREDICTORS = ("coach", "persistence", "decel")
ACCURACY_SEED = 0  # one seed for every accuracy: each predictor resampled over the same matches
# RQ3's pairs come from matches seeded from here on (plus the tournament seed): far from the
# seeds a coach is fitted on (`phrl-adapt --seed S` plays seeds S, S + 1, ...), so that no
# scoring match opens as one the coach learned from (the opening variation follows the seed)
RQ3_PAIR_SEEDS = 1_000_000


@dataclasses.dataclass(frozen=True, slots=True)
class PaperSetup:
    """Which bundles play which part, and how many matches."""

    # one bundle per training seed, P-HRL's i-th paired with MATD3's i-th (RQ1, RQ2); RQ3's
    # NN and RN coaches share the first P-HRL seed's controllers. By default the seeds of
    # agents/bundles/paper, trained by one pipeline at one budget, then two stages of mutual
    # training, each pair's P-HRL run against its MATD3 run and back (its README section)
    phrl: tuple[Path, ...] = tuple(PAPER_BUNDLES / f"phrl-s{i}" for i in range(3))
    phrl_nn: Path = PAPER_BUNDLES / "phrl-s0-nn"
    phrl_rn: Path = PAPER_BUNDLES / "phrl-s0-rn"
    phrl_sd: Path = PAPER_BUNDLES / "phrl-s0-sd"  # the SPPN mixed with constant deceleration
    matd3: tuple[Path, ...] = tuple(PAPER_BUNDLES / f"matd3-s{i}" for i in range(3))
    # a new opponent, neither method trained against it: MADDPG by the seeds' pipeline and
    # budget (the bundles README)
    maddpg: Path = PAPER_BUNDLES / "maddpg-s0b"
    matches: int = 50
    seed: int = 1
    workers: int | None = None
    match_steps: int | None = None  # None: the mode's 2000
    variation: str = "standard"  # the arena.variation profile of every game, played or collected

    def __post_init__(self) -> None:
        for name in ("phrl", "matd3"):  # one path or several: always a tuple of paths
            value = getattr(self, name)
            paths = (value,) if isinstance(value, str | Path) else tuple(value)
            object.__setattr__(self, name, tuple(Path(p) for p in paths))
        if not self.phrl or len(self.phrl) != len(self.matd3):
            raise ValueError(f"P-HRL and MATD3 need one bundle per training seed each, as many "
                             f"of one as of the other: got {len(self.phrl)} and "
                             f"{len(self.matd3)}")  # fmt: skip

    @property
    def bundles(self) -> tuple[Path, ...]:
        """Every bundle the experiments play."""
        return (*self.phrl, self.phrl_nn, self.phrl_rn, self.phrl_sd, *self.matd3, self.maddpg)

    @property
    def seeds(self) -> int:
        return len(self.phrl)

    @property
    def arena(self):
        from arena.config import ArenaConfig
        from arena.variation import profile

        return ArenaConfig(match_steps=self.match_steps, variation=profile(self.variation))


@dataclasses.dataclass(slots=True)
class Gauntlet:
    """One agent's games against one opponent, from the league database."""

    label: str
    opponent: str
    table: pd.Series  # analytics.matchups.matchup_table's row
    kpis: pd.DataFrame  # team KPI rows of the agent, one per match
    opponent_kpis: pd.DataFrame
    goal_diff: np.ndarray  # per match, the agent's goals minus the opponent's
    distinct: int  # distinct trajectories among the games (analytics.repeats)
    # per match (in the order of goal_diff and of the KPI rows): its resampling unit, the
    # colour-swapped pair it belongs to (`analytics.repeats.resampling_units`)
    units: np.ndarray

    def per_match(self, key: str) -> np.ndarray:
        """Per match: "goal_diff", "win", "draw", "loss", or a KPI of the agent ("goals",
        "possession", ...) or of its opponent ("opponent_goals", ...)."""
        outcomes = {"goal_diff": self.goal_diff, "win": self.goal_diff > 0,
                    "draw": self.goal_diff == 0, "loss": self.goal_diff < 0}  # fmt: skip
        if key in outcomes:
            return np.asarray(outcomes[key], dtype=np.float64)
        frame = self.kpis
        if key.startswith("opponent_"):
            frame, key = self.opponent_kpis, key[len("opponent_") :]
        return frame[key].to_numpy(dtype=np.float64)


def gauntlet(agent: Path | str, opponent: Path | str, setup: PaperSetup, name: str) -> Gauntlet:
    """Play and record `setup.matches` games of `agent` against `opponent`."""
    from league.db import open_database
    from league.models import Agent, TournamentEntry
    from league.queries import games_frame, team_kpi_frame
    from league.settings import get_settings
    from league.tournaments import run, schedule

    db = open_database()
    try:
        tid, _ = schedule(
            db, [str(agent), str(opponent)], name=name, format="gauntlet",
            matches_per_pair=setup.matches, seed=setup.seed, match_steps=setup.match_steps,
            variation=setup.variation,
        )  # fmt: skip
        run(db, tid, data_dir=get_settings().data_dir, workers=setup.workers)
        with db.session() as session:
            labels = {}
            for seat in (0, 1):
                entry = session.query(TournamentEntry).filter_by(tournament_id=tid, seat=seat)
                labels[seat] = session.get(Agent, entry.one().agent_id).label
            games = games_frame(session, tournament_id=tid)
            kpis = team_kpi_frame(session, tournament_id=tid)
    finally:
        db.dispose()
    me, them = labels[0], labels[1]
    table = matchup_table(games, me).set_index("opponent").loc[them]
    blue = games["blue"] == me
    diff = np.where(blue, games["goals_blue"] - games["goals_yellow"],
                    games["goals_yellow"] - games["goals_blue"])  # fmt: skip
    order = games["match_id"].to_numpy()

    def side(label: str) -> pd.DataFrame:  # one KPI row per game, in the games' order
        rows = kpis[kpis["agent"] == label].set_index("match_id")
        return rows.loc[order].reset_index()

    return Gauntlet(me, them, table, side(me), side(them), diff.astype(np.float64),
                    distinct_count(games), resampling_units(games))  # fmt: skip


def pooled(gauntlets: list[Gauntlet], key: str, *, seed: int = 0) -> tuple[float, float, float]:
    """(mean, low, high) of `key` (`Gauntlet.per_match`) over the games of several training
    seeds, one gauntlet each: a bootstrap over the seeds and, within each, over its
    colour-swapped pairs (`nested_bootstrap_mean`)."""
    values = np.concatenate([g.per_match(key) for g in gauntlets])
    outer = np.concatenate([np.full(len(g.goal_diff), i) for i, g in enumerate(gauntlets)])
    inner = np.concatenate([g.units for g in gauntlets])
    return nested_bootstrap_mean(values, outer, inner, rng=np.random.default_rng(seed))


def accuracy_ci(
    hits: np.ndarray, episodes: np.ndarray, *, seed: int = ACCURACY_SEED, n_boot: int = 1000
) -> tuple[float, float, float]:
    """(accuracy, low, high): the mean of per-pair hits (or of any per-pair values, such as
    the difference of two predictors' hits) with its 95 % percentile interval from a bootstrap
    over whole matches, `episodes` naming each pair's match. The pairs of one match are
    correlated (each label is the next pair's ball), so a Wilson interval, or a bootstrap that
    draws pairs one by one, would count them as independent and come out too narrow."""
    values = np.asarray(hits, dtype=np.float64)
    return clustered_bootstrap_mean(values, np.asarray(episodes), n_boot=n_boot,
                                    rng=np.random.default_rng(seed))  # fmt: skip


@dataclasses.dataclass(frozen=True, slots=True, eq=False)
class CoachPredictions:
    """One coach in RQ3: its games against MATD3 and, for each D2 pair of the further matches
    (an observation every `t_p` steps, labelled with the ball's zone `t_p` steps later), the
    match it came from (`episodes`) and whether each predictor has the label in its top 1 and
    top 2: the coach (`top1`, `top2`) and the two baselines (`baseline_hits`)."""

    games: Gauntlet
    episodes: np.ndarray
    t_p: int
    top1: np.ndarray
    top2: np.ndarray
    persistence_top1: np.ndarray
    persistence_top2: np.ndarray
    decel_top1: np.ndarray
    decel_top2: np.ndarray

    def __post_init__(self) -> None:
        for k in (1, 2):
            for predictor in PREDICTORS:
                if np.shape(self.hits(predictor, k)) != np.shape(self.episodes):
                    raise ValueError(f"{predictor} top-{k} hits must have one entry per pair")

    @property
    def pairs(self) -> int:
        return len(self.episodes)

    @property
    def matches(self) -> int:
        """The matches the pairs came from."""
        return int(np.unique(self.episodes).size)

    def hits(self, predictor: str, k: int) -> np.ndarray:
        """Per pair, whether `predictor` (one of `PREDICTORS`) has the label in its top `k`
        (1 or 2)."""
        if predictor not in PREDICTORS or k not in (1, 2):
            raise ValueError(f"expected a predictor of {PREDICTORS} and k 1 or 2, got "
                             f"{predictor!r}, {k!r}")  # fmt: skip
        return getattr(self, f"top{k}" if predictor == "coach" else f"{predictor}_top{k}")

    def accuracy(self, predictor: str, k: int) -> tuple[float, float, float]:
        """`predictor`'s top-`k` accuracy with its interval over matches (`accuracy_ci`)."""
        return accuracy_ci(self.hits(predictor, k), self.episodes)


def rq1(setup: PaperSetup) -> list[Gauntlet]:
    """P-HRL against MATD3, one gauntlet per training seed pair."""
    pairs = enumerate(zip(setup.phrl, setup.matd3, strict=True))
    return [gauntlet(phrl, matd3, setup, f"paper RQ1: P-HRL vs MATD3, seed pair {i}")
            for i, (phrl, matd3) in pairs]  # fmt: skip


def rq2(setup: PaperSetup, workdir: Path) -> dict[str, dict[int, list[Gauntlet]]]:
    """Both methods' checkpoints after 0, 5 and 10 matches against MADDPG, for every training
    seed, each evaluated: by method, by checkpoint, one gauntlet per seed."""
    out: dict[str, dict[int, list[Gauntlet]]] = {
        method: {n: [] for n in RQ2_CHECKPOINTS} for method in RQ2_METHODS
    }
    for i, (phrl, matd3) in enumerate(zip(setup.phrl, setup.matd3, strict=True)):
        for method, by_n in _rq2_seed(setup, phrl, matd3, workdir / f"seed-{i}", i).items():
            for n, g in by_n.items():
                out[method][n].append(g)
    return out


def _rq2_seed(
    setup: PaperSetup, phrl_source: Path, matd3_source: Path, workdir: Path, index: int
) -> dict[str, dict[int, Gauntlet]]:
    """RQ2 for one training seed (`index`) of each method."""
    from agents.marl.train import Trainer
    from agents.phrl.adapt import AdaptConfig, adapt_coach

    workdir.mkdir(parents=True, exist_ok=True)
    out: dict[str, dict[int, Gauntlet]] = {method: {} for method in RQ2_METHODS}
    run = workdir / "matd3-finetune"
    shutil.rmtree(run, ignore_errors=True)
    shutil.copytree(matd3_source, run)
    # where the run stands, read from its state rather than by building a whole trainer
    start = int(json.loads((run / "training" / "state.json").read_text())["step"])
    for n in RQ2_CHECKPOINTS:
        phrl, matd3 = phrl_source, matd3_source
        if n:
            phrl, _ = adapt_coach(
                phrl_source, workdir / f"phrl-adapted-{n}", opponents=[str(setup.maddpg)],
                matches=n, name=f"phrl-adapted-{n}-s{index}",
                adapt=AdaptConfig(seed=setup.seed), cfg=setup.arena,
            )  # fmt: skip
            per_match = setup.arena.steps_per_match
            # no periodic evaluation in this stage: each checkpoint is evaluated below
            trainer = Trainer.resume(run, steps=start + n * per_match,
                                     opponent=str(setup.maddpg), eval_every=0)  # fmt: skip
            trainer.run()
            matd3 = workdir / f"matd3-finetuned-{n}"
            shutil.rmtree(matd3, ignore_errors=True)
            shutil.copytree(run, matd3, ignore=shutil.ignore_patterns("state.*"))
            _rename(matd3, f"matd3-finetuned-{n}-s{index}")
        for method, bundle in zip(RQ2_METHODS, (phrl, matd3), strict=True):
            title = f"paper RQ2: {method.split()[0]} seed {index} after {n} matches"
            out[method][n] = gauntlet(bundle, setup.maddpg, setup, title)
    return out


def _rename(bundle: Path, name: str) -> None:
    """Give a copied bundle its own name, so the league keeps it apart from its source."""
    toml = bundle / "agent.toml"
    lines = toml.read_text().splitlines()
    lines = [f'name = "{name}"' if ln.startswith("name = ") else ln for ln in lines]
    toml.write_text("\n".join(lines) + "\n")


def rq3(setup: PaperSetup) -> dict[str, CoachPredictions]:
    """Table II: each coach's games against the first MATD3 seed, and its predictions and the
    baselines' on the pairs of `setup.matches` further matches against it."""
    from agents.phrl.adapt import collect_pairs
    from agents.phrl.predict import RandomNearest, numpy_probs
    from agents.registry import make_team

    cfg = setup.arena
    out = {}
    matd3 = setup.matd3[0]
    coaches = (("SPPN", setup.phrl[0]), ("NN", setup.phrl_nn), ("RN", setup.phrl_rn),
               ("SPPN+decel", setup.phrl_sd))  # fmt: skip
    for coach, bundle in coaches:
        games = gauntlet(bundle, matd3, setup, f"paper RQ3: {coach} coach vs MATD3")
        data = collect_pairs(bundle, [str(matd3)], setup.matches,
                             seed=RQ3_PAIR_SEEDS + setup.seed, cfg=cfg)  # fmt: skip
        obs, labels = data.all_pairs()
        team = make_team(bundle)
        t_p = team.coach.machine.t_p
        if team.coach_kind == "rn":
            rn, rng = RandomNearest(cfg), np.random.default_rng(setup.seed)
            ranked = np.stack([rn.ranked(o, rng)[:2] for o in obs])
        else:
            probs = numpy_probs(team.predictor_state, obs, team.coach_kind, t_p=t_p, cfg=cfg)
            ranked = np.argsort(-probs, axis=1)[:, :2]
        out[coach] = CoachPredictions(
            games=games, episodes=data.all_episodes(), t_p=t_p, top1=ranked[:, 0] == labels,
            top2=(ranked == labels[:, None]).any(axis=1),
            **baseline_hits(obs, labels, cfg=cfg, t_p=t_p),
        )  # fmt: skip
    return out


def wdl_cells(table: pd.Series) -> str:
    n = int(table["wins"] + table["draws"] + table["losses"])
    cells = []
    for key in ("wins", "draws", "losses"):
        lo, hi = wilson_interval(float(table[key]), n)
        cells.append(f"{int(table[key])} ({table[key] / n:.0%} [{lo:.0%}, {hi:.0%}])")
    return " / ".join(cells)
