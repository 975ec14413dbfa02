"""API keys: the CLI that manages them and a real daemon that checks them."""

import socket
import subprocess
import sys
import time

import httpx
import pytest

from tests.conftest import small_rig_config, subprocess_env
from tests.service_process import Daemon, running_daemon, wait_healthy_through


def appliance(config_path, *args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "appliance", "--config", str(config_path), *args],
                          env=subprocess_env(), capture_output=True, text=True, timeout=60)


def add_key(config_path, name, role) -> str:
    result = appliance(config_path, "keys", "add", name, "--role", role)
    assert result.returncode == 0, result.stderr
    return result.stdout.strip().splitlines()[-1]


@pytest.fixture(scope="module")
def keyed(tmp_path_factory):
    """A daemon with a reader and an operator key: (client, reader key, operator key, config, key file)."""
    folder = tmp_path_factory.mktemp("auth")
    config_path = small_rig_config(folder)
    reader, operator = add_key(config_path, "kiosk-1", "reader"), add_key(config_path, "desk", "operator")
    with running_daemon(config_path) as daemon:
        with httpx.Client(base_url=daemon.base, timeout=30) as client:
            yield client, reader, operator, config_path, folder / "api-keys.json", daemon


def test_key_file_holds_hashes_only(keyed):
    _, reader, operator, config_path, key_file, _ = keyed
    text = key_file.read_text()
    assert reader not in text and operator not in text
    assert reader.split("_", 2)[2] not in text  # the secret part (it may itself hold "_")
    listing = appliance(config_path, "keys", "list")
    assert "kiosk-1" in listing.stdout and "operator" in listing.stdout and reader not in listing.stdout


@pytest.mark.parametrize("path", ["/v1/status", "/v1/captures", "/metrics", "/v1/calibration", "/openapi.json", "/docs"])
def test_every_route_but_healthz_needs_a_key(keyed, path):
    client, reader, *_ = keyed
    missing = client.get(path)
    assert missing.status_code == 401
    assert missing.headers["content-type"] == "application/problem+json"
    assert missing.json()["type"].endswith("/unauthorized")
    assert client.get(path, headers={"X-API-Key": reader + "x"}).status_code == 401
    assert client.get(path, headers={"X-API-Key": reader}).status_code in (200, 404)
    assert client.get("/healthz").status_code == 200


def test_reader_cannot_capture_delete_or_calibrate(keyed):
    client, reader, operator, *_ = keyed
    headers = {"X-API-Key": reader}
    for response in (
        client.post("/v1/captures", headers=headers),
        client.delete("/v1/captures/20260101T000000Z-deadbeef", headers=headers),
        client.post("/v1/captures/20260101T000000Z-deadbeef/cancel", headers=headers),
        client.put("/v1/calibration", headers=headers, json={"document": {"version": 1}}),
    ):
        assert response.status_code == 403
        assert response.json()["type"].endswith("/forbidden")
    posted = client.post("/v1/captures", headers={"X-API-Key": operator}, json={"leds": [1, 2, 3]})
    assert posted.status_code == 202
    assert client.get(posted.headers["location"], headers=headers).status_code == 200


def first_answer_to_headers_alone(base: str, method: str, path: str, headers: dict[str, str]) -> int:
    """Send only a request's headers, announcing a 60 MB body that never comes: the status
    of the server's answer (a timeout if it waits to read the body first). The server must
    then close the connection rather than wait for the body to discard it."""
    url = httpx.URL(base)
    lines = [f"{method} {path} HTTP/1.1", f"Host: {url.host}", "Content-Type: application/json",
             f"Content-Length: {60 * 1024 * 1024}", *(f"{k}: {v}" for k, v in headers.items())]
    with socket.create_connection((url.host, url.port), timeout=5) as sock:
        sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        answer = sock.recv(65536)
        while chunk := sock.recv(65536):  # a timeout if the connection stays open
            answer += chunk
    assert b"connection: close" in answer.lower()
    return int(answer.split()[1])


def test_the_key_is_checked_before_the_body_is_read(keyed):
    client, reader, *_ = keyed
    assert first_answer_to_headers_alone(client.base_url, "POST", "/v1/captures", {}) == 401
    assert first_answer_to_headers_alone(client.base_url, "PUT", "/v1/calibration", {"X-API-Key": reader}) == 403
    assert client.get("/healthz").status_code == 200


