"""The emulated controller behind a pseudo-terminal, served from a thread.

The host opens the pseudo-terminal's slave like any serial port. ``link_path``, when
given, is kept pointing at the current slave, the way ``/dev/serial/by-id/...`` follows
a real device across replugs; unplugging closes the pseudo-terminal (the host's reads
and writes fail) and removes the link until ``replug``.
"""

from __future__ import annotations

import heapq
import os
import queue
import select
import threading
import time
import tty
from pathlib import Path

from appliance.hardware.emulator.endpoint import FaultPlan, FirmwareEndpoint
from appliance.hardware.emulator.firmware import EmulatedFirmware, FirmwareIdentity

POLL_S = 0.005
"""Longest the I/O thread sleeps: bounds the watchdog's lateness and stop latency."""


class PtyFirmwareEmulator:
    """Serve an ``EmulatedFirmware`` on a new pseudo-terminal.

    Parameters
    ----------
    identity : FirmwareIdentity, optional
        INFO contents (LED count, serial number, versions).
    faults : FaultPlan, optional
        Reply faults; also reachable as ``self.faults`` to change mid-test.
    watchdog_s : float
        LED-off deadline of the emulated firmware, seconds.
    link_path : path, optional
        Symbolic link to maintain to the current pseudo-terminal.

    Use as a context manager, or call ``start`` and ``stop``.
    """

    def __init__(self, identity: FirmwareIdentity | None = None, *, faults: FaultPlan | None = None,
                 watchdog_s: float = 1.0, link_path: str | os.PathLike[str] | None = None) -> None:
        self.endpoint = FirmwareEndpoint(EmulatedFirmware(identity, watchdog_s=watchdog_s, now_s=time.monotonic()),
                                         faults)
        self.link_path = Path(link_path) if link_path is not None else None
        self._fds: tuple[int, int] | None = None
        self._outgoing: list[tuple[float, int, bytes]] = []
        self._order = 0
        # Unplug requests (an Event to set once closed) and bytes to inject, for the I/O thread.
        self._requests: queue.SimpleQueue[threading.Event | bytes] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="led-emulator", daemon=True)
        self.path = ""

    # Life cycle -------------------------------------------------------------------------

    def start(self) -> "PtyFirmwareEmulator":
        self._plug()
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        else:
            self._close_pty()

    def __enter__(self) -> "PtyFirmwareEmulator":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # What tests look at and do ----------------------------------------------------------

    @property
    def firmware(self) -> EmulatedFirmware:
        return self.endpoint.firmware

    @property
    def faults(self) -> FaultPlan:
        return self.endpoint.faults

    @property
    def port(self) -> str:
        """What a host should open: the link if there is one, else the slave's path."""
        return str(self.link_path) if self.link_path is not None else self.path

    def lit(self) -> dict[int, int]:
        """LEDs that are on, ``{led_1based: wire_level}``."""
        return self.endpoint.lit()

    def inject(self, data: bytes) -> None:
        """Send raw bytes to the host now: line noise, or a reply left from an old session."""
        self._requests.put(data)

    def reboot(self) -> None:
        """Reset the firmware mid-session; the port stays open."""
        self.endpoint.reboot(time.monotonic())

    def unplug(self) -> None:
        """Close the pseudo-terminal, as pulling the USB cable would."""
        if self._thread.is_alive():
            # The I/O thread closes the descriptors itself, between two uses of them:
            # closed under it, their numbers could be reused by the host's next open().
            done = threading.Event()
            self._requests.put(done)
            done.wait()
        else:
            self._close_pty()

    def replug(self) -> None:
        """A new pseudo-terminal; the firmware boots afresh, as a bus-powered board does."""
        self.unplug()
        self.endpoint.reboot(time.monotonic())
        self._plug()

    # Internals --------------------------------------------------------------------------

    def _plug(self) -> None:
        master, slave = os.openpty()
        # Raw mode: no echo, no line editing, no CR/LF translation of the binary stream.
        tty.setraw(slave)
        self._fds = (master, slave)
        self.path = os.ttyname(slave)
        if self.link_path is not None:
            temporary = self.link_path.with_name(self.link_path.name + ".new")
            temporary.unlink(missing_ok=True)
            temporary.symlink_to(self.path)
            os.replace(temporary, self.link_path)

    def _close_pty(self) -> None:
        if self._fds is not None:
            for fd in self._fds:
                os.close(fd)
            self._fds = None
            self._outgoing.clear()
        if self.link_path is not None:
            self.link_path.unlink(missing_ok=True)

    def _serve(self) -> None:
        while not self._stop.is_set():
            while not self._requests.empty():
                self._handle_request(self._requests.get())
            if self._fds is None:
                self._stop.wait(POLL_S)
                continue
            try:
                self._serve_once(self._fds[0])
            except OSError:
                # The host hung up in a way the pty reports as an error; keep serving.
                self._stop.wait(POLL_S)
        self._close_pty()
        while not self._requests.empty():
            request = self._requests.get()
            if isinstance(request, threading.Event):
                request.set()

    def _handle_request(self, request: threading.Event | bytes) -> None:
        # Requests from other threads, run here so that only this thread touches the fds.
        if isinstance(request, threading.Event):
            self._close_pty()
            request.set()
        elif self._fds is not None:
            heapq.heappush(self._outgoing, (time.monotonic(), self._order, request))
            self._order += 1

    def _serve_once(self, master: int) -> None:
        now = time.monotonic()
        wait = POLL_S if not self._outgoing else min(POLL_S, max(0.0, self._outgoing[0][0] - now))
        readable, _, _ = select.select([master], [], [], wait)
        if readable:
            data = os.read(master, 4096)
            for due, reply in self.endpoint.receive(data, time.monotonic()):
                heapq.heappush(self._outgoing, (due, self._order, reply))
                self._order += 1
        self.endpoint.tick(time.monotonic())
        self._send_due(master)

    def _send_due(self, master: int) -> None:
        now = time.monotonic()
        while self._outgoing and self._outgoing[0][0] <= now:
            _, _, data = heapq.heappop(self._outgoing)
            while data:
                data = data[os.write(master, data):]
