"""The application API the command line and the web both call: schedule, run, cancel and
progress, with the refusals a person can act on."""

from __future__ import annotations

import pytest
from sqlalchemy import select

from agents.registry import SHIPPED_DIR
from league import tournaments
from league.db import open_database
from league.models import Agent, Match, Tournament, User, utcnow
from league.users import create_user


@pytest.fixture
def db(database_url):
    database = open_database(database_url)
    yield database
    database.dispose()


def users(db) -> tuple[User, User, User]:
    with db.session() as session:
        made = [create_user(session, n, admin=n == "root")[0] for n in ("ada", "bob", "root")]
        for user in made:
            session.expunge(user)
    return made[0], made[1], made[2]


def test_schedule_plans_every_match_of_a_round_robin(db):
    scheduled = tournaments.schedule(
        db, ["random", "still", "scripted"], matches_per_pair=2, match_steps=40, created_by="ada"
    )
    assert scheduled.planned == 3 * 2  # pairings x matches per pair
    with db.session() as session:
        t = session.get(Tournament, scheduled.tournament_id)
        assert (t.status, t.planned, t.created_by) == ("pending", 6, "ada")
        rows = session.scalars(select(Match).where(Match.tournament_id == t.id)).all()
        assert len(rows) == 6 and {m.status for m in rows} == {"pending"}


def test_a_web_request_may_not_name_a_bundle_path(db):
    shipped = str(SHIPPED_DIR / "scripted-v1")
    with pytest.raises(tournaments.InvalidRequest, match="give an agent id or a registered"):
        tournaments.schedule(db, ["random", shipped], allow_paths=False)
    with db.session() as session:  # nothing was registered (the built-ins were) or stored
        assert session.scalars(select(Agent.name).where(Agent.sha256.is_not(None))).all() == []
        assert session.scalars(select(Tournament)).all() == []
    # the command line may, and the bundle is then an agent the web can name
    tournaments.schedule(db, ["random", shipped], matches_per_pair=2)
    again = tournaments.schedule(db, ["random", "scripted-v1"], allow_paths=False)
    assert again.planned == 10  # the default 10 per pairing


@pytest.mark.parametrize(
    ("refs", "settings", "message"),
    [
        ([], {}, "the participant list is empty"),
        (["random", "random"], {}, "appears twice"),
        (["random", 999], {"allow_paths": False}, "no agent with id 999"),
        (["random", "no/such/bundle"], {}, "unknown agent 'no/such/bundle'"),
        (["random", "nobody"], {"allow_paths": False}, "unknown agent 'nobody'"),
        (["random", "still"], {"format": "knockout"}, "unknown format"),
        (["random", "still"], {"seed": -1}, "seed must be between"),
    ],
)
def test_what_cannot_make_a_tournament_is_refused_saying_why(db, refs, settings, message):
    with pytest.raises(tournaments.InvalidRequest, match=message):
        tournaments.schedule(db, refs, **settings)
    with db.session() as session:
        assert session.scalars(select(Tournament)).all() == []


def test_a_retired_agent_cannot_enter(db):
    tournaments.schedule(db, ["random", "still"], matches_per_pair=2)
    with db.session() as session:
        still = session.scalars(select(Agent).where(Agent.name == "still")).one()
        still.retired_at = utcnow()
        still_id = still.id
    for ref, allow_paths in (("still", True), (still_id, False)):
        with pytest.raises(tournaments.InvalidRequest, match="retired agents cannot enter.*still"):
            tournaments.schedule(db, ["random", ref], allow_paths=allow_paths)


def test_a_cap_on_matches_refuses_a_bigger_tournament(db):
    with pytest.raises(tournaments.TooManyMatches) as refused:
        tournaments.schedule(db, ["random", "still", "scripted"], max_matches=10)
    assert (refused.value.planned, refused.value.limit) == (30, 10)
    assert tournaments.schedule(db, ["random", "still"], max_matches=10).planned == 10


def test_cancel_checks_who_asks_and_what_state_it_is_in(db):
    ada, bob, root = users(db)
    first = tournaments.schedule(db, ["random", "still"], created_by="ada").tournament_id
    second = tournaments.schedule(db, ["random", "still"], created_by="ada").tournament_id
    with pytest.raises(tournaments.NotAllowed, match="created by someone else"):
        tournaments.cancel(db, first, user=bob)
    assert tournaments.cancel(db, first, user=ada) == "cancelled"
    with pytest.raises(tournaments.Conflict, match="already cancelled"):
        tournaments.cancel(db, first, user=ada)
    assert tournaments.cancel(db, second, user=root) == "cancelled"  # an admin: any
    with pytest.raises(tournaments.NotFound, match="no tournament with id 99"):
        tournaments.cancel(db, 99, user=None)
    third = tournaments.schedule(db, ["random", "still"], created_by="bob").tournament_id
    assert tournaments.cancel(db, third, user=None) == "cancelled"  # the operator: any


def test_run_plays_the_pending_matches_and_progress_follows(db, tmp_path):
    tid = tournaments.schedule(db, ["random", "still"], matches_per_pair=4, match_steps=40)[0]
    with db.session() as session:
        before = tournaments.progress_of(session.get(Tournament, tid))
    assert (before.planned, before.finished, before.remaining, before.fraction) == (4, 0, 4, 0.0)
    assert before.eta_s is None  # not running
    seen = []
    ended = tournaments.run(
        db, tid, data_dir=tmp_path, workers=1, batch_size=2, on_progress=seen.append
    )
    assert (ended.status, ended.finished, ended.failed) == ("finished", 4, 0)
    assert [p.finished for p in seen][-1] == 4
    with db.session() as session:
        after = tournaments.progress_of(session.get(Tournament, tid))
    assert (after.remaining, after.fraction, after.eta_s) == (0, 1.0, None)


def test_an_unknown_executor_is_an_invalid_request(db, tmp_path):
    tid = tournaments.schedule(db, ["random", "still"], matches_per_pair=2)[0]
    with pytest.raises(tournaments.InvalidRequest, match="executor"):
        tournaments.run(db, tid, data_dir=tmp_path, executor="quantum")


def test_the_eta_is_the_matches_left_at_the_recent_rate_while_running():
    t = Tournament(id=1, status="running", planned=10, finished=4, failed=1, matches_per_s=0.5)
    progress = tournaments.progress_of(t)
    assert (progress.remaining, progress.eta_s) == (6, 12.0)  # failed ones count as done
    t.status = "pending"
    assert tournaments.progress_of(t).eta_s is None
    t.status, t.matches_per_s = "running", None
    assert tournaments.progress_of(t).eta_s is None
