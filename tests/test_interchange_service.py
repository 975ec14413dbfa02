"""Finger, subject and quality on captures, and the interchange downloads, on a real daemon."""

import io
import json
import subprocess
import sys

import httpx
import nistitl
import numpy as np
import PIL.Image
import wsq  # noqa: F401  (registers WSQ with Pillow)
import pytest
import yaml

from appliance.interchange import nbis_engine
from appliance.interchange.iso19794_2 import read_minutiae_record
from appliance.storage.encryption import FileCipher, read_key
from tests.conftest import SMALL_RIG, deep_merge, private_state, subprocess_env
from tests.service_process import running_daemon, wait_for_job

SUBJECT = "subject-7f3a9c"


@pytest.fixture(scope="module")
def daemon(tmp_path_factory):
    folder = tmp_path_factory.mktemp("interchange")
    key = folder / "store.key"
    key.write_bytes(bytes(range(32)))
    key.chmod(0o600)
    config = deep_merge(deep_merge(SMALL_RIG, private_state(folder)), {"store": {"encryption_key_file": str(key)}})
    path = folder / "config.yaml"
    path.write_text(yaml.safe_dump(config))
    with running_daemon(path) as running:
        with httpx.Client(base_url=running.base, timeout=60) as client:
            running.client, running.store, running.key, running.config = client, folder / "store", key, path
            yield running


@pytest.fixture(scope="module")
def capture(daemon):
    response = daemon.client.post("/v1/captures", json={"finger": "right_index", "subject": SUBJECT})
    assert response.status_code == 202, response.text
    record = wait_for_job(daemon.client, response.headers["location"])
    assert record["state"] == "succeeded", record
    return record


def test_finger_subject_and_verdict_travel_with_the_capture(daemon, capture):
    assert capture["finger"] == 2 and capture["subject"] == SUBJECT
    quality = capture["quality"]
    assert quality["verdict"] in ("accept", "retry")
    assert (quality["verdict"] == "accept") == (quality["reasons"] == [])
    assert all(set(reason) == {"code", "detail"} for reason in quality["reasons"])
    # A score where NIST's tools are installed; elsewhere the reason there is none.
    assert quality["nfiq2"] is not None if nbis_engine.AVAILABLE else quality["nfiq2_reason"]
    cipher = FileCipher(read_key(daemon.key))
    folder = daemon.store / capture["id"]
    result = json.loads(cipher.decrypt((folder / "results/result.json").read_bytes(), "results/result.json"))
    assert result["finger"] == 2 and result["subject"] == SUBJECT and result["quality"] == quality
    meta = json.loads(cipher.decrypt((folder / "capture/capture.json").read_bytes(), "capture/capture.json"))
    assert meta["finger"] == 2 and meta["subject"] == SUBJECT
    assert not any(SUBJECT.encode() in p.read_bytes() for p in folder.rglob("*") if p.is_file())  # encrypted
    status = daemon.client.get("/v1/status").json()["quality"]
    assert status["nfiq2_available"] is True and status["nfiq2_unavailable_reason"] is None
    assert status["last_capture"]["capture"] == capture["id"]
    assert status["last_capture"]["verdict"] == quality["verdict"]
    assert SUBJECT not in daemon.output  # never logged


@pytest.mark.parametrize("body, field", [
    ({"finger": 11}, "finger"), ({"finger": "thumb"}, "finger"), ({"finger": True}, "finger"),
    ({"subject": "has space"}, "subject"), ({"subject": "x" * 65}, "subject"), ({"subject": "bell\u0007"}, "subject"),
])
def test_bad_finger_or_subject_is_422_naming_the_field_and_stores_nothing(daemon, capture, body, field):
    before = sorted(p.name for p in daemon.store.iterdir())
    response = daemon.client.post("/v1/captures", json=body)
    assert response.status_code == 422
    problem = response.json()
    assert response.headers["content-type"] == "application/problem+json"
    assert field in problem["detail"]
    # pydantic's names for a union's members ("function-before[_json_number(), ...]") are no field of ours.
    assert "function-before" not in response.text and "literal[" not in response.text, problem
    assert all(error["loc"][:2] == ["body", field] and len(error["loc"]) == 2 for error in problem["errors"]), problem
    assert str(body[field]) not in response.text or field == "finger"
    assert sorted(p.name for p in daemon.store.iterdir()) == before


def test_fingerprint_downloads_in_the_interchange_formats(daemon, capture):
    url = f"/v1/captures/{capture['id']}/fingerprint"
    png = daemon.client.get(url, params={"format": "png"})
    assert png.headers["content-type"] == "image/png"
    assert png.headers["content-disposition"] == f'attachment; filename="{capture["id"]}-fingerprint.png"'
    wsq = daemon.client.get(url, params={"format": "wsq"})
    assert wsq.status_code == 200 and wsq.headers["content-type"] == "image/x-wsq"
    assert wsq.headers["content-disposition"] == f'attachment; filename="{capture["id"]}-right_index.wsq"'
    printed = np.array(PIL.Image.open(io.BytesIO(png.content)))
    decoded = np.array(PIL.Image.open(io.BytesIO(wsq.content)))
    assert decoded.shape == printed.shape
    iso = daemon.client.get(url, params={"format": "iso19794-4"})
    assert iso.content[:8] == b"FIR\x00010\x00" and iso.content[36] == 2  # finger position, after the 32-byte header and the block length
    assert iso.headers["content-disposition"].endswith('-right_index.fir"')
    assert iso.content[-len(wsq.content):] == wsq.content
    assert daemon.client.get(url, params={"format": "jpeg"}).status_code == 422


