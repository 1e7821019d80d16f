"""A team whose act never returns: the worker's watchdog ends the batch within seconds."""

from __future__ import annotations

import time

from arena.config import ArenaConfig
from league.executors import LocalExecutor
from league.jobs import AgentSpec, MatchJob


def test_a_hung_team_fails_its_batch_quickly_and_the_next_batch_plays():
    arena = ArenaConfig(match_steps=30).to_dict()
    hang = AgentSpec(1, "hang", "hang")
    still, rand = AgentSpec(2, "still", "still"), AgentSpec(3, "random", "random")
    batches = [[MatchJob(1, hang, still, 1, arena)], [MatchJob(2, rand, still, 2, arena)]]
    started = time.monotonic()
    with LocalExecutor(workers=1, work="executor_work:hanging_team") as executor:
        outcomes = [o for batch in executor.run(iter(batches)) for o in batch]
    elapsed = time.monotonic() - started
    by_id = {o.match_id: o for o in outcomes}
    assert by_id[1].failed and "a team stopped responding" in by_id[1].error
    assert by_id[2].ended == "full_time" and by_id[2].steps == 30
    assert elapsed < 30  # not the batch's wall-clock limit (over 60 s)
