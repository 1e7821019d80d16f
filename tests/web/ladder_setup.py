"""A small ladder for the web tests: the default ladder with known pairs played on it (short,
deterministic matches recorded as a worker records them), and its board refitted."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

from sqlalchemy import func, select

from league.batch import play_batch
from league.boards import refresh_boards
from league.db import Database
from league.ladder import ensure_ladder
from league.models import Match, Tournament
from league.registration import resolve_agent
from league.schedule import TournamentConfig, plan_ladder_pairs
from league.store import add_matches, claim_batch, job_for, record_outcome

STEPS = 60  # short matches: the tests read their results, not their football


def make_ladder(db: Database, *, match_steps: int = STEPS) -> int:
    """The default ladder's id, made (with `match_steps`) if there is none."""
    with db.session() as session:
        return ensure_ladder(session, match_steps=match_steps).id


def play_ladder_pairs(
    db: Database, data_dir: Path, pairs: Sequence[tuple[str, str]], *, refit: bool = True
) -> int:
    """Plan and play the colour-swapped `pairs` (agent references) on the default ladder as
    its next pairs, record them, and (with `refit`) refit the boards with the bootstrap, which
    stores a rating snapshot; returns the ladder's id."""
    ladder_id = make_ladder(db)
    with db.session() as session:
        ladder = session.get(Tournament, ladder_id)
        config = TournamentConfig.from_dict(ladder.config)
        # the nominal kickoffs: the tests read known results
        config = dataclasses.replace(config, variation="deterministic")
        chosen = [(resolve_agent(session, a).id, resolve_agent(session, b).id) for a, b in pairs]
        last = session.scalar(select(func.max(Match.pair)).where(Match.tournament_id == ladder_id))
        first = 0 if last is None else last + 1
        add_matches(session, ladder, plan_ladder_pairs(config, first, chosen), config)
    while True:
        with db.session() as session:
            jobs = [job_for(m) for m in claim_batch(session, ladder_id, "test", size=10)]
        if not jobs:
            break
        for outcome in play_batch(jobs):
            assert record_outcome(db, outcome, runner_id="test", data_dir=data_dir)
    if refit:
        refresh_boards(db)
    return ladder_id
