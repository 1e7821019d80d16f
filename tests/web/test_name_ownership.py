"""Agent names over HTTP, as the attacks of issue 17 tried them: a user's bundle named after a
built-in, a second user's upload under the first user's name, and an admin's transfer."""

from __future__ import annotations

import pytest

from league.models import Agent
from league.registration import find_agent


def upload(web, path, token):
    with path.open("rb") as f:
        files = {"bundle": (path.name, f, "application/zip")}
        return web.client.post("/api/agents", files=files, headers=web.auth(token))


def schedule(web, token, agents):
    body = {"agents": agents, "matches_per_pair": 1, "steps": 50}
    response = web.client.post("/api/tournaments", json=body, headers=web.auth(token))
    assert response.status_code == 201, response.text
    return response.json()


def transfer(web, name, to, token):
    return web.client.post(
        f"/api/agents/names/{name}/transfer", json={"to": to}, headers=web.auth(token)
    )


def stored_bundles(web) -> list[str]:
    folder = web.data_dir / "bundles"
    return sorted(p.name for p in folder.iterdir()) if folder.is_dir() else []


@pytest.mark.parametrize("version", ["builtin", "9.9.9"])
def test_no_one_uploads_a_bundle_named_after_a_builtin(web, bundle_zip, version):
    zipped = bundle_zip(version, name="scripted")
    for token in (web.alice, web.admin):
        response = upload(web, zipped, token)
        assert response.status_code == 403, response.text
        assert "built-in teams" in response.json()["detail"]
    assert stored_bundles(web) == []  # nothing kept of the refused uploads
    tournament = schedule(web, web.bob, ["scripted", "random"])
    (scripted, _) = tournament["entries"]
    assert scripted["label"] == "scripted"
    with web.db.session() as session:
        assert session.get(Agent, scripted["id"]).sha256 is None  # the built-in, not a bundle


def test_the_builtins_are_listed_from_the_start_and_no_user_retires_one(web):
    agents = {a["label"]: a for a in web.client.get("/api/agents").json()}
    assert {"scripted", "random", "still", "chase"} <= set(agents)
    refused = web.client.delete(f"/api/agents/{agents['scripted']['id']}",
                                headers=web.auth(web.alice))  # fmt: skip
    assert refused.status_code == 403
    assert schedule(web, web.bob, ["scripted", "random"])["status"] == "pending"


def test_a_second_user_cannot_upload_under_the_first_user_s_name(web, bundle_zip):
    first = upload(web, bundle_zip("1.0.0", name="team-a"), web.alice)
    assert first.status_code == 201
    kept = stored_bundles(web)
    bobs = bundle_zip("9.9.9", name="team-a")
    taken = upload(web, bobs, web.bob)
    assert taken.status_code == 403
    assert taken.json()["detail"] == (
        "the name 'team-a' belongs to user 'alice': give the bundle another name (an admin can "
        "transfer a name)"
    )
    assert stored_bundles(web) == kept
    tournament = schedule(web, web.alice, ["team-a", "random"])
    assert tournament["entries"][0] == {"id": first.json()["id"], "label": "team-a@1.0.0"}
    # retired, her agent's name is still hers
    deleted = web.client.delete(f"/api/agents/{first.json()['id']}", headers=web.auth(web.alice))
    assert deleted.json()["status"] == "retired"
    assert upload(web, bobs, web.bob).status_code == 403


def test_an_admin_transfers_a_name_and_the_new_owner_uploads_under_it(web, bundle_zip):
    assert upload(web, bundle_zip("1.0.0", name="team-a"), web.alice).status_code == 201
    refused = transfer(web, "team-a", "bob", web.alice)
    assert refused.status_code == 403 and "only an admin" in refused.json()["detail"]
    assert transfer(web, "team-a", "bob", "").status_code == 401
    moved = transfer(web, "team-a", "bob", web.admin)
    assert moved.status_code == 200, moved.text
    body = moved.json()
    assert (body["name"], body["owner"], body["builtin"]) == ("team-a", "bob", False)
    assert body["transferred_at"]
    bobs = upload(web, bundle_zip("2.0.0", name="team-a"), web.bob)
    assert bobs.status_code == 201 and bobs.json()["owner"] == "bob"
    alices = upload(web, bundle_zip("3.0.0", name="team-a"), web.alice)
    assert alices.status_code == 403 and "belongs to user 'bob'" in alices.json()["detail"]
    with web.db.session() as session:
        assert find_agent(session, "team-a").id == bobs.json()["id"]


@pytest.mark.parametrize(
    ("name", "to", "status", "message"),
    [
        ("scripted", "bob", 403, "reserved for the built-in teams"),
        ("team-a", "nobody", 404, "no user named 'nobody'"),
        ("team-a", "bo\u0000b", 422, "to"),  # never sent to the database (PostgreSQL: no NUL)
        ("Team-A", "bob", 422, "name"),
        ("team-a", None, 200, ""),  # back to the operator
    ],
)
def test_a_transfer_that_cannot_be_done_says_why(web, name, to, status, message):
    response = transfer(web, name, to, web.admin)
    assert response.status_code == status, response.text
    assert message in response.text
    if status == 200:
        assert response.json()["owner"] is None
