"""A firmware emulator for the LED controller: the test peer of the real host code.

``EmulatedFirmware`` is the protocol state machine; ``FirmwareEndpoint`` adds the
stream decoder and fault injection; ``PtyFirmwareEmulator`` serves it on a
pseudo-terminal and ``FakeHidApi`` as a HID device with hidapi's method names.
"""

from appliance.hardware.emulator.endpoint import FaultPlan, FirmwareEndpoint
from appliance.hardware.emulator.firmware import EmulatedFirmware, FirmwareIdentity
from appliance.hardware.emulator.hid_device import FakeHidApi, FakeHidDevice
from appliance.hardware.emulator.pty_port import PtyFirmwareEmulator

__all__ = ["FaultPlan", "FirmwareEndpoint", "EmulatedFirmware", "FirmwareIdentity", "FakeHidApi", "FakeHidDevice",
           "PtyFirmwareEmulator"]
