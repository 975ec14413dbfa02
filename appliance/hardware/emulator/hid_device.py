"""The emulated controller as a HID device with the method names of hidapi's ``device``.

``FakeHidApi`` stands in for the ``hidraw``/``hid`` module (``device()`` and
``enumerate()``), so the real HID transport runs unchanged against it. Reports carry
the protocol byte stream in fixed-size chunks padded with 0x00, as PROTOCOL.md says.
"""

from __future__ import annotations

import threading
import time

from appliance.hardware.emulator.endpoint import FaultPlan, FirmwareEndpoint
from appliance.hardware.emulator.firmware import EmulatedFirmware, FirmwareIdentity


class FakeHidDevice:
    """One emulated controller on a fake USB bus.

    Parameters
    ----------
    vendor_id, product_id : int
        USB ids it enumerates with.
    identity : FirmwareIdentity, optional
        INFO contents; its serial number is also the USB serial number string.
    report_id : int
        Report id of its reports; 0 means unnumbered (hidapi still wants the 0 written
        first, and reads return the data alone).
    report_size : int
        Data bytes per report, report id excluded.
    """

    def __init__(self, vendor_id: int = 0x1209, product_id: int = 0x4C44, *,
                 identity: FirmwareIdentity | None = None, faults: FaultPlan | None = None,
                 watchdog_s: float = 1.0, report_id: int = 0, report_size: int = 64) -> None:
        self.vendor_id, self.product_id = vendor_id, product_id
        self.report_id, self.report_size = report_id, report_size
        self.endpoint = FirmwareEndpoint(EmulatedFirmware(identity, watchdog_s=watchdog_s, now_s=time.monotonic()),
                                         faults)
        self.path = f"fake-hid-{vendor_id:04x}:{product_id:04x}".encode()
        self.plugged = True
        self.opened = False
        # Bumped at each unplug: handles opened before it stay dead, as with real hidapi.
        self.generation = 0
        self._pending = bytearray()
        self._due: list[tuple[float, bytes]] = []
        self._arrived = threading.Condition()

    @property
    def serial_number(self) -> str:
        return self.endpoint.firmware.identity.serial_number

    @property
    def faults(self) -> FaultPlan:
        return self.endpoint.faults

    def lit(self) -> dict[int, int]:
        return self.endpoint.lit()

    def unplug(self) -> None:
        with self._arrived:
            self.plugged = self.opened = False
            self.generation += 1
            self._pending.clear()
            self._due.clear()
            self._arrived.notify_all()

    def replug(self) -> None:
        self.endpoint.reboot(time.monotonic())
        self.plugged = True

    def enumeration_entry(self) -> dict:
        return {
            "path": self.path, "vendor_id": self.vendor_id, "product_id": self.product_id,
            "serial_number": self.serial_number, "release_number": 0x0100,
            "manufacturer_string": "Emulated", "product_string": "LED ring controller",
            "usage_page": 0xFF00, "usage": 1, "interface_number": 0,
        }

    # Called through FakeHidHandle -------------------------------------------------------

    def _write(self, report: bytes) -> int:
        self._require_plugged()
        if len(report) != self.report_size + 1 or report[0] != self.report_id:
            raise OSError(f"report must be {self.report_size + 1} bytes with report id {self.report_id}")
        now = time.monotonic()
        with self._arrived:
            self._due.extend(self.endpoint.receive(bytes(report[1:]), now))
            self._arrived.notify_all()
        return len(report)

    def _read(self, max_length: int, timeout_ms: int | None) -> list[int]:
        deadline = None if timeout_ms is None else time.monotonic() + timeout_ms / 1000
        with self._arrived:
            while True:
                self._require_plugged()
                now = time.monotonic()
                self.endpoint.tick(now)
                while self._due and self._due[0][0] <= now:
                    self._pending += self._due.pop(0)[1]
                if self._pending:
                    return self._report(max_length)
                wake = [t for t in (deadline, self._due[0][0] if self._due else None) if t is not None]
                if deadline is not None and now >= deadline:
                    return []
                self._arrived.wait(None if not wake else max(0.0, min(wake) - now))

    def _report(self, max_length: int) -> list[int]:
        chunk = bytes(self._pending[: self.report_size])
        del self._pending[: self.report_size]
        data = chunk.ljust(self.report_size, b"\x00")
        if self.report_id:
            data = bytes((self.report_id,)) + data
        return list(data[:max_length])

    def _require_plugged(self) -> None:
        if not self.plugged:
            raise OSError("read error: device disconnected")


class FakeHidHandle:
    """What ``FakeHidApi.device()`` returns: hidapi's ``device`` methods over a fake bus."""

    def __init__(self, api: "FakeHidApi") -> None:
        self._api = api
        self._device: FakeHidDevice | None = None
        self._generation = -1
        self._nonblocking = False

    def open(self, vendor_id: int = 0, product_id: int = 0, serial_number: str | None = None) -> None:
        for device in self._api.devices:
            if (device.plugged and device.vendor_id == vendor_id and device.product_id == product_id
                    and serial_number in (None, device.serial_number)):
                self._attach(device)
                return
        raise OSError("open failed")

    def set_nonblocking(self, v: int | bool) -> int:
        self._nonblocking = bool(v)
        return 0

    def write(self, buff) -> int:
        return self._require_open()._write(bytes(buff))

    def read(self, max_length: int, timeout_ms: int = 0) -> list[int]:
        # hidapi: timeout 0 means "block" unless non-blocking mode is set.
        timeout = 0 if self._nonblocking else (timeout_ms or None)
        return self._require_open()._read(max_length, timeout)

    def close(self) -> None:
        if self._device is not None:
            self._device.opened = False
        self._device = None

    def _attach(self, device: FakeHidDevice) -> None:
        device.opened = True
        self._device = device
        self._generation = device.generation

    def _require_open(self) -> FakeHidDevice:
        if self._device is None:
            raise ValueError("not open")
        if not self._device.plugged or self._generation != self._device.generation:
            raise OSError("read error: device disconnected")
        return self._device


class FakeHidApi:
    """A stand-in for the ``hidraw``/``hid`` module: ``device()`` and ``enumerate()``."""

    def __init__(self, *devices: FakeHidDevice) -> None:
        self.devices = list(devices)

    def device(self) -> FakeHidHandle:
        return FakeHidHandle(self)

    def enumerate(self, vendor_id: int = 0, product_id: int = 0) -> list[dict]:
        return [
            device.enumeration_entry() for device in self.devices
            if device.plugged and vendor_id in (0, device.vendor_id) and product_id in (0, device.product_id)
        ]
