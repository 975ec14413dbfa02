"""Which serial ports and HID devices this machine can see, for ``appliance leds list``."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from serial.tools import list_ports

from appliance.hardware.protocol_leds.hid_transport import default_hid_api

BY_ID = Path("/dev/serial/by-id")


def list_serial_ports(by_id: Path = BY_ID) -> list[dict[str, Any]]:
    """Serial ports with their stable ``/dev/serial/by-id`` links where udev made one."""
    links: dict[str, str] = {}
    if by_id.is_dir():
        for link in sorted(by_id.iterdir()):
            links[os.path.realpath(link)] = str(link)
    return [
        {"device": port.device, "by_id": links.get(os.path.realpath(port.device)), "description": port.description,
         "hwid": port.hwid}
        for port in sorted(list_ports.comports(), key=lambda port: port.device)
    ]


def list_hid_devices(hid_api: Any = None) -> list[dict[str, Any]]:
    """HID devices as hidapi enumerates them (every device, not only LED controllers)."""
    api = hid_api or default_hid_api()
    return [
        {"vid": entry["vendor_id"], "pid": entry["product_id"], "serial": entry.get("serial_number") or None,
         "product": entry.get("product_string") or "", "manufacturer": entry.get("manufacturer_string") or "",
         "path": entry["path"].decode(errors="replace") if isinstance(entry["path"], bytes) else str(entry["path"])}
        for entry in api.enumerate()
    ]
