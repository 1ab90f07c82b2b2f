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

_KEY = "fuzz-key-0123456789abcdef"
# Small limits, so generated plans are quick and the fuzzer meets every limit; the
# shipped model, so the neural heuristic plans too.
_APP = create_app(Settings(warmup=False, max_time_limit_ms=200, default_time_limit_ms=100, max_iterations=5,
                           max_ants=4, max_cargo=12, max_nodes=40, max_edges=80, max_agvs=4, max_body_bytes=200_000,
                           api_keys=f"fuzz:{_KEY}"))
schema = schemathesis.openapi.from_asgi("/openapi.json", _APP)


class _ApiKey:
    """Requests carry the service's API key; schemathesis's auth checks strip or spoil it."""

    def get(self, case, context):
        return _KEY

    def set(self, case, data, context):
        case.headers = {**(case.headers or {}), "Authorization": f"Bearer {data}"}


schema.auth()(_ApiKey)
# The stateful phase's own view of the app: the same contract, half its job bodies valid.
sequences = schemathesis.openapi.from_asgi("/openapi.json", _APP)
sequences.auth()(_ApiKey)


@sequences.hook
def flatmap_body(context, body):
    """Half of the job bodies a valid small request: random ones almost never are, and the
    links from a job (its GET, cancel, events, view) are only followed from a 202."""
    from hypothesis import strategies as st

    from tests.conftest import tiny_request

    if context.operation.method.upper() == "POST" and context.operation.path == "/v1/plan-jobs":
        valid = tiny_request(time_limit_ms=50)
        valid["solver"]["iterations"] = 3
        return st.sampled_from([body, valid])
    return st.just(body)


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


def test_job_sequences_find_no_server_error():
    """The stateful phase: sequences that follow the links from POST /v1/plan-jobs to its
    GET, cancel, events and view (openapi.json's links) answer no 5xx."""
    from hypothesis import settings as hsettings
    from schemathesis.checks import not_a_server_error, response_schema_conformance, status_code_conformance

    class Sequences(sequences.as_state_machine()):
        def validate_response(self, response, case, additional_checks=None, **kwargs):
            # Bodies are swapped for valid ones by the hook above, so the checks of what
            # should be refused do not apply: no 5xx, and every answer as the contract says.
            case.validate_response(response, checks=[not_a_server_error, status_code_conformance,
                                                     response_schema_conformance], transport_kwargs=kwargs)

    Sequences.run(settings=hsettings(max_examples=25, stateful_step_count=6, deadline=None,
                                     suppress_health_check=list(HealthCheck)))
    assert _APP.state.service.jobs.store.count() > 0, "no sequence made a job: the links were never followed"
