"""Hardware interfaces and their backends (simulated, serial, HID, V4L2)."""
