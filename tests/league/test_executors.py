import os
from collections.abc import Iterator
from pathlib import Path

import executor_work  # imported by its bare name, as the workers do: see its docstring
import pytest

from arena.config import ArenaConfig
from league.executors import LocalExecutor, batch_time_limit, make_executor
from league.executors.ray import RayExecutor
from league.jobs import AgentSpec, MatchJob, MatchOutcome

ARENA = ArenaConfig(match_steps=10).to_dict()
HERE = Path(__file__).parent


def job(match_id: int, seed: int | None = None) -> MatchJob:
    return MatchJob(
        match_id=match_id,
        blue=AgentSpec(1, "a", "random"),
        yellow=AgentSpec(2, "b", "still"),
        seed=match_id if seed is None else seed,
        arena=ARENA,
    )


def work(name: str) -> str:
    return f"executor_work:{name}"


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def flat(results: list[list[MatchOutcome]]) -> dict[int, MatchOutcome]:
    outcomes = [o for batch in results for o in batch]
    by_id = {o.match_id: o for o in outcomes}
    assert len(by_id) == len(outcomes), "an outcome arrived twice"
    return by_id


def test_every_outcome_arrives_once_from_both_workers() -> None:
    batches = [[job(3 * b + k) for k in range(b % 3 + 1)] for b in range(20)]
    with LocalExecutor(2, work=work("echo")) as ex:
        results = list(ex.run(batches))
        pids = set(ex.pids)
    assert len(results) == 20
    got = flat(results)
    assert sorted(got) == sorted(j.match_id for b in batches for j in b)
    assert all(o.ended == "full_time" and o.score == (o.match_id, 0) for o in got.values())
    assert {o.steps for o in got.values()} <= pids and len(pids) == 2
    for batch in results:  # each batch's outcomes come back in job order
        assert [o.match_id for o in batch] == sorted(o.match_id for o in batch)


def test_batches_are_pulled_only_when_a_worker_is_free() -> None:
    consumed = 0
    in_flight_at_pull = []

    def source() -> Iterator[list[MatchJob]]:
        for i in range(8):
            in_flight_at_pull.append(i - consumed)
            yield [job(i, seed=5)]  # 50 ms each, so both workers are busy at once

    with LocalExecutor(2, work=work("slow")) as ex:
        for _ in ex.run(source()):
            consumed += 1
    assert consumed == 8
    assert max(in_flight_at_pull) == 1  # never a batch waiting for a busy worker


def test_a_hung_batch_is_failed_at_its_time_limit_and_the_rest_complete() -> None:
    batches = [[job(i)] for i in range(3)] + [[job(3, seed=executor_work.HANG), job(4)]]
    batches += [[job(i)] for i in range(5, 9)]
    with LocalExecutor(2, work=work("by_seed"), time_limit=lambda jobs: 1.0) as ex:
        got = flat(list(ex.run(batches)))
        assert len(ex.pids) == 2 and all(alive(pid) for pid in ex.pids)
    assert sorted(got) == list(range(9))
    for match_id in (3, 4):
        assert got[match_id].failed
        assert got[match_id].error == (
            "wall-clock limit of 1.0 s exceeded by the batch of 2 matches; "
            "its worker process was terminated"
        )
        assert got[match_id].wall_s >= 1.0
    assert sum(o.failed for o in got.values()) == 2


def test_a_crashed_worker_is_replaced() -> None:
    batches = [[job(0)], [job(1, seed=executor_work.CRASH)], [job(2)], [job(3)]]
    with LocalExecutor(1, work=work("by_seed")) as ex:
        got = flat(list(ex.run(batches)))
        (replacement,) = ex.pids
    assert got[1].failed and got[1].error == (
        "worker process died while playing the batch (exit code 3)"
    )
    assert not alive(got[0].steps)
    assert got[2].steps == got[3].steps == replacement
    assert not got[2].failed and not got[3].failed


def test_a_raising_work_function_fails_its_batch_and_keeps_the_worker() -> None:
    batches = [[job(0)], [job(1, seed=executor_work.RAISE), job(2)], [job(3)]]
    with LocalExecutor(1, work=work("by_seed")) as ex:
        got = flat(list(ex.run(batches)))
    assert got[1].failed and got[2].failed
    assert got[1].error.startswith("work function raised ValueError: cannot play 2 jobs xxx")
    assert len(got[1].error) == len("work function raised ") + 300
    assert got[0].steps == got[3].steps  # the same worker process played before and after


def test_a_wrong_number_of_outcomes_fails_the_batch() -> None:
    with LocalExecutor(1, work=work("by_seed")) as ex:
        got = flat(list(ex.run([[job(0, seed=executor_work.WRONG_COUNT), job(1)], [job(2)]])))
    assert got[0].error == got[1].error == "work function returned 1 outcomes for 2 jobs"
    assert not got[2].failed