def answer_to_a_slow_body(base: str, headers: dict[str, str], body: bytes) -> tuple[bytes, bytes]:
    """Send a request's headers, then its body a moment later, as a client does whose body is
    still being produced: a server that answered on the headers and closed has by then reset
    the connection, and the client loses the answer. Returns that answer and the answer to a
    second request on the same connection."""
    url = httpx.URL(base)
    lines = ["POST /v1/captures HTTP/1.1", f"Host: {url.host}", "Content-Type: application/json",
             f"Content-Length: {len(body)}", *(f"{k}: {v}" for k, v in headers.items())]
    with socket.create_connection((url.host, url.port), timeout=5) as sock:
        sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        time.sleep(0.3)
        sock.sendall(body)
        time.sleep(0.3)
        answer = sock.recv(65536)
        sock.sendall(f"GET /healthz HTTP/1.1\r\nHost: {url.host}\r\n\r\n".encode())
        return answer, sock.recv(65536)


def test_a_refused_request_with_a_body_still_gets_its_answer(keyed):
    client, reader, *_ = keyed
    for headers, body in (({}, b"{}"), ({"X-API-Key": reader}, b'{"label": "' + b"x" * 200_000 + b'"}')):
        answer, next_answer = answer_to_a_slow_body(client.base_url, headers, body)
        assert answer.split()[1] in (b"401", b"403"), answer[:200]
        assert next_answer.split()[1] == b"200", next_answer[:200]  # the body was read: the connection stays usable


def test_the_key_is_checked_before_the_request_is_validated(keyed):
    client, reader, *_ = keyed
    for response in (
        client.get("/v1/status", params={"api_key": "x"}),
        client.get("/v1/captures", params={"limit": "many"}),
        client.post("/v1/captures", params={"force": "1"}, json={"leds": "all"}),
        client.patch("/v1/status"),  # a method the path lacks: no 405 listing its methods
    ):
        assert response.status_code == 401, response.text
    assert client.patch("/v1/status", headers={"X-API-Key": reader}).status_code == 405
    refused = client.post("/v1/captures", headers={"X-API-Key": reader}, json={"leds": "all"})
    assert refused.status_code == 403
    assert client.get("/v1/status", params={"api_key": "x"}, headers={"X-API-Key": reader}).status_code == 422


def test_revoked_key_stops_working_without_restart(keyed):
    client, _, _, config_path, key_file, daemon = keyed
    extra = add_key(config_path, "temp", "reader")
    assert client.get("/v1/status", headers={"X-API-Key": extra}).status_code == 200
    key_id = extra.split("_")[1]
    assert appliance(config_path, "keys", "revoke", key_id).returncode == 0
    assert client.get("/v1/status", headers={"X-API-Key": extra}).status_code == 401
    assert extra not in daemon.output  # requests are logged without secrets
    assert "GET /v1/status 401" in daemon.output
    assert f"key={key_id}" in daemon.output  # the key's id is logged, so its use can be traced


def test_without_keys_only_loopback(write_config, tmp_path):
    config_path = write_config({"api": {"host": "0.0.0.0"}})
    daemon = Daemon(config_path)
    assert daemon.wait(30) == 2
    assert "refusing to serve on 0.0.0.0 without API keys" in daemon.output


def test_bad_configuration_exits_2(write_config):
    config_path = write_config({"store": {"keep_captures": -1}})
    daemon = Daemon(config_path)
    assert daemon.wait(30) == 2
    broken_keys = write_config({})
    (broken_keys.parent / "api-keys.json").write_text("{not json")
    assert Daemon(broken_keys).wait(30) == 2


def test_loopback_without_keys_says_so(write_config):
    with running_daemon(write_config()) as daemon:
        assert httpx.get(daemon.base + "/v1/status").status_code == 200
    assert "WITHOUT authentication" in daemon.output


def test_unix_socket_without_keys(write_config, tmp_path):
    socket_path = tmp_path / "api.sock"
    daemon = Daemon(write_config({"api": {"unix_socket": str(socket_path), "host": "0.0.0.0"}}))
    try:
        transport = httpx.HTTPTransport(uds=str(socket_path))
        with httpx.Client(transport=transport, base_url="http://appliance", timeout=5) as client:
            wait_healthy_through(client, daemon)
            assert client.get("/v1/status").status_code == 200
    finally:
        daemon.stop()


def test_key_file_keeps_its_mode_and_group_when_rewritten(tmp_path):
    from appliance.service.keys import KeyFile

    keys = KeyFile(tmp_path / "api-keys.json")
    keys.add("first", "reader")
    (tmp_path / "api-keys.json").chmod(0o644)
    _, entry = keys.add("second", "operator")
    assert (tmp_path / "api-keys.json").stat().st_mode & 0o777 == 0o644
    keys.revoke(entry["id"])
    assert [e["name"] for e in keys.entries()] == ["first"]
    assert (tmp_path / "api-keys.json").stat().st_mode & 0o777 == 0o644
