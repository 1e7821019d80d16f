"""The Team contract, for every built-in team and every shipped bundle."""

from __future__ import annotations

import numpy as np
import pytest

from agents.base import Team, observe_team
from agents.registry import BUILTINS, make_team, shipped_bundles
from arena.config import ArenaConfig, Mode
from arena.match import Match

SPECS = sorted(BUILTINS) + [str(path) for path in shipped_bundles()]


@pytest.mark.parametrize("spec", SPECS)
def test_team_contract(spec: str) -> None:
    team = make_team(spec)
    assert isinstance(team, Team)
    assert isinstance(team.name, str) and team.name
    match = Match(ArenaConfig(mode=Mode.MATCH, match_steps=40))
    for side in ("blue", "yellow"):
        result = match.reset(seed=3)
        team.reset(3)
        while not result.done:
            observation = observe_team(result, side, privileged=team.privileged)
            actions = np.asarray(team.act(observation))
            assert actions.shape == (3, 2) and actions.dtype == np.float32, spec
            assert np.isfinite(actions).all() and np.abs(actions).max() <= 1.0
            other = np.zeros((3, 2))
            result = match.step(*((actions, other) if side == "blue" else (other, actions)))


@pytest.mark.parametrize("spec", SPECS)
def test_lockstep_batch_matches_single_play(spec: str) -> None:
    # two matches stepped in lockstep through act_batch give what two separate runs give
    seeds = [11, 12]
    single = []
    for seed in seeds:
        team, match = make_team(spec), Match(ArenaConfig(match_steps=30))
        result, actions = match.reset(seed=seed), []
        team.reset(seed)
        while not result.done:
            a = team.act(observe_team(result, "blue", privileged=team.privileged))
            actions.append(np.asarray(a))
            result = match.step(a, np.zeros((3, 2)))
        single.append(np.array(actions))
    team = make_team(spec)
    team.reset_batch(seeds)
    matches = [Match(ArenaConfig(match_steps=30)) for _ in seeds]
    results = [m.reset(seed=s) for m, s in zip(matches, seeds, strict=True)]
    batched = []
    while not results[0].done:
        obs = [observe_team(r, "blue", privileged=team.privileged) for r in results]
        a = team.act_batch(obs)
        assert a.shape == (2, 3, 2) and a.dtype == np.float32
        batched.append(a)
        results = [m.step(a[i], np.zeros((3, 2))) for i, m in enumerate(matches)]
    batched = np.array(batched)
    for i in range(len(seeds)):
        np.testing.assert_allclose(batched[:, i], single[i], rtol=0, atol=1e-6)


def test_act_batch_needs_reset_batch() -> None:
    team = make_team("still")
    with pytest.raises(RuntimeError, match="call reset_batch"):
        team.act_batch([None, None])  # type: ignore[list-item]