def test_the_template_download_follows_the_standard_and_verifies_its_own_capture(daemon, capture):
    base = f"/v1/captures/{capture['id']}"
    response = daemon.client.get(base + "/template", params={"format": "iso19794-2"})
    assert response.status_code == 200 and response.headers["content-disposition"].endswith('-right_index.fmr"')
    record = read_minutiae_record(response.content)
    assert record.finger == 2 and record.quality == capture["quality"]["nfiq2"] and round(record.ppi) == 500
    png = np.array(PIL.Image.open(io.BytesIO(daemon.client.get(base + "/fingerprint", params={"format": "png"}).content)))
    assert (record.height_px, record.width_px) == png.shape and len(record.minutiae) >= 8
    verified = daemon.client.post(base + "/verify", content=response.content,
                                  headers={"content-type": "application/octet-stream"})
    assert verified.status_code == 200, verified.text
    assert verified.json()["reference"] == "iso19794-2" and verified.json()["decision"] == "match"


def test_transaction_download_parses_back(daemon, capture):
    response = daemon.client.get(f"/v1/captures/{capture['id']}/transaction.an2")
    assert response.status_code == 200
    assert response.headers["content-disposition"] == f'attachment; filename="{capture["id"]}.an2"'
    message = nistitl.Message()
    message.parse(response.content)
    assert message[0].TCN == capture["id"]
    assert message[1][3].value == SUBJECT
    (type14,) = list(message.iter(14))
    assert type14.FGP == "2" and type14[994].value == f"{capture['id']}.zip"
    expected = capture["quality"]["nfiq2"]
    assert type14.FQM[0][1] == str(expected if expected is not None else 255)


def test_export_of_a_stored_encrypted_capture(daemon, capture, tmp_path):
    out = tmp_path / "stored.an2"
    done = subprocess.run(
        [sys.executable, "-m", "appliance", "--config", str(daemon.config), "export",
         str(daemon.store / capture["id"]), "--format", "an2", "--out", str(out)],
        capture_output=True, text=True, timeout=120, env=subprocess_env())
    assert done.returncode == 0, done.stderr
    message = nistitl.Message()
    message.parse(out.read_bytes())
    assert message[0].TCN == capture["id"] and message[1][3].value == SUBJECT
    assert next(message.iter(14))[994].value == f"{capture['id']}.zip"


def _wsq_declaring(wsq: bytes, width: int, height: int) -> bytes:
    """``wsq`` with its frame header (SOF, 0xFFA2: length, black, white, height, width) changed."""
    sof = wsq.index(b"\xff\xa2")
    return wsq[:sof + 6] + height.to_bytes(2, "big") + width.to_bytes(2, "big") + wsq[sof + 10:]


def test_a_16_bit_reference_is_scaled_to_8_bits_not_clipped_and_matches(daemon, capture):
    base = f"/v1/captures/{capture['id']}"
    png = np.array(PIL.Image.open(io.BytesIO(daemon.client.get(base + "/fingerprint", params={"format": "png"}).content)))
    buffer = io.BytesIO()
    PIL.Image.fromarray(png.astype(np.uint16) * 257).save(buffer, format="PNG", dpi=(500, 500))
    verified = daemon.client.post(base + "/verify", content=buffer.getvalue(),
                                  headers={"content-type": "application/octet-stream"})
    assert verified.status_code == 200, verified.text
    assert verified.json()["decision"] == "match"


def _png_at(ppi: float | None, image: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    PIL.Image.fromarray(image).save(buffer, format="PNG", **({"dpi": (ppi, ppi)} if ppi else {}))
    return buffer.getvalue()


@pytest.mark.parametrize("make, message", [
    (lambda png, wsq: _png_at(300, png), "300 ppi"),
    (lambda png, wsq: _png_at(None, png), "declares no resolution"),
    (lambda png, wsq: wsq[: len(wsq) // 3], "not a readable WSQ"),
    (lambda png, wsq: b"FMR\x00 20\x00" + bytes(20), "not a valid ISO/IEC 19794-2:2005"),
    (lambda png, wsq: _png_at(500, np.full((300, 300), 255, np.uint8)), "does not look like a fingerprint"),
    (lambda png, wsq: b"GIF89a....", "must be a PNG or WSQ"),
    # MINDTCT overruns its stack on a side of 9-11 pixels: refused before it runs, the daemon lives.
    (lambda png, wsq: _png_at(500, np.full((10, 10), 255, np.uint8)), "64 to 4096 pixels on each side"),
    (lambda png, wsq: _png_at(500, np.full((11, 200), 255, np.uint8)), "got 200 x 11"),
    # A frame header declaring 13000 x 13000 pixels: refused from the header, not decoded.
    (lambda png, wsq: _wsq_declaring(wsq, 13000, 13000), "got 13000 x 13000"),
])
def test_verify_refuses_a_bad_reference_naming_it(daemon, capture, make, message):
    base = f"/v1/captures/{capture['id']}"
    png = np.array(PIL.Image.open(io.BytesIO(daemon.client.get(base + "/fingerprint", params={"format": "png"}).content)))
    wsq = daemon.client.get(base + "/fingerprint", params={"format": "wsq"}).content
    response = daemon.client.post(base + "/verify", content=make(png, wsq),
                                  headers={"content-type": "application/octet-stream"})
    assert response.status_code == 400, response.text
    assert response.headers["content-type"] == "application/problem+json"
    assert response.json()["field"] == "reference" and message in response.json()["detail"]
    assert daemon.client.get("/healthz").status_code == 200
