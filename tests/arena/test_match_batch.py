"""`MatchBatch` against `Match`, step for step and bit for bit: states, observations, events,
scores, flags and the possession clock, in every mode and variation profile, with invalid
actions and reported faults, some matches paused while the others play."""

from __future__ import annotations

import collections
import dataclasses

import numpy as np
import pytest

from arena.batch import MatchBatch
from arena.config import ArenaConfig
from arena.events import AgentError, Timeout
from arena.match import Match, StepResult
from arena.variation import PROFILES

N = 4
SHORT = {"match_steps": 240, "free_ball_time_s": 1.0}  # episode ends and free balls soon
CASES = [  # seeds under which the runs hold what `covered` asserts
    ("rsoccer", "deterministic", 9),
    ("match", "deterministic", 0),
    ("match", "standard", 5),
    ("official", "deterministic", 0),  # half time swaps the sides
    ("official", "noisy", 0),  # wheel and vision noise, drawn per match
]


def actions(seed: int, steps: int) -> np.ndarray:
    """(steps, N, 2, 3, 2) float32, each held for 8 steps, a NaN now and then."""
    rng = np.random.default_rng(seed)
    held = np.repeat(rng.uniform(-1, 1, (steps // 8 + 1, N, 2, 3, 2)), 8, axis=0)[:steps]
    held[rng.random(held.shape[:2]) < 0.01, 0, 1, 0] = np.nan
    return held.astype(np.float32)


def same(got: StepResult, want: StepResult) -> bool:
    return (
        np.array_equal(got.state.ball, want.state.ball)
        and np.array_equal(got.state.robots, want.state.robots)
        and (got.state.step, got.state.score, got.state.half, got.state.swapped)
        == (want.state.step, want.state.score, want.state.half, want.state.swapped)
        and np.array_equal(got.obs_blue, want.obs_blue)
        and np.array_equal(got.obs_yellow, want.obs_yellow)
        and np.array_equal(got.wheel_mps, want.wheel_mps)
        and got.events == want.events
        and (got.goal, got.terminated, got.truncated)
        == (want.goal, want.terminated, want.truncated)
    )


@pytest.mark.parametrize(("mode", "variation", "seed"), CASES)
def test_steps_as_match_bit_for_bit(mode: str, variation: str, seed: int) -> None:
    cfg = ArenaConfig(mode=mode, variation=PROFILES[variation], **SHORT)
    singles = [Match(cfg) for _ in range(N)]
    batch = MatchBatch(cfg, N)
    seeds = [seed * 10 + i for i in range(N)]
    want = [m.reset(s) for m, s in zip(singles, seeds, strict=True)]
    batch.reset(list(range(N)), seeds)
    assert all(same(batch.result(i), want[i]) for i in range(N))
    covered = collections.Counter()
    rng = np.random.default_rng(seed)
    for k, act in enumerate(actions(seed, 600)):
        done = np.array([w.done for w in want])
        if done.any():  # restart ended matches with fresh seeds, in both
            again = np.flatnonzero(done).tolist()
            fresh = [1000 + k + i for i in again]
            for i, s in zip(again, fresh, strict=True):
                want[i] = singles[i].reset(s)
            batch.reset(again, fresh)
            covered["resets"] += len(again)
        if k % 50 == 7:  # a reported fault leads the next step's events
            i = k % N
            singles[i].report_fault(Timeout, "yellow", "too slow")
            batch.report_fault(i, Timeout, "yellow", "too slow")
            singles[i].report_fault(AgentError, "blue", "raised", robot=1)
            batch.report_fault(i, AgentError, "blue", "raised", robot=1)
            assert batch.pending_events(i) == singles[i].pending_events()
        live = rng.random(N) < 0.9  # some matches sit a step out: no events, no goal
        for i in range(N):
            if live[i]:
                want[i] = singles[i].step(act[i, 0], act[i, 1])
            else:
                want[i] = dataclasses.replace(want[i], events=(), goal=None)
        batch.step(act[:, 0], act[:, 1], live)
        for i in range(N):
            assert same(batch.result(i), want[i]), f"match {i} differs at step {k}"
        covered.update(type(e).__name__ for w in want for e in w.events)
    for i in range(N):
        assert batch.possession_steps(i) == singles[i].possession_steps
    # the seeds were picked so that the runs hold what each mode must show
    assert covered["resets"] >= 1 and covered["InvalidAction"] >= 1 and covered["Timeout"] >= 1
    assert covered["Touch"] >= 10 and covered["Possession"] >= 5 and covered["Goal"] >= 1
    if mode != "rsoccer":
        assert covered["Kickoff"] >= 2 and covered["FreeBall"] >= 1
    if mode == "official":
        assert covered["HalfTime"] >= 1


def test_a_match_not_stepped_keeps_its_rows() -> None:
    batch = MatchBatch(ArenaConfig(mode="match"), 3)
    batch.reset([0, 1, 2], [1, 2, 3])
    go = np.ones((3, 3, 2), np.float32)
    first = batch.step(go, go)
    second = batch.step(go, go, live=np.array([True, False, True]))
    assert np.array_equal(second.ball[1], first.ball[1])
    assert np.array_equal(second.robots[1], first.robots[1])
    assert np.array_equal(second.obs[1], first.obs[1])
    assert second.events[1] == () and batch.state(1).step == 1 and batch.state(0).step == 2
    assert not np.array_equal(second.robots[0], first.robots[0])
    assert not second.ball.flags.writeable and not second.robots.flags.writeable


def test_bad_calls_are_refused() -> None:
    batch = MatchBatch(ArenaConfig(mode="rsoccer", match_steps=2), 2)
    go = np.zeros((2, 3, 2))
    with pytest.raises(RuntimeError, match="reset"):
        batch.step(go, go)
    batch.reset([0, 1], [0, 1])
    with pytest.raises(ValueError, match=r"shape \(2, 3, 2\)"):
        batch.step(np.zeros((2, 2)), go)
    with pytest.raises(ValueError, match="real numbers"):
        batch.step(np.full((2, 3, 2), "a"), go)
    with pytest.raises(ValueError, match="live"):
        batch.step(go, go, live=np.ones(3, bool))
    with pytest.raises(ValueError, match="seeds"):
        batch.reset([0], [1, 2])
    batch.step(go, go)
    batch.step(go, go)
    with pytest.raises(RuntimeError, match="is over"):
        batch.step(go, go)
    batch.step(go, go, live=np.zeros(2, bool))  # nothing live: nothing to refuse
    for n in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="positive integer"):
            MatchBatch(ArenaConfig(), n)


@pytest.mark.parametrize("mode", ["rsoccer", "official"])
def test_the_per_match_path_steps_the_same(mode: str) -> None:
    """Small batches step each Match itself: the same results, arrays and bookkeeping."""
    cfg = ArenaConfig(mode=mode, **SHORT)
    fast, each = MatchBatch(cfg, N, per_match=False), MatchBatch(cfg, N, per_match=True)
    assert MatchBatch(cfg, 2).per_match and not MatchBatch(cfg, 8).per_match
    for batch in (fast, each):
        batch.reset(list(range(N)), list(range(N)))
    live = np.array([True, True, False, True])
    for k, act in enumerate(actions(1, 400)):
        outs = [b.step(act[:, 0], act[:, 1], live if k % 7 == 3 else None) for b in (fast, each)]
        for field in ("ball", "robots", "obs", "wheel_mps", "goal", "terminated", "truncated"):
            assert np.array_equal(getattr(outs[0], field), getattr(outs[1], field)), field
        assert outs[0].events == outs[1].events
        assert np.array_equal(fast.score, each.score) and np.array_equal(fast.swapped, each.swapped)
        for i in range(N):
            assert same(fast.result(i), each.result(i))
        done = np.flatnonzero(outs[0].terminated | outs[0].truncated).tolist()
        for batch in (fast, each):
            batch.reset(done, [k + i for i in done])
    for i in range(N):
        assert fast.possession_steps(i) == each.possession_steps(i)
