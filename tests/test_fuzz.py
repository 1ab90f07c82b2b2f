"""The contract against the app, fuzzed: schemathesis generates requests from
openapi.json; no answer is a 5xx and every answer conforms to the contract.

A schema-valid request may still be refused with a 422 that names its field (an edge to
a node that does not exist, a matrix of the wrong shape): the schema cannot say
everything, so schemathesis's "schema-valid data is accepted" check is left out."""

from __future__ import annotations

import pytest

schemathesis = pytest.importorskip("schemathesis")

from hypothesis import HealthCheck, settings  # noqa: E402

from service.api.app import create_app  # noqa: E402
from service.config import Settings  # noqa: E402

# Small limits, so generated plans are quick and the fuzzer meets every limit; the
# shipped model, so the neural heuristic plans too.
_APP = create_app(Settings(warmup=False, max_time_limit_ms=200, default_time_limit_ms=100, max_iterations=5,
                           max_ants=4, max_cargo=12, max_nodes=40, max_edges=80, max_agvs=4, max_body_bytes=200_000))
schema = schemathesis.openapi.from_asgi("/openapi.json", _APP)


@pytest.fixture(scope="module", autouse=True)
def _started():
    _APP.state.service.start()
    yield
    _APP.state.service.stop()


@pytest.mark.slow
@schema.parametrize()
@settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck))
def test_contract_holds_under_fuzzing(case):
    from schemathesis.checks import positive_data_acceptance

    case.call_and_validate(excluded_checks=[positive_data_acceptance])
