"""The capture API on a real daemon: listing, deletion, cancel, downloads, ETags, bad input."""

import base64
import concurrent.futures
import gzip
import io
import zipfile

import cv2
import httpx
import numpy as np
import pytest

from appliance.calibration.record import read_record

from tests.service_process import wait_for_job


def test_list_is_newest_first_and_paginated(service, finished_capture):
    second = wait_for_job(service, service.post("/v1/captures", json={"label": "second"}).headers["location"])
    first_page = service.get("/v1/captures", params={"limit": 1}).json()
    assert [item["id"] for item in first_page["items"]] == [max(second["id"], finished_capture["id"])]
    assert first_page["next"]
    rest = service.get(first_page["next"]).json()
    listed = {item["id"] for item in first_page["items"] + rest["items"]}
    assert {second["id"], finished_capture["id"]} <= listed
    ids = [item["id"] for item in service.get("/v1/captures", params={"limit": 100}).json()["items"]]
    assert ids == sorted(ids, reverse=True)


def test_delete_removes_every_file(service):
    record = wait_for_job(service, service.post("/v1/captures").headers["location"])
    folder = service.state_dir / record["id"]
    assert folder.is_dir()
    assert service.delete(f"/v1/captures/{record['id']}").status_code == 204
    assert not folder.exists()
    assert not [p for p in service.state_dir.iterdir() if record["id"] in p.name]
    assert service.get(f"/v1/captures/{record['id']}").status_code == 404
    assert service.delete(f"/v1/captures/{record['id']}").status_code == 404


def test_cancel_of_a_finished_capture_is_409(service, finished_capture):
    response = service.post(f"/v1/captures/{finished_capture['id']}/cancel")
    assert response.status_code == 409
    assert response.json()["type"].endswith("/rig_busy")


def test_etag_gives_304(service, finished_capture):
    url = f"/v1/captures/{finished_capture['id']}/normals"
    first = service.get(url, params={"format": "npy"})
    etag = first.headers["etag"]
    again = service.get(url, params={"format": "npy"}, headers={"If-None-Match": etag})
    assert again.status_code == 304 and again.content == b""
    other_format = service.get(url, params={"format": "tiff"}, headers={"If-None-Match": etag})
    assert other_format.status_code == 200 and other_format.headers["etag"] != etag
    # "*" asks whether the frame exists: one the capture lacks is 404, one it has 304.
    frames = f"/v1/captures/{finished_capture['id']}/frames"
    assert service.get(frames + "/40", headers={"If-None-Match": "*"}).status_code == 404
    assert service.get(frames + "/1", headers={"If-None-Match": "*"}).status_code == 304
    # A tag of the exact form is no frame either: it was 304 for one the capture lacks.
    crafted = f'"{finished_capture["id"]}.frame40.png"'
    assert service.get(frames + "/40", headers={"If-None-Match": crafted}).status_code == 404


def test_depth_as_ply_point_cloud(service, finished_capture):
    response = service.get(f"/v1/captures/{finished_capture['id']}/depth", params={"format": "ply"})
    assert response.headers["content-type"] == "application/ply"
    header, _, body = response.content.partition(b"end_header\n")
    count = int(header.split(b"element vertex ")[1].split(b"\n")[0])
    points = np.frombuffer(body, "<f4").reshape(count, 3)
    depth = np.load(io.BytesIO(service.get(f"/v1/captures/{finished_capture['id']}/depth").content))
    assert count == np.isfinite(depth).sum()
    np.testing.assert_allclose(np.sort(points[:, 2]), np.sort(depth[np.isfinite(depth)]))
    assert service.get(f"/v1/captures/{finished_capture['id']}/normals", params={"format": "ply"}).status_code == 422


def test_raw_frames_keep_bit_depth(service, finished_capture):
    base = f"/v1/captures/{finished_capture['id']}/frames"
    frame = np.load(io.BytesIO(service.get(f"{base}/1", params={"format": "npy"}).content))
    assert frame.dtype == np.uint16 and frame.max() < 1024  # 10-bit camera, never rescaled
    ambient = cv2.imdecode(np.frombuffer(service.get(f"{base}/0").content, np.uint8), cv2.IMREAD_UNCHANGED)
    assert ambient.shape == frame.shape and ambient.mean() < frame.mean()
    assert service.get(f"{base}/30").status_code == 404
    assert service.get(f"{base}/-1").status_code == 422


def test_zip_holds_the_whole_capture(service, finished_capture):
    response = service.get(f"/v1/captures/{finished_capture['id']}/capture.zip")
    assert response.headers["content-type"] == "application/zip"
    names = zipfile.ZipFile(io.BytesIO(response.content)).namelist()
    prefix = finished_capture["id"]
    assert {f"{prefix}/job.json", f"{prefix}/capture/capture.json", f"{prefix}/results/depth.npy"} <= set(names)


