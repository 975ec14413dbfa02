"""LED controllers that speak the firmware protocol (``firmware_protocol/PROTOCOL.md``).

Layers, each in its own module, as in Klipper's host code: ``transport`` (bytes over a
serial port or HID reports), ``link`` (sequence numbers, acknowledgements, retries,
heartbeat, reconnection; shared by every transport) and ``controller`` (the
``LedController`` API). The codec itself is the separate ``firmware_protocol`` package.
"""

from appliance.hardware.protocol_leds.controller import ProtocolLedController
from appliance.hardware.protocol_leds.hid_transport import HidTransport
from appliance.hardware.protocol_leds.link import ControllerLink, LinkSettings, LinkState
from appliance.hardware.protocol_leds.serial_transport import SerialTransport
from appliance.hardware.protocol_leds.transport import Transport, TransportLost

__all__ = ["ProtocolLedController", "HidTransport", "ControllerLink", "LinkSettings", "LinkState", "SerialTransport",
           "Transport", "TransportLost"]
