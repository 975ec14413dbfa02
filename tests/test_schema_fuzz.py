"""Property-based fuzzing of the whole API from its own OpenAPI schema, against the real
daemon with API keys: no 5xx, and every response (status, content type, body, headers)
is documented. Schemathesis also replays requests without and with a wrong key."""

import httpx
import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import positive_data_acceptance

from appliance.api.preview_routes import START_S
from appliance.service.keys import KeyFile
from tests.conftest import small_rig_config
from tests.service_process import running_daemon

OPERATOR_KEY: dict[str, str] = {}


@pytest.fixture(scope="module")
def api_schema(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fuzz")
    config_path = small_rig_config(folder)
    key, _ = KeyFile(folder / "api-keys.json").add("fuzzer", "operator")
    OPERATOR_KEY["X-API-Key"] = key
    with running_daemon(config_path) as daemon:
        # One stored capture, so that some generated ids... are at least well-formed neighbours.
        httpx.post(daemon.base + "/v1/captures", headers=OPERATOR_KEY, timeout=10)
        yield schemathesis.openapi.from_url(f"{daemon.base}/openapi.json", headers=OPERATOR_KEY)


# The MJPEG preview never ends and is no event stream, so a fuzzer would read it for ever;
# tests/test_preview.py covers it (a client that stalls or leaves, the stream's limit).
schema = schemathesis.pytest.from_fixture("api_schema").exclude(path="/v1/preview.mjpeg")


@schema.parametrize()
@settings(max_examples=20, deadline=None, suppress_health_check=list(HealthCheck))
def test_api_conforms_to_its_schema(case):
    # A gain map's content (an .npy of the camera's shape) is more than a schema can say, so
    # a schema-valid calibration may rightly be refused; every other check still applies.
    excluded = [positive_data_acceptance] if case.operation.path == "/v1/calibration" else []
    if case.operation.path == "/v1/preview.mjpeg":
        # Frames keep coming, so no read timeout ends it; tests/test_preview.py reads that stream.
        return
    # The event stream never ends: read it for half a second (its first event comes at once).
    # A preview frame (for placement too) is waited for up to START_S before a 503: the
    # client waits longer. That 503 is no server error but the documented answer while
    # the fuzzer's own captures hold the camera (one with a long exposure, say).
    timeouts = {"/v1/events": 0.5, "/v1/preview.jpg": START_S + 10, "/v1/placement": START_S + 10}
    stream = {"timeout": timeouts[case.operation.path]} if case.operation.path in timeouts else {}
    previewing = case.operation.path in ("/v1/preview.jpg", "/v1/placement")
    if previewing:
        excluded.append(not_a_server_error)
    response = case.call_and_validate(headers=OPERATOR_KEY, excluded_checks=excluded, **stream)
    if previewing and response.status_code >= 500:
        assert response.status_code == 503, response.text
        assert response.json()["type"].endswith("/preview_unavailable"), response.text