def test_client_that_disconnects_mid_download(service, finished_capture):
    for _ in range(3):
        with httpx.stream("GET", f"{service.base_url}/v1/captures/{finished_capture['id']}/capture.zip") as response:
            next(response.iter_bytes(1024))
        # Leaving the block closes the connection with most of the body unread.
    assert service.get("/v1/status").status_code == 200
    assert service.get(f"/v1/captures/{finished_capture['id']}/capture.zip").status_code == 200


@pytest.mark.parametrize("capture_id", ["..", "..%2F..%2Fetc%2Fpasswd", "%2e%2e", "20260101T000000Z-deadbee%2F",
                                        "20260101T000000Z-DEADBEEF", "x" * 300])
def test_path_traversal_in_ids_is_404(service, capture_id):
    for path in (f"/v1/captures/{capture_id}", f"/v1/captures/{capture_id}/depth", f"/v1/captures/{capture_id}/frames/1"):
        response = service.get(path)
        assert response.status_code == 404, path
        assert response.headers["content-type"] == "application/problem+json"
    assert service.delete(f"/v1/captures/{capture_id}").status_code == 404


def test_oversized_body_is_413(service):
    huge = b'{"label": "' + b"x" * (1536 * 1024) + b'"}'
    response = service.post("/v1/captures", content=huge, headers={"content-type": "application/json"})
    assert response.status_code == 413
    assert response.json()["type"].endswith("/payload_too_large")

    def chunks():
        yield b'{"label": "'
        for _ in range(12):
            yield b"x" * (128 * 1024)
        yield b'"}'

    streamed = service.post("/v1/captures", content=chunks(), headers={"content-type": "application/json"})
    assert streamed.status_code == 413
    # A capture's options are no file: far under api.max_body_bytes (1 MiB here) is too much for them.
    form = service.post("/v1/captures", content=b'{"label": "' + b"x" * (100 * 1024) + b'"}',
                        headers={"content-type": "application/json"})
    assert form.status_code == 413 and "65536 bytes" in form.json()["detail"]


def test_a_body_of_many_errors_gets_a_short_answer(service):
    """Thousands of unknown keys, or LEDs past the ring's maximum, are refused in a few lines."""
    many = service.post("/v1/captures", json={f"k{i}": 1 for i in range(2000)})
    assert many.status_code == 422 and len(many.json()["errors"]) == 20
    assert many.json()["detail"].endswith("(and 1980 more errors)") and len(many.content) < 8000
    leds = service.post("/v1/captures", json={"leds": [1] * 5000})
    assert leds.status_code == 422 and "leds" in leds.json()["detail"] and len(leds.json()["errors"]) == 1


def calibration_document(**extra) -> dict:
    return {"format": "fingerprint-calibration", "version": 1, "created_utc": "2026-12-12T10:00:00Z",
            "pixel_pitch_mm": 0.064, "leds": [{"led": 1, "gain": "gain_led1.npy"}], **extra}


def test_calibration_install_and_status_age(service):
    assert service.get("/v1/calibration").status_code in (200, 404)
    shape = tuple(service.get("/v1/status").json()["camera"]["shape"])
    buffer = io.BytesIO()
    np.save(buffer, np.ones(shape, np.float32))
    gain = base64.b64encode(buffer.getvalue()).decode()
    body = {"document": calibration_document(), "gain_maps": {"gain_led1": gain}}
    installed = service.put("/v1/calibration", json=body)
    assert installed.status_code == 200, installed.text
    assert installed.json()["gain_maps"] == ["gain_led1"]
    assert service.get("/v1/calibration").json()["document"]["pixel_pitch_mm"] == 0.064
    assert service.get("/v1/status").json()["calibration_age_s"] >= 0
    # Installed as a record the pipeline reads for the next capture.
    record = read_record(service.state_dir / "calibration")
    assert record.pixel_pitch_mm == 0.064 and record.leds[1].gain.shape == shape

    wrong_shape = io.BytesIO()
    np.save(wrong_shape, np.ones((3, 3), np.float32))
    for bad in ({"document": {"no": "version"}},
                {"document": calibration_document(version=2)},
                {"document": calibration_document()},  # names a gain map it does not bring
                {"document": calibration_document(pixel_pitch_mm=-1), "gain_maps": {"gain_led1": gain}},
                {"document": calibration_document(), "gain_maps": {"gain_led1": "not base64!"}},
                {"document": calibration_document(), "gain_maps": {"../evil": gain}},
                {"document": calibration_document(),
                 "gain_maps": {"gain_led1": base64.b64encode(wrong_shape.getvalue()).decode()}}):
        response = service.put("/v1/calibration", json=bad)
        assert response.status_code == 422, bad
        assert response.headers["content-type"] == "application/problem+json"
    assert service.get("/v1/calibration").json()["document"]["pixel_pitch_mm"] == 0.064  # the good one stays