def test_workers_run_with_one_thread_and_the_parent_keeps_its_setting() -> None:
    before = os.environ.get("OMP_NUM_THREADS")
    with LocalExecutor(1, work=work("thread_env")) as ex:
        (outcome,) = next(ex.run([[job(0)]]))
    assert outcome.error == "1"
    assert os.environ.get("OMP_NUM_THREADS") == before


def test_close_leaves_no_worker_processes() -> None:
    ex = LocalExecutor(2, work=work("by_seed"))
    stream = ex.run([[job(0, seed=executor_work.HANG)], [job(1)], [job(2)]])
    next(stream)  # one worker is now stuck for good in the hung batch
    pids = ex.pids
    assert len(pids) == 2 and all(alive(pid) for pid in pids)
    ex.close()
    ex.close()  # idempotent
    assert ex.pids == [] and not any(alive(pid) for pid in pids)

    # a consumer that raises, inside `with`, and an abandoned stream both end the workers too
    with pytest.raises(KeyError), LocalExecutor(2, work=work("echo")) as ex:
        for _ in ex.run([[job(i)] for i in range(4)]):
            pids = ex.pids
            raise KeyError
    assert not any(alive(pid) for pid in pids)
    ex = LocalExecutor(2, work=work("slow"))
    stream = ex.run([[job(i, seed=20)] for i in range(4)])
    next(stream)
    pids = ex.pids
    stream.close()
    assert ex.pids == [] and not any(alive(pid) for pid in pids)


def test_a_work_function_that_cannot_load_stops_the_run() -> None:
    with (
        LocalExecutor(1, work=work("no_such_function")) as ex,
        pytest.raises(RuntimeError, match="cannot load work function 'executor_work:no_such_"),
    ):
        list(ex.run([[job(0)]]))


def test_default_time_limit_allows_twice_both_teams_budgets() -> None:
    assert batch_time_limit([]) == 60.0
    assert batch_time_limit([job(0), job(1)]) == pytest.approx(60.0 + 2 * 10 * 2 * 0.025 * 2)
    default = MatchJob(0, job(0).blue, job(0).yellow, seed=0, arena={}, step_budget_s=0.01)
    assert batch_time_limit([default]) == pytest.approx(60.0 + 2000 * 2 * 0.01 * 2)


def test_make_executor_builds_by_name_and_rejects_bad_arguments() -> None:
    ex = make_executor("local", workers=3, work=work("echo"))
    assert isinstance(ex, LocalExecutor) and ex.workers == 3
    ex.close()
    with pytest.raises(ValueError, match="unknown executor kind 'dask'"):
        make_executor("dask")
    with pytest.raises(ValueError, match="workers must be at least 1, got 0"):
        make_executor("local", workers=0)
    with pytest.raises(ValueError, match="address applies to the 'ray' executor only"):
        make_executor("local", address="auto")
    with pytest.raises(ValueError, match="work must read 'module:function'"):
        LocalExecutor(1, work="executor_work.echo")
    with pytest.raises(ValueError, match="work module 'no_such_module' cannot be found"):
        LocalExecutor(1, work="no_such_module:play")


@pytest.mark.slow
def test_ray_plays_every_batch_once_and_reports_failed_tasks() -> None:
    ray = pytest.importorskip("ray")
    runtime_env = {"env_vars": {"PYTHONPATH": str(HERE)}}  # Ray workers do not get sys.path
    with RayExecutor(work=work("by_seed"), num_cpus=2, runtime_env=runtime_env) as ex:
        assert ex.workers == 4
        got = flat(list(ex.run([[job(2 * b), job(2 * b + 1)] for b in range(6)])))
        assert sorted(got) == list(range(12))
        assert all(o.ended == "full_time" and o.score == (o.match_id, 0) for o in got.values())

        raised = flat(list(ex.run([[job(0, seed=executor_work.RAISE)], [job(1)]])))
        assert raised[0].error.startswith("work function raised ValueError: cannot play 1")
        assert not raised[1].failed

        # a second executor joins the running instance: no retries, a short time limit
        with RayExecutor(work=work("by_seed"), max_retries=0, time_limit=lambda j: 2.0) as inner:
            lost = flat(
                list(
                    inner.run(
                        [[job(0, seed=executor_work.CRASH)], [job(1, seed=executor_work.HANG)]]
                    )
                )
            )
        assert ray.is_initialized()  # it did not start Ray, so it leaves it running
        assert lost[0].error.startswith("Ray task failed: WorkerCrashedError")
        assert lost[1].error.startswith("wall-clock limit of 4.0 s exceeded")
    assert not ray.is_initialized()  # the local instance it started is shut down
