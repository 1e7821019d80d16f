"""A user's quotas (league.quotas): a request over one is refused with a message that names
the quota and its value, before anything is stored; admins and the operator are exempt."""

from __future__ import annotations

import datetime as dt
import uuid

import pytest
from sqlalchemy import func, select

from league import quotas
from league.db import open_database
from league.models import Tournament, Upload, utcnow
from league.settings import Settings
from league.tournaments import InvalidRequest, cancel, schedule
from league.users import create_user

SETTINGS = Settings(
    quota_pending_tournaments=2,
    quota_matches_per_request=40,
    quota_match_steps=3000,
    quota_uploads_per_day=3,
)


@pytest.fixture
def db(tmp_path):
    database = open_database(f"sqlite:///{tmp_path / 'league.db'}")
    yield database
    database.dispose()


@pytest.fixture
def users(db):
    with db.session() as session:
        return {name: create_user(session, name, admin=name == "root")[0]
                for name in ("root", "alice", "bob")}  # fmt: skip


def ask(db, user, *, refs=("scripted", "random"), **settings):
    settings.setdefault("matches_per_pair", 2)
    settings.setdefault("match_steps", 100)
    return schedule(
        db, list(refs), allow_paths=False, created_by=None if user is None else user.name,
        quota=quotas.schedule_check(user, SETTINGS), **settings,
    )  # fmt: skip


def tournaments_stored(db) -> int:
    with db.session() as session:
        return session.scalar(select(func.count()).select_from(Tournament))


def test_a_request_over_the_matches_quota_is_refused_naming_it(db, users):
    with pytest.raises(quotas.RequestOverQuota) as refused:
        ask(db, users["alice"], refs=("scripted", "random", "still"), matches_per_pair=14)
    assert str(refused.value) == (
        "quota exceeded: at most 40 matches per request (quota_matches_per_request); this one "
        "plans 42: fewer agents or matches per pair"
    )
    assert (refused.value.quota, refused.value.limit) == ("quota_matches_per_request", 40)
    assert isinstance(refused.value, InvalidRequest)  # the request itself must change
    assert tournaments_stored(db) == 0
    ask(db, users["alice"], refs=("scripted", "random", "still"), matches_per_pair=13)  # 39


def test_an_sprt_counts_its_most_matches(db, users):
    with pytest.raises(quotas.RequestOverQuota, match="this one plans 60"):
        ask(db, users["alice"], format="sprt", max_pairs=30)
    ask(db, users["alice"], format="sprt", max_pairs=20)


def test_matches_longer_than_the_steps_quota_are_refused(db, users):
    with pytest.raises(quotas.RequestOverQuota) as refused:
        ask(db, users["bob"], match_steps=3001)
    assert str(refused.value) == (
        "quota exceeded: matches of at most 3,000 steps (quota_match_steps); this one asks "
        "for 3,001"
    )
    with pytest.raises(quotas.RequestOverQuota, match="asks for 24,000"):  # official's length
        ask(db, users["bob"], mode="official", match_steps=None)
    assert tournaments_stored(db) == 0


def test_a_user_with_the_most_tournaments_pending_waits_for_one_to_end(db, users):
    first = ask(db, users["alice"]).tournament_id
    ask(db, users["alice"])
    with pytest.raises(quotas.UsageOverQuota) as refused:
        ask(db, users["alice"])
    assert str(refused.value) == (
        "quota exceeded: at most 2 tournaments pending or running per user "
        "(quota_pending_tournaments); you have 2: wait for one to end, or cancel one"
    )
    ask(db, users["bob"])  # another user's quota is their own
    cancel(db, first, user=users["alice"])
    ask(db, users["alice"])  # a cancelled tournament no longer counts
    assert tournaments_stored(db) == 4


def test_admins_and_the_operator_are_exempt(db, users):
    for who in (users["root"], None):
        for _ in range(3):
            ask(db, who, refs=("scripted", "random", "still"), matches_per_pair=20,
                match_steps=4000)  # fmt: skip
    assert tournaments_stored(db) == 6
    assert quotas.schedule_check(users["root"], SETTINGS) is None


def uploaded(db, user, *ages_h: float) -> None:
    """Uploads of `user`'s that the league registered, `ages_h` hours ago."""
    with db.session() as session:
        for age in ages_h:
            session.add(Upload(user_id=user.id, sha256=uuid.uuid4().hex * 2,
                               created_at=utcnow() - dt.timedelta(hours=age)))  # fmt: skip


def check_upload(db, user) -> None:
    with db.session() as session:
        quotas.check_upload_quota(session, user, SETTINGS)


def test_a_user_who_uploaded_the_days_quota_is_refused_until_the_oldest_is_a_day_old(db, users):
    alice = users["alice"]
    uploaded(db, alice, 30.0, 2.0)  # one of them a day and more ago: it does not count
    check_upload(db, alice)
    uploaded(db, alice, 1.0, 0.5)
    with pytest.raises(quotas.UsageOverQuota) as refused:
        check_upload(db, alice)
    free = (utcnow() - dt.timedelta(hours=2) + quotas.UPLOAD_WINDOW).strftime("%Y-%m-%d %H:%M")
    assert str(refused.value) == (
        "quota exceeded: at most 3 uploads per day (quota_uploads_per_day); you uploaded 3 in "
        f"the last 24 hours: the next one is possible at {free} UTC"
    )
    assert (refused.value.quota, refused.value.limit) == ("quota_uploads_per_day", 3)
    check_upload(db, users["bob"])  # bob's uploads are bob's


def test_admins_and_the_operator_have_no_upload_quota(db, users):
    uploaded(db, users["root"], 1.0, 1.0, 1.0, 1.0)
    check_upload(db, users["root"])
    check_upload(db, None)


def test_the_default_quotas_are_the_settings(monkeypatch):
    monkeypatch.setenv("VSSS_QUOTA_MATCHES_PER_REQUEST", "123")
    settings = Settings()
    assert settings.quota_matches_per_request == 123
    defaults = Settings.model_fields
    assert {
        k: defaults[k].default
        for k in (
            "quota_pending_tournaments",
            "quota_matches_per_request",
            "quota_match_steps",
            "quota_uploads_per_day",
        )
    } == {  # fmt: skip
        "quota_pending_tournaments": 5,
        "quota_matches_per_request": 2_000,
        "quota_match_steps": 24_000,  # an official match: two halves of 12,000
        "quota_uploads_per_day": 20,
    }
