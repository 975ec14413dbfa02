"""Configuration an operator can get wrong: each is a message and exit 2 at start-up,
before the hardware is opened (systemd's RestartPreventExitStatus=2 then stops retrying)."""

from __future__ import annotations

import json
import socket
from types import SimpleNamespace

import pytest
import yaml

from appliance.cli import main
from appliance.commands import serve as serve_command
from tests.conftest import SMALL_RIG, deep_merge, private_state


@pytest.fixture
def serve(monkeypatch, capsys):
    """``appliance serve`` in this process up to the point where it would open the
    hardware and serve: reaching that point fails the test instead of blocking it."""

    def refuse_to_start(*args, **kwargs):
        raise AssertionError("the daemon started despite the bad configuration")

    monkeypatch.setattr(serve_command, "serve", refuse_to_start)

    def run(config_path, environment: dict[str, str] | None = None) -> SimpleNamespace:
        for name, value in (environment or {}).items():
            monkeypatch.setenv(name, value)
        code = main(["--config", str(config_path), "serve"])
        return SimpleNamespace(returncode=code, stderr=capsys.readouterr().err)

    return run


def yaml_text(tmp_path, extra: dict) -> str:
    return yaml.safe_dump(deep_merge(deep_merge(SMALL_RIG, private_state(tmp_path)), extra))


def busy_port() -> socket.socket:
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen()
    return listener


def a_file(tmp_path) -> str:
    (tmp_path / "a-file").write_text("x")
    return str(tmp_path / "a-file")


CASES = {
    "max-age-inf": (lambda t: yaml_text(t, {"store": {"max_age_hours": float("inf")}}), "store.max_age_hours"),
    "store-in-proc": (lambda t: yaml_text(t, {"store": {"path": "/proc/appliance-store"}}), "store.path"),
    "store-on-a-file": (lambda t: yaml_text(t, {"store": {"path": a_file(t)}}), "is a file"),
    "store-under-a-file": (lambda t: yaml_text(t, {"store": {"path": a_file(t) + "/store"}}), "is a file"),
    "socket-in-proc": (lambda t: yaml_text(t, {"api": {"unix_socket": "/proc/appliance.sock"}}), "api.unix_socket"),
    "binary-config": (lambda t: b"\x89PNG\r\n\x1a\n\x00\xff\xfe", "not a YAML text file"),
    "port-true": (lambda t: yaml_text(t, {"api": {"port": True}}), "port must not be true or false"),
    "duplicate-key": (lambda t: yaml_text(t, {}) + "api:\n  port: 9000\n", "found the key 'api' twice"),
    "duplicate-nested-key": (lambda t: yaml_text(t, {}).replace("camera:\n", "camera:\n  width: 320\n", 1),
                             "found the key 'width' twice"),
    "exposure-1e12": (lambda t: yaml_text(t, {"camera": {"exposure_us": 1e12}}), "exposure_us"),
    "non-ascii-key-hash": (lambda t: yaml_text(t, {}), "64 lowercase hex digits"),
    # Was "Unable to extract tag using discriminator 'backend'".
    "camera-without-backend": (lambda t: yaml_text(t, {}).replace("camera:\n  backend: simulated\n", "camera:\n", 1),
                               "camera.backend: missing; the camera section names its backend"),
}


@pytest.mark.parametrize("write,message", CASES.values(), ids=CASES.keys())
def test_bad_configuration_exits_2_with_a_message(tmp_path, serve, write, message):
    content = write(tmp_path)
    path = tmp_path / "config.yaml"
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    if "hex" in message:
        keys = {"keys": [{"id": "ab12", "name": "kiosk", "role": "operator", "sha256": "é" * 64}]}
        (tmp_path / "api-keys.json").write_text(json.dumps(keys), encoding="utf-8")
    done = serve(path)
    assert done.returncode == 2 and message in done.stderr, done.stderr


def test_a_port_in_use_exits_2(tmp_path, serve):
    with busy_port() as listener:
        port = listener.getsockname()[1]
        path = tmp_path / "config.yaml"
        path.write_text(yaml_text(tmp_path, {"api": {"port": port}}))
        done = serve(path)
    assert done.returncode == 2 and f"127.0.0.1:{port}" in done.stderr and "in use" in done.stderr, done.stderr


@pytest.mark.parametrize("name", ["APPLIANCE_API__PROT", "APPLIANCE_STORAGE__PATH", "APPLIANCE_API__PORT__X"])
def test_an_unknown_environment_key_exits_2(tmp_path, serve, name):
    path = tmp_path / "config.yaml"
    path.write_text(yaml_text(tmp_path, {}))
    done = serve(path, {name: "9000"})
    assert done.returncode == 2 and name in done.stderr, done.stderr


def test_a_section_an_environment_variable_made_without_its_backend_names_both(tmp_path, serve):
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(private_state(tmp_path)))  # no camera section
    done = serve(path, {"APPLIANCE_CAMERA__WIDTH": "400"})
    assert done.returncode == 2, done.stderr
    assert "camera.backend: missing" in done.stderr and "(set by APPLIANCE_CAMERA__WIDTH)" in done.stderr, done.stderr
