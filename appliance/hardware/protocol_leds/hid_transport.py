"""USB HID transport through hidapi: the byte stream cut into fixed-size reports."""

from __future__ import annotations

import sys
import time
from types import ModuleType
from typing import Any

from appliance.hardware.protocol_leds.transport import Transport, TransportLost

# Stale input is discarded for at most this long before a handshake.
DISCARD_MAX_S = 0.1


def default_hid_api() -> ModuleType:
    """The hidapi module to use: on Linux the hidraw-backed one, which needs no driver detaching."""
    if sys.platform.startswith("linux"):
        import hidraw

        return hidraw
    import hid

    return hid


class HidTransport(Transport):
    """Protocol bytes in HID reports (first byte the report id, data padded with 0x00).

    Parameters
    ----------
    vid, pid : int
        USB vendor and product id.
    serial : str, optional
        USB serial number string, to pick one of several identical controllers.
    report_id : int
        0 for a device with unnumbered reports.
    report_size : int
        Data bytes per report, report id excluded.
    hid_api : module, optional
        Something with hidapi's ``device()`` and ``enumerate()``; the real module by default.
    """

    def __init__(self, vid: int, pid: int, serial: str | None = None, *, report_id: int = 0,
                 report_size: int = 64, hid_api: Any = None) -> None:
        self.vid, self.pid, self.serial = vid, pid, serial
        self.report_id, self.report_size = report_id, report_size
        self._api = hid_api
        self._device: Any = None
        self.description = f"HID device {vid:04x}:{pid:04x}" + (f" serial {serial}" if serial else "")

    def open(self) -> None:
        self.close()
        api = self._api or default_hid_api()
        device = api.device()
        try:
            device.open(self.vid, self.pid, self.serial)
            device.set_nonblocking(False)
        except (OSError, ValueError) as exc:
            seen = ", ".join(
                f"{entry['vendor_id']:04x}:{entry['product_id']:04x} serial {entry.get('serial_number') or '?'}"
                for entry in api.enumerate()
            ) or "none"
            raise TransportLost(f"cannot open {self.description}: {exc} (HID devices seen: {seen})") from None
        self._device = device

    def close(self) -> None:
        device, self._device = self._device, None
        if device is not None:
            try:
                device.close()
            except (OSError, ValueError):
                pass  # A vanished device may fail to close; the handle is gone either way.

    def write(self, data: bytes) -> None:
        device = self._require_open()
        for start in range(0, len(data), self.report_size):
            report = bytes((self.report_id,)) + data[start : start + self.report_size].ljust(self.report_size, b"\x00")
            try:
                written = device.write(report)
            except (OSError, ValueError) as exc:
                raise TransportLost(f"{self.description}: {exc}") from None
            if written < 0:
                raise TransportLost(f"{self.description}: write failed")

    def read(self, timeout_s: float) -> bytes:
        device = self._require_open()
        # hidapi treats a timeout of 0 as "block forever"; wait at least a millisecond.
        timeout_ms = max(1, round(timeout_s * 1000))
        try:
            report = bytes(device.read(self.report_size + 1, timeout_ms))
        except (OSError, ValueError) as exc:
            raise TransportLost(f"{self.description}: {exc}") from None
        if self.report_id and report:
            if report[0] != self.report_id:
                return b""  # Another report of the same device, not ours.
            report = report[1:]
        return report

    def discard_input(self) -> None:
        # What a previous session left is a few reports; a device that keeps sending is not
        # waited out here (its noise is dropped by the handshake, which then times out).
        deadline = time.monotonic() + DISCARD_MAX_S
        while self.read(0.001) and time.monotonic() < deadline:
            pass

    def _require_open(self) -> Any:
        if self._device is None:
            raise TransportLost(f"{self.description} is not open")
        return self._device
