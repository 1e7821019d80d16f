"""Ids at the edge of the INTEGER columns, on each backend: the largest is looked up (and not
found), one past it is refused as out of range, never a server error from the database."""

from __future__ import annotations

import pytest

LARGEST = 2**31 - 1  # INTEGER on PostgreSQL; SQLite's would take up to 2**63 - 1


@pytest.mark.parametrize("path", ["/api/agents/{}", "/api/tournaments/{}", "/api/matches/{}"])
def test_the_largest_id_is_a_404_and_the_next_a_422(web, path):
    assert web.client.get(path.format(LARGEST)).status_code == 404
    assert web.client.get(path.format(LARGEST + 1)).status_code == 422


def test_filters_and_writes_refuse_ids_past_the_columns(web):
    assert web.client.get(f"/api/matches?agent={LARGEST}").json()["total"] == 0
    assert web.client.get(f"/api/matches?agent={LARGEST + 1}").status_code == 422
    auth = web.auth(web.admin)
    body = {"agents": ["scripted", LARGEST + 1], "matches_per_pair": 1}
    assert web.client.post("/api/tournaments", json=body, headers=auth).status_code == 422
    body["agents"] = ["scripted", LARGEST]
    assert web.client.post("/api/tournaments", json=body, headers=auth).status_code == 422
    assert web.client.delete(f"/api/agents/{LARGEST + 1}", headers=auth).status_code == 422
