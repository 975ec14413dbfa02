"""Serial and HID LED backends in the configuration and the registry."""

from __future__ import annotations

import pytest
from firmware_protocol import constants

from appliance.config import AppConfig, HidLedsConfig, LedLinkTimingConfig, SerialLedsConfig, load_config
from appliance.errors import ConfigError
from appliance.hardware.protocol_leds import HidTransport, LinkSettings, ProtocolLedController, SerialTransport
from appliance.hardware.registry import LED_BACKENDS, RigContext


def _load(tmp_path, text: str) -> AppConfig:
    path = tmp_path / "config.yaml"
    path.write_text(text, encoding="utf-8")
    return load_config(path)[0]


def test_serial_backend_is_configured_in_milliseconds(tmp_path) -> None:
    config = _load(tmp_path, "leds:\n  backend: serial\n  port: /dev/serial/by-id/usb-LedRing\n  ack_timeout_ms: 50\n")
    assert isinstance(config.leds, SerialLedsConfig)
    controller = LED_BACKENDS["serial"](config, RigContext(config))
    assert isinstance(controller, ProtocolLedController) and isinstance(controller.link.transport, SerialTransport)
    assert controller.link.settings.ack_timeout_s == 0.05
    assert controller.link.settings.heartbeat_s == 0.2
    assert controller.expected_led_count == config.rig.leds.count


def test_hid_backend_takes_hex_ids_from_yaml(tmp_path) -> None:
    config = _load(tmp_path, "leds:\n  backend: hid\n  vid: 0x1209\n  pid: 0x4c44\n  serial: LR-0042\n")
    assert isinstance(config.leds, HidLedsConfig) and config.leds.vid == 0x1209
    transport = LED_BACKENDS["hid"](config, RigContext(config)).link.transport
    assert isinstance(transport, HidTransport) and (transport.vid, transport.pid, transport.serial) == (
        0x1209, 0x4C44, "LR-0042")


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("leds:\n  backend: serial\n", "leds.serial.port"),
        ("leds:\n  backend: serial\n  port: x\n  heartbeat_ms: 1500\n", "heartbeat_ms"),
        ("leds:\n  backend: hid\n  vid: 70000\n  pid: 1\n", "leds.hid.vid"),
        ("leds:\n  backend: serial\n  port: x\n  reconnect_initial_ms: 500\n  reconnect_max_ms: 100\n",
         "reconnect_max_ms"),
    ],
)
def test_bad_led_settings_are_named(tmp_path, text: str, problem: str) -> None:
    with pytest.raises(ConfigError, match=problem):
        _load(tmp_path, text)


def test_link_defaults_are_the_protocols() -> None:
    timing, link = LedLinkTimingConfig(), LinkSettings()
    assert (timing.ack_timeout_ms, timing.retries, timing.heartbeat_ms) == (
        constants.HOST_ACK_TIMEOUT_MS, constants.HOST_RETRIES, constants.HEARTBEAT_PERIOD_MS)
    assert (link.ack_timeout_s * 1000, link.retries, link.heartbeat_s * 1000) == (
        constants.HOST_ACK_TIMEOUT_MS, constants.HOST_RETRIES, constants.HEARTBEAT_PERIOD_MS)