def test_metrics_count_captures_by_outcome(service, finished_capture):
    text = service.get("/metrics").text
    assert 'appliance_captures_total{outcome="succeeded"}' in text
    assert 'appliance_stage_duration_seconds_bucket{stage="capture",le="+Inf"}' in text
    assert "appliance_rig_state" in text


def test_exposure_override_is_used_for_that_capture(service):
    # Shorter than the configured 4000 us: a longer one brings the simulated finger to the
    # edge of capture.checks' saturation limit, where any change of its ridges tips it over.
    response = service.post("/v1/captures", json={"exposure_us": 3000, "leds": [1, 3, 5]})
    assert response.status_code == 202, response.text
    record = wait_for_job(service, response.headers["location"])
    assert record["state"] == "succeeded", record
    assert record["figures"]["exposure_us"] == pytest.approx(3000)
    bad = service.post("/v1/captures", json={"exposure_us": -5})
    assert bad.status_code in (400, 422) and bad.headers["content-type"] == "application/problem+json"


def test_concurrent_capture_requests(service):
    capacity = service.get("/v1/status").json()["queue"]["capacity"]

    def post(_):
        return service.post("/v1/captures", json={"leds": [1, 3, 5]})

    with concurrent.futures.ThreadPoolExecutor(12) as pool:
        responses = list(pool.map(post, range(12)))
    codes = [r.status_code for r in responses]
    assert set(codes) <= {202, 429}, codes
    assert 1 <= codes.count(202) <= capacity + 1
    full = next(r for r in responses if r.status_code == 429)
    assert full.json()["type"].endswith("/queue_full")
    records = [wait_for_job(service, r.headers["location"]) for r in responses if r.status_code == 202]
    assert all(r["state"] == "succeeded" for r in records), records
    spans = sorted((r["started"], r["finished"]) for r in records)
    assert all(earlier[1] <= later[0] for earlier, later in zip(spans, spans[1:])), "two captures overlapped"


def test_a_json_body_sent_as_text_says_which_media_type_it_needs(service):
    response = service.post("/v1/captures", content=b'{"label": "x"}', headers={"content-type": "text/plain"})
    assert response.status_code == 422
    assert response.json()["detail"].startswith("the body must be JSON sent as application/json, not text/plain")


@pytest.mark.parametrize("body, says", [
    (b"[" * 5000 + b"]" * 5000, "nested too deeply"),
    (b'{"label": "\xff\xfe"}', "not UTF-8"),
    (b'{"label": ', "JSON decode error"),
    (b'{"exposure_us": NaN}', "finite number"),
    (b'{"exposure_us": 1e999}', "finite number"),
    (b'{"exposure_us": ' + b"9" * 5000 + b"}", "an integer of more than 4300 digits"),
    (gzip.compress(b'{"label": "x"}'), "Content-Encoding 'gzip' is not read"),
], ids=["deep", "not-utf8", "cut-off", "nan", "overflow", "huge-integer", "gzip"])
def test_a_body_that_is_not_json_or_not_a_number_is_422_saying_so(service, body, says):
    headers = {"content-type": "application/json", **({"content-encoding": "gzip"} if body[:2] == b"\x1f\x8b" else {})}
    response = service.post("/v1/captures", content=body, headers=headers)
    assert response.status_code == 422 and response.json()["type"].endswith("/invalid_request"), response.text
    assert says in response.json()["detail"]


@pytest.mark.parametrize("written", ["1.0", "01", "%201", "+1", "\u0661"])
def test_a_frame_number_is_written_in_plain_digits(service, finished_capture, written):
    # Lax pydantic served frame 1 for "1.0", "01" and " 1".
    base = f"/v1/captures/{finished_capture['id']}/frames/"
    assert service.get(base + "1").status_code == 200
    refused = service.get(base + written)
    assert refused.status_code == 422 and "n: Value error, must be an integer written in decimal digits" in (
        refused.json()["detail"]), refused.text
    listed = service.get("/v1/captures", params={"limit": "1.0"})
    assert listed.status_code == 422 and "limit: Value error, must be an integer" in listed.json()["detail"], listed.text


def test_unknown_query_parameter_is_refused(service, finished_capture):
    response = service.get(f"/v1/captures/{finished_capture['id']}/depth", params={"fromat": "png"})
    assert response.status_code == 422
    assert "fromat" in response.json()["detail"]
    # Nor is one given twice: which of the two would count is nobody's guess.
    twice = service.get("/v1/captures", params=[("limit", "1"), ("limit", "2")])
    assert twice.status_code == 422 and "limit: given more than once" in twice.json()["detail"]
