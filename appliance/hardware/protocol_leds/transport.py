"""The transport layer: moving protocol bytes to and from a device, nothing more.

A transport knows nothing of frames, sequence numbers or retries (that is the link's
job); serial ports and HID reports differ only here.
"""

from __future__ import annotations

import abc


class TransportLost(OSError):
    """The device cannot be opened, or went away (unplugged, reset, port closed)."""


class Transport(abc.ABC):
    """A byte pipe to one LED controller."""

    description: str = "transport"

    @abc.abstractmethod
    def open(self) -> None:
        """Open the device; raises ``TransportLost`` saying why it cannot."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the device; safe to call when not open."""

    @abc.abstractmethod
    def write(self, data: bytes) -> None:
        """Send all of ``data``; raises ``TransportLost``."""

    @abc.abstractmethod
    def read(self, timeout_s: float) -> bytes:
        """Whatever bytes arrive within ``timeout_s`` (empty on timeout); raises ``TransportLost``."""

    @abc.abstractmethod
    def discard_input(self) -> None:
        """Throw away bytes already received (stale replies from a previous session)."""
