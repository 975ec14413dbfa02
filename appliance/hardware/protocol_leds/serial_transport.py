"""Serial transport (CDC-ACM, UART) through pyserial."""

from __future__ import annotations

import os

import serial

from appliance.hardware.protocol_leds.transport import Transport, TransportLost


def _reason(exc: Exception) -> str:
    # pyserial repeats the path and errno in its messages; the errno's text says it all.
    errno = getattr(exc, "errno", None)
    return os.strerror(errno) if isinstance(errno, int) else str(exc)


class SerialTransport(Transport):
    """Protocol bytes over a serial port.

    Parameters
    ----------
    port : str
        Device path (``/dev/ttyACM0``, or better the stable ``/dev/serial/by-id/...``
        link) or any pyserial URL (``loop://`` for tests).
    baud : int
        Baud rate; irrelevant for CDC-ACM but pyserial validates it.
    """

    def __init__(self, port: str, baud: int = 115200) -> None:
        self.port_name = port
        self.baud = baud
        self.description = f"serial port {port}"
        self._port: serial.SerialBase | None = None

    def open(self) -> None:
        self.close()
        try:
            port = serial.serial_for_url(self.port_name, baudrate=self.baud, timeout=0, do_not_open=True)
            if isinstance(port, serial.Serial):
                # A second process driving the same LEDs would corrupt both sessions.
                port.exclusive = True
            port.open()
        except (serial.SerialException, OSError, ValueError) as exc:
            raise TransportLost(f"cannot open {self.description}: {_reason(exc)}") from None
        self._port = port

    def close(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            try:
                port.close()
            except (serial.SerialException, OSError):
                pass  # Closing a port whose device vanished may fail; it is closed either way.

    def write(self, data: bytes) -> None:
        port = self._require_open()
        try:
            port.write(data)
        except (serial.SerialException, OSError) as exc:
            raise TransportLost(f"{self.description}: {exc}") from None

    def read(self, timeout_s: float) -> bytes:
        port = self._require_open()
        try:
            port.timeout = max(0.0, timeout_s)
            return port.read(port.in_waiting or 1)
        except (serial.SerialException, OSError) as exc:
            raise TransportLost(f"{self.description}: {exc}") from None

    def discard_input(self) -> None:
        port = self._require_open()
        try:
            port.reset_input_buffer()
        except (serial.SerialException, OSError) as exc:
            raise TransportLost(f"{self.description}: {exc}") from None

    def _require_open(self) -> serial.SerialBase:
        if self._port is None:
            raise TransportLost(f"{self.description} is not open")
        return self._port
