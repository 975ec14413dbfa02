"""The controller layer: the ``LedController`` API on top of a ``ControllerLink``.

Translates people's numbering (LED 1 first, levels in [0, 1]) to the wire's (index 0
first, 16-bit levels), and switches everything off on every error path.
"""

from __future__ import annotations

import logging
from typing import Any

from firmware_protocol import LEVEL_FULL, AllOff, Capability, GetStatus, SetLed, Status
from firmware_protocol.messages import MAX_LEDS, Request

from appliance.errors import ControllerProtocolError, ControllerUnavailable, HardwareError
from appliance.hardware.interfaces import LedController
from appliance.hardware.protocol_leds.link import ControllerLink, LinkSettings, LinkState
from appliance.hardware.protocol_leds.transport import Transport

log = logging.getLogger(__name__)


class ProtocolLedController(LedController):
    """An LED controller speaking the firmware protocol over any transport.

    Parameters
    ----------
    transport : Transport
        Serial port or HID device.
    settings : LinkSettings
        Acknowledgement timeout, retries, heartbeat and reconnection timing.
    name : str
        Backend name for reports (``"serial"``, ``"hid"``).
    expected_led_count : int, optional
        LEDs the rig configuration uses; ``open`` refuses a controller with fewer.
    """

    def __init__(self, transport: Transport, settings: LinkSettings = LinkSettings(), *, name: str = "protocol",
                 expected_led_count: int | None = None) -> None:
        self.name = name
        self.link = ControllerLink(transport, settings, expected_led_count=expected_led_count)
        self.last_status: Status | None = None
        # Each LED's level as the controller last acknowledged it (what status reports as
        # "lit", as the simulated controller does); None once a command's fate is unknown,
        # known again after the next acknowledged ALL_OFF (all_off, open, close). Known
        # only for the generation it was acknowledged in: a reconnection or a reboot since
        # leaves them to the firmware. Read once into a local: other threads set it.
        self._levels: list[float] | None = None
        self._levels_generation: int | None = None

    @property
    def expected_led_count(self) -> int | None:
        return self.link.expected_led_count  # the link checks it at every handshake

    @property
    def led_count(self) -> int:
        if self.link.info is not None:
            return self.link.info.led_count
        return self.expected_led_count or 0

    def open(self) -> None:
        self.link.open()  # refuses a controller with fewer LEDs than expected
        self._best_effort_off()

    def close(self) -> None:
        self._best_effort_off()
        self.link.close()

    def set_led(self, led: int, level: float) -> float:
        if not 1 <= led <= self.led_count:
            raise ValueError(f"LED {led} does not exist: this controller has LEDs 1 to {self.led_count}")
        if not 0.0 <= level <= 1.0:
            raise ValueError(f"level {level} outside [0, 1]")
        acknowledged_s = self._command(SetLed(index=led - 1, level=round(level * LEVEL_FULL)))
        levels = self._levels
        if levels is not None and self._levels_generation == self.generation():
            levels[led - 1] = round(level * LEVEL_FULL) / LEVEL_FULL
        return acknowledged_s

    def all_off(self) -> float:
        acknowledged_s = self._command(AllOff())
        self._all_acknowledged_off()
        return acknowledged_s

    def _all_acknowledged_off(self) -> None:
        self._levels, self._levels_generation = [0.0] * self.led_count, self.generation()

    def read_status(self) -> dict[str, Any]:
        """Ask the controller for its fault flags and temperature."""
        ack, _ = self._call(GetStatus())
        status = self.link.parse_data(Status, ack, "GET_STATUS")
        if status.lit_mask >> self.led_count:
            self.link.counters.malformed_replies += 1
            raise ControllerProtocolError(f"malformed ACK data of GET_STATUS: LEDs beyond this controller's "
                                          f"{self.led_count} reported lit (lit_mask {status.lit_mask:#010x})")
        self.last_status = status
        return _describe_status(status)

    def info(self) -> dict[str, Any]:
        info = self.link.info
        described: dict[str, Any] = {"backend": self.name, "port": self.link.transport.description,
                                     "led_count": self.led_count}
        if info is not None:
            described.update({
                "protocol": f"{info.protocol_major}.{info.protocol_minor}",
                "firmware": info.firmware,
                "serial_number": info.serial_number,
                "capabilities": [flag.name for flag in Capability if info.capabilities & flag],
                "boot_id": f"{info.boot_id:#010x}",
            })
        return described

    def link_problem(self) -> ControllerUnavailable | None:
        if self.link.state not in (LinkState.DOWN, LinkState.RECONNECTING):
            return None
        return ControllerUnavailable(f"the LED controller on {self.link.transport.description} stopped answering "
                                     f"({self.link.last_error or 'link lost'})")

    def generation(self) -> int:
        # Both counters only grow: their sum changes whenever either does.
        return self.link.counters.reconnects + self.link.counters.reboots

    def status(self) -> dict[str, Any]:
        levels = self._levels
        known = levels is not None and self.link.state is LinkState.UP and self._levels_generation == self.generation()
        status = {**self.link.snapshot(), "lit": list(levels) if known else None}
        if self.last_status is not None:
            status["controller"] = _describe_status(self.last_status)
        return status

    def _command(self, message: Request) -> float:
        _, acknowledged_s = self._call(message)
        return acknowledged_s

    def _call(self, message: Request):
        # ALL_OFF goes out under the same lock as the failed command, before a heartbeat
        # could find the link broken and leave the LEDs to the firmware's watchdog.
        try:
            return self.link.request(message, fallback=AllOff())
        except HardwareError:
            self._levels = None  # the command's, and the fallback's, fate are unknown
            raise

    def _best_effort_off(self) -> None:
        try:
            self.link.request(AllOff())
            self._all_acknowledged_off()
        except HardwareError as exc:
            self._levels = None
            # Nothing more to do from here: the firmware's watchdog switches them off.
            log.warning("could not switch the LEDs off: %s", exc.detail)


def _describe_status(status: Status) -> dict[str, Any]:
    return {
        "faults": status.faults(),
        "temperature_c": status.temperature_c,
        "lit": [index + 1 for index in range(MAX_LEDS) if status.lit_mask >> index & 1],
        "uptime_ms": status.uptime_ms,
    }
