"""The scripted team's recorded decisions: states from real matches and from `random_states`,
with the actions that `ScriptedTeam` and `ChaseTeam` took in them, kept in
`golden/scripted_golden.npz` so that a rewrite of the team can be held to the same decisions,
bit for bit (tests/agents/test_scripted_batch.py).

The file was written from the plain-float implementation (Python floats and `math`, one match
at a time) before the team was compiled with numba:

    .venv/bin/python -m tests.agents.scripted_golden      # rewrites the file
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from agents.base import RandomTeam, Team, TeamObservation, observe_team
from arena.config import ArenaConfig, Mode
from arena.match import Match
from arena.state import Side, WorldState, other_team
from arena.variation import PROFILES

PATH = Path(__file__).with_name("golden") / "scripted_golden.npz"
STEPS = 400
CFG = ArenaConfig(mode=Mode.MATCH, match_steps=STEPS, variation=PROFILES["standard"])
# (seed, scripted's side, opponent): both colours, against random, chase (whose kickoffs the
# wall must stop) and scripted itself (both of whose seats are recorded)
SCENES = [
    (0, "blue", "random"),
    (1, "yellow", "random"),
    (2, "blue", "chase"),
    (3, "yellow", "chase"),
    (4, "blue", "scripted"),
    (5, "blue", "scripted"),
]
RANDOM_SEED, RANDOM_ROWS, RANDOM_STEPS = 19, 12, 150


def opponent(kind: str) -> Team:
    from agents.scripted import ChaseTeam, ScriptedTeam

    return {"random": RandomTeam, "chase": ChaseTeam, "scripted": ScriptedTeam}[kind]()


def record(seed: int, side: Side, kind: str) -> list[list[TeamObservation]]:
    """Play a match with `ScriptedTeam.act` for `side` (and for the other side too when the
    opponent is scripted): each scripted seat's observations."""
    from agents.scripted import ScriptedTeam

    match = Match(CFG)
    result = match.reset(seed=seed)
    teams = {side: ScriptedTeam(), other_team(side): opponent(kind)}
    for i, team in enumerate(teams.values()):
        team.reset(seed + i)
    seats = {s: [] for s, team in teams.items() if isinstance(team, ScriptedTeam)}
    while not result.done:
        actions = {}
        for s, team in teams.items():
            observation = observe_team(result, s, privileged=team.privileged)
            actions[s] = team.act(observation)
            if s in seats:
                seats[s].append(observation)
        result = match.step(actions["blue"], actions["yellow"])
    return list(seats.values())


def random_states(rng: np.random.Generator, steps: int) -> list[TeamObservation]:
    """One row's observations: states drawn at random (each a step after the last), many of
    them set up for the branches that matches reach rarely: a ball at rest (on the centre
    spot with a striker behind it, or anywhere), in the own goal area with the keeper in its
    goal, rolling at the own goal off a side wall, against a side wall or a corner, a robot
    right on the ball, and runs of states that barely move (the stuck guards)."""
    out: list[TeamObservation] = []
    robots, ball = np.zeros((6, 6)), np.zeros(4)
    for step in range(steps):
        if out and rng.random() < 0.35:  # almost where it was: pushing without moving
            robots, ball = robots.copy(), ball.copy()
            robots[:, :2] += rng.normal(0.0, 5e-4, (6, 2))
        else:
            robots = np.column_stack(
                [
                    rng.uniform(-0.8, 0.8, 6),
                    rng.uniform(-0.7, 0.7, 6),
                    rng.uniform(-np.pi, np.pi, 6),
                    rng.normal(0.0, 0.5, (6, 2)),
                    rng.normal(0.0, 5.0, 6),
                ]
            )
            ball = np.array(
                [rng.uniform(-0.8, 0.8), rng.uniform(-0.7, 0.7), *rng.normal(0, 0.6, 2)]
            )
            scene = rng.integers(8)
            if scene == 0:  # the other team's kickoff placement
                ball = np.array([*rng.normal(0.0, 0.01, 2), 0.0, 0.0])
                robots[3, :2] = ball[:2] + [0.10, 0.0]
            elif scene == 1:  # at rest anywhere
                ball[2:] = 0.0
            elif scene == 2:  # the keeper's business: the ball in its area, it in its goal
                ball = np.array(
                    [rng.uniform(-0.76, -0.55), rng.uniform(-0.3, 0.3), *ball[2:] * 0.2]
                )
                robots[0, :2] = [rng.uniform(-0.8, -0.7), rng.uniform(-0.2, 0.2)]
            elif scene == 3:  # rolling at the own goal line, to bounce off a side wall first
                ball = np.array([rng.uniform(-0.3, 0.3), rng.choice([-0.6, 0.6]), -1.5, 0.0])
                ball[3] = -np.sign(ball[1]) * rng.uniform(1.0, 3.0) * 1.5
            elif scene == 4:  # against a side wall in the own third, or in a corner
                ball[:2] = [
                    rng.uniform(-0.74, -0.35),
                    rng.choice([-1, 1]) * rng.uniform(0.55, 0.64),
                ]
            elif scene == 5:  # a robot right on the ball
                robots[rng.integers(3), :2] = ball[:2]
        robots.setflags(write=False)
        ball.setflags(write=False)
        state = WorldState(step=step, sim_time_s=step * 0.025, ball=ball, robots=robots)
        out.append(TeamObservation(side="blue", step=step, obs=np.zeros((3, 40)), state=state))
    return out


def random_rows() -> list[list[TeamObservation]]:
    rng = np.random.default_rng(RANDOM_SEED)
    return [random_states(rng, RANDOM_STEPS) for _ in range(RANDOM_ROWS)]


def observations(robots: np.ndarray, ball: np.ndarray) -> list[TeamObservation]:
    """A recorded seat's observations back from its (T, 6, 6) robots and (T, 4) balls."""
    out = []
    for step, (r, b) in enumerate(zip(robots, ball, strict=True)):
        r, b = r.copy(), b.copy()
        r.setflags(write=False)
        b.setflags(write=False)
        state = WorldState(step=step, sim_time_s=step * 0.025, ball=b, robots=r)
        out.append(TeamObservation(side="blue", step=step, obs=np.zeros((3, 40)), state=state))
    return out


def played(team_type: type, seat: list[TeamObservation]) -> np.ndarray:
    """(T, 3, 2) float32: a fresh team's actions along one seat's observations."""
    team = team_type()
    return np.stack([team.act(o) for o in seat])


def main() -> None:
    from agents.scripted import ChaseTeam, ScriptedTeam

    seats = [seat for scene in SCENES for seat in record(*scene)]
    assert len(seats) == 8 and all(len(s) == STEPS for s in seats)
    robots = np.stack([[o.state.robots for o in seat] for seat in seats])
    ball = np.stack([[o.state.ball for o in seat] for seat in seats])
    rows = random_rows()
    PATH.parent.mkdir(exist_ok=True)
    np.savez_compressed(
        PATH,
        robots=robots,
        ball=ball,
        scripted=np.stack([played(ScriptedTeam, s) for s in seats]),
        chase=np.stack([played(ChaseTeam, s) for s in seats]),
        random_scripted=np.stack([played(ScriptedTeam, r) for r in rows]),
        random_chase=np.stack([played(ChaseTeam, r) for r in rows]),
    )
    print(f"wrote {PATH} ({PATH.stat().st_size} bytes)")  # noqa: T201


if __name__ == "__main__":
    main()
