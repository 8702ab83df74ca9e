"""A schema-driven fuzz of the REST API: schemathesis generates requests from the server's own
``/openapi.json`` (valid ones and ones that break the schema) and checks every answer — no server
error, a documented status code, a body that matches the documented schema, bad input refused.

Against a real server process on a free loopback port, with two registered drones (one that has
reported) so that drone routes reach the engine; bounded in examples per route and in time.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Iterator
from typing import Any

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.generation.case import Case
from schemathesis.schemas import BaseSchema
from schemathesis.specs.openapi.checks import positive_data_acceptance

from app.server import create_app
from app.settings import ServerSettings
from tests.api.live import LiveServer, free_port, live_server

EXAMPLES_PER_OPERATION = 40
#: Not asked: that every schema-valid body is accepted. Some rules of the API span fields, which
#: the schema cannot say ("give at least one setpoint", the network's flat form or per-direction
#: form but not both, the gains' loop names in a free-form patch): those bodies get a 422.
EXCLUDED_CHECK = positive_data_acceptance
#: Status codes of every answer, for the summary logged at the end.
ANSWERS: Counter[int] = Counter()


@pytest.fixture(scope="module")
def fuzzed_server() -> Iterator[LiveServer]:
    with live_server() as server:
        server.add_drone(free_port(), altitude_m=0.05)
        server.add_drone(free_port(), altitude_m=0.05)
        yield server
    logging.getLogger(__name__).warning("schema fuzz: %d requests, by status %s", sum(ANSWERS.values()),
                                        dict(sorted(ANSWERS.items())))


def served_schema() -> BaseSchema:
    """The schema the server serves at ``/openapi.json`` (the same app, built without starting it:
    the operations are known when the tests are collected); each call goes to the live server."""
    return schemathesis.openapi.from_dict(create_app(ServerSettings(console=False, view=False)).openapi())


schema = served_schema()
#: A body over the limit is refused before it is read (413): as much a rejection of bad input as a
#: 422, and what a long generated list of drone ids gets.
schema.config.checks.negative_data_rejection.expected_statuses.append("413")


@pytest.mark.slow
@schema.parametrize()
@settings(max_examples=EXAMPLES_PER_OPERATION, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
def test_every_answer_matches_the_schema(case: Case[Any], fuzzed_server: LiveServer) -> None:
    response = case.call_and_validate(base_url=fuzzed_server.url, excluded_checks=[EXCLUDED_CHECK],
                                    timeout=10.0)
    ANSWERS[response.status_code] += 1
    assert response.status_code < 500
