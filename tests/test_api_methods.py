"""HTTP methods: a 405 names every method the path offers, and HEAD works wherever GET does."""

import pytest

CAPTURE = "/v1/captures/20260101T000000Z-deadbeef"


@pytest.mark.parametrize(
    "method, path, allow",
    [
        ("DELETE", "/v1/status", "GET, HEAD"),
        ("PUT", "/v1/captures", "GET, HEAD, POST"),
        ("PATCH", CAPTURE, "DELETE, GET, HEAD"),
        ("GET", CAPTURE + "/cancel", "POST"),
        ("POST", CAPTURE + "/depth", "GET, HEAD"),
        ("POST", "/healthz", "GET, HEAD"),
    ],
)
def test_405_names_every_allowed_method(service, method, path, allow):
    response = service.request(method, path)
    assert response.status_code == 405
    assert response.headers["allow"] == allow
    assert response.headers["content-type"] == "application/problem+json"


def test_head_is_get_without_the_body(service, finished_capture):
    for path in ("/healthz", "/v1/status", f"/v1/captures/{finished_capture['id']}/depth?format=png"):
        got, head = service.get(path), service.head(path)
        assert head.status_code == got.status_code == 200, path
        assert head.content == b""
        assert head.headers["content-type"] == got.headers["content-type"]
    depth = f"/v1/captures/{finished_capture['id']}/depth"
    got, head = service.get(depth), service.head(depth)
    assert head.headers["content-length"] == got.headers["content-length"] == str(len(got.content))
    assert head.headers["etag"] == got.headers["etag"]
    assert service.head(depth, headers={"If-None-Match": got.headers["etag"]}).status_code == 304
    assert service.head("/v1/captures/20260101T000000Z-deadbeef").status_code == 404


def test_head_of_an_endless_stream_answers_at_once(service):
    response = service.head("/v1/events", timeout=10)  # an SSE stream that never ends as GET
    assert response.status_code == 200 and response.content == b""
    assert response.headers["content-type"].startswith("text/event-stream")
    assert service.get("/healthz", timeout=10).status_code == 200  # the connection is free again


@pytest.mark.parametrize("range_header", ["bytes=zzz", "bytes=999999999-", "bytes=0-9"])
def test_the_page_assets_ignore_a_range_rather_than_answer_text_plain(service, range_header):
    # Starlette answered a malformed or unsatisfiable Range with a text/plain 400 or 416,
    # the only errors of the API that were not problem+json.
    whole = service.get("/static/kiosk.css")
    ranged = service.get("/static/kiosk.css", headers={"Range": range_header})
    assert ranged.status_code == whole.status_code == 200
    assert ranged.content == whole.content and ranged.headers["accept-ranges"] == "none"
    missing = service.get("/static/nothing.css", headers={"Range": range_header})
    assert missing.status_code == 404 and missing.headers["content-type"] == "application/problem+json"
