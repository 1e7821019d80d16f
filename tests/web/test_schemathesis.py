"""Property-based tests of the whole API from its own OpenAPI schema (schemathesis).

Every operation gets generated requests, valid and invalid, with an admin's token so that
writes really run; every response must be no server error and must match what /openapi.json
documents (status code, content type, body schema), and a 405 must list every method of
its path. One check is left out: `positive_data_acceptance`, since a request can fit the
schema and still be refused for what it means (an agent name nobody registered, a .zip that
is no bundle); those 422s are right.

The schema is loaded from an app built at import (schemathesis parametrizes at collection;
its fixture-based loader does not run under pytest 9), and each test points that app's
database at the `web` fixture's league.
"""

from __future__ import annotations

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import positive_data_acceptance

from web.app import create_app
from web.deps import get_database

app = create_app()
schema = schemathesis.openapi.from_asgi("/openapi.json", app)


@pytest.fixture
def league(web, played, bundle_zip):
    """`app` on web's league: a played tournament and an agent alice uploaded."""
    with bundle_zip().open("rb") as f:
        uploaded = web.client.post(
            "/api/agents", files={"bundle": ("b.zip", f)}, headers=web.auth(web.alice)
        )
    assert uploaded.status_code == 201
    app.dependency_overrides[get_database] = lambda: web.db
    yield web
    app.dependency_overrides.clear()


@pytest.mark.slow
@schema.parametrize()
@settings(
    max_examples=25,
    deadline=None,
    # one league per operation, changed by its examples as a real server's would be
    suppress_health_check=[
        HealthCheck.function_scoped_fixture,
        HealthCheck.too_slow,
        HealthCheck.filter_too_much,
    ],
)
def test_the_api_keeps_its_documented_contract(case, league):
    case.call_and_validate(
        headers=league.auth(league.admin),
        excluded_checks=[positive_data_acceptance],
    )
