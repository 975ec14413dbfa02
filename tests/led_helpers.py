"""Shared helpers for the LED controller tests."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from appliance.config import AppConfig
from appliance.hardware.protocol_leds import LinkSettings
from tests.conftest import SMALL_RIG, deep_merge, private_state

# Short timings keep the fault tests fast; the emulator's watchdog is set to match.
FAST_LINK = LinkSettings(ack_timeout_s=0.1, retries=2, heartbeat_s=0.05, reconnect_initial_s=0.02,
                         reconnect_max_s=0.1)
WATCHDOG_S = 0.3


def wait_until(condition: Callable[[], object], timeout_s: float = 3.0) -> None:
    """Poll ``condition`` until it holds; fail the test after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"condition not met within {timeout_s} s")
        time.sleep(0.005)


def serial_rig_config(port: str, folder: Path) -> AppConfig:
    """The small simulated rig with its LEDs on the serial controller at ``port``; state in ``folder``."""
    return AppConfig(**deep_merge(deep_merge(SMALL_RIG, private_state(folder)),
                                  {"leds": {"backend": "serial", "port": port}}))
