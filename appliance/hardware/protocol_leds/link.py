"""The link layer: sequence numbers, acknowledgements, retries, heartbeat, reconnection.

Shared by every transport. One lock serialises exchanges, so a request and a heartbeat
never interleave on the wire; a keeper thread sends heartbeats while the link is up and
reconnects with exponential back-off while it is down.
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import random
import threading
import time

from firmware_protocol import (
    DELIMITER,
    PROTOCOL_MAJOR,
    PROTOCOL_MINOR,
    Ack,
    Alive,
    AllOff,
    ErrorCode,
    GetInfo,
    Heartbeat,
    Info,
    MalformedMessage,
    Nack,
    StreamDecoder,
    decode_reply,
    encode_message,
)
from firmware_protocol.constants import HEARTBEAT_PERIOD_MS, HOST_ACK_TIMEOUT_MS, HOST_RETRIES
from firmware_protocol.framing import DROP_REASONS
from firmware_protocol.messages import Request

from appliance.errors import (
    ControllerProtocolError,
    ControllerRefused,
    ControllerTimeout,
    ControllerUnavailable,
    HardwareError,
)
from appliance.hardware.protocol_leds.transport import Transport, TransportLost

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class LinkSettings:
    """Timing of the link, seconds (PROTOCOL.md section 6 gives the defaults' reasons)."""

    ack_timeout_s: float = HOST_ACK_TIMEOUT_MS / 1000
    retries: int = HOST_RETRIES
    heartbeat_s: float = HEARTBEAT_PERIOD_MS / 1000
    reconnect_initial_s: float = 0.1
    reconnect_max_s: float = 2.0


class LinkState(str, enum.Enum):
    """``up``: handshaken; ``down``: just lost; ``reconnecting``: reopening with back-off."""

    CLOSED = "closed"
    UP = "up"
    DOWN = "down"
    RECONNECTING = "reconnecting"


@dataclasses.dataclass
class LinkCounters:
    """Events since the link was created; frame drops come from the stream decoder."""

    requests: int = 0
    retries: int = 0
    timeouts: int = 0
    nacks: int = 0
    stale_replies: int = 0
    malformed_replies: int = 0
    reconnects: int = 0
    reboots: int = 0


class ControllerLink:
    """Request/acknowledge exchanges with one controller over a ``Transport``."""

    def __init__(self, transport: Transport, settings: LinkSettings = LinkSettings(), *,
                 expected_led_count: int | None = None) -> None:
        self.transport = transport
        self.settings = settings
        # Every handshake refuses a controller with fewer LEDs (the first, and each after a
        # reconnection or a reboot: another controller may be on the port by then).
        self.expected_led_count = expected_led_count
        self.state = LinkState.CLOSED
        self.info: Info | None = None
        self.last_error: str | None = None
        self.counters = LinkCounters()
        self._decoder = StreamDecoder()
        # A random start makes it unlikely that a new host process's first requests repeat,
        # byte for byte, the last request of a previous one, which the firmware would take
        # for a retry and not execute.
        self._seq = random.randrange(256)
        self._last_sent_s = 0.0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._keeper: threading.Thread | None = None

    # Public API --------------------------------------------------------------------------

    def open(self) -> Info:
        """Connect, handshake and start heartbeats; raises ``ControllerUnavailable``.

        Opening a link that is open already reconnects it with one keeper thread: the
        previous keeper is stopped first, or every retried open would leave one behind.
        """
        self._stop_keeper()
        with self._lock:
            self._stop.clear()
            try:
                self._connect()
            except HardwareError as exc:
                self.transport.close()
                self.state = LinkState.CLOSED
                self.last_error = exc.detail
                raise
        self._keeper = threading.Thread(target=self._keep, name="led-link", daemon=True)
        self._keeper.start()
        assert self.info is not None
        return self.info

    def close(self) -> None:
        """Stop heartbeats and release the transport."""
        self._stop_keeper()
        with self._lock:
            self.transport.close()
            self.state = LinkState.CLOSED

    def _stop_keeper(self) -> None:
        self._stop.set()
        if self._keeper is not None:
            self._keeper.join()
            self._keeper = None

    def request(self, message: Request, *, fallback: Request | None = None) -> tuple[Ack, float]:
        """Send ``message`` and return its ACK with the instant it arrived.

        If it fails and ``fallback`` is given, ``fallback`` is sent at once (best effort,
        before any heartbeat can take the link) and the original error raised.

        Raises ``ControllerTimeout`` (no reply after the retries),
        ``ControllerRefused`` (NACK), ``ControllerUnavailable`` (link down or lost),
        ``ControllerProtocolError`` (malformed reply).
        """
        with self._lock:
            try:
                return self._request_locked(message)
            except HardwareError:
                if fallback is not None and self.state is LinkState.UP:
                    try:
                        self._exchange(fallback)
                    except HardwareError as exc:
                        log.warning("%s after a failure failed too: %s", fallback.COMMAND.name, exc.detail)
                raise

    def _request_locked(self, message: Request) -> tuple[Ack, float]:
        if self.state is not LinkState.UP:
            detail = f": {self.last_error}" if self.last_error else ""
            raise ControllerUnavailable(f"LED controller link is {self.state.value}{detail}")
        try:
            return self._exchange(message)
        except ControllerRefused as exc:
            if exc.extra.get("code") != ErrorCode.NO_SESSION:
                raise
            # The controller rebooted and forgot the session: handshake, then once more.
            self._note_reboot("it answered NO_SESSION")
            return self._exchange(message)

    def snapshot(self) -> dict:
        """State, identity and counters for status reports (no I/O)."""
        counters = dataclasses.asdict(self.counters)
        counters.update({f"{reason}_drops": self._decoder.drops[reason] for reason in DROP_REASONS})
        return {"link": self.state.value, "last_error": self.last_error, "counters": counters}

    # Exchanges (lock held) ------------------------------------------------------------

    def _connect(self) -> None:
        self._transport_call(self.transport.open)
        self._transport_call(self.transport.discard_input)
        self._decoder.reset()
        self._handshake()
        self.state = LinkState.UP

    def _handshake(self) -> None:
        ack, _ = self._exchange(GetInfo(PROTOCOL_MAJOR, PROTOCOL_MINOR))
        info = self.parse_data(Info, ack, "GET_INFO")
        if info.protocol_major != PROTOCOL_MAJOR:
            raise ControllerUnavailable(
                f"the LED controller on {self.transport.description} (serial {info.serial_number}, firmware "
                f"{info.firmware}) speaks protocol {info.protocol_major}.{info.protocol_minor}, this appliance "
                f"speaks {PROTOCOL_MAJOR}.{PROTOCOL_MINOR}: update the firmware or the appliance so the major "
                "versions match"
            )
        if self.expected_led_count is not None and info.led_count < self.expected_led_count:
            raise ControllerUnavailable(
                f"the LED controller on {self.transport.description} drives {info.led_count} LEDs; "
                f"the rig configuration expects {self.expected_led_count}"
            )
        self.info = info

    def _exchange(self, message: Request) -> tuple[Ack, float]:
        self.counters.requests += 1
        self._seq = (self._seq + 1) & 0xFF
        seq = self._seq
        # The leading delimiter ends any noise already on the line before our frame.
        wire = DELIMITER + encode_message(seq, message)
        name = message.COMMAND.name
        attempts = self.settings.retries + 1
        for attempt in range(attempts):
            if attempt:
                self.counters.retries += 1
            self._transport_call(self.transport.write, wire)
            self._last_sent_s = time.monotonic()
            reply = self._await_reply(seq, message.COMMAND, name)
            if reply is not None:
                break
        else:
            self.counters.timeouts += 1
            raise ControllerTimeout(
                f"{name} (seq {seq}) not acknowledged by the LED controller on {self.transport.description} "
                f"after {attempts} attempts of {self.settings.ack_timeout_s * 1000:.0f} ms"
            )
        arrived_s = time.monotonic()
        if isinstance(reply, Nack):
            self.counters.nacks += 1
            raise ControllerRefused(f"LED controller: {reply.describe()}", code=reply.code)
        return reply, arrived_s

    def _await_reply(self, seq: int, command: int, name: str) -> Ack | Nack | None:
        deadline = time.monotonic() + self.settings.ack_timeout_s
        while (remaining := deadline - time.monotonic()) > 0:
            for frame in self._decoder.feed(self._transport_call(self.transport.read, remaining)):
                try:
                    reply = decode_reply(frame)
                except MalformedMessage as exc:
                    self.counters.malformed_replies += 1
                    if frame.seq == seq:
                        raise ControllerProtocolError(f"malformed reply to {name} (seq {seq}): {exc}") from None
                    continue
                if frame.seq != seq or reply.command != command:
                    # A late reply to an earlier request, or to one from before a reboot.
                    self.counters.stale_replies += 1
                    continue
                return reply
        return None

    def parse_data(self, data_type, ack: Ack, name: str):
        """Decode the data of ``ack`` as ``data_type``; malformed data is a ``ControllerProtocolError``."""
        try:
            return data_type.from_bytes(ack.data)
        except MalformedMessage as exc:
            self.counters.malformed_replies += 1
            raise ControllerProtocolError(f"malformed ACK data of {name}: {exc}") from None

    def _transport_call(self, function, *args):
        try:
            return function(*args)
        except TransportLost as exc:
            self._lose(str(exc))
            raise ControllerUnavailable(str(exc)) from None

    def _lose(self, reason: str) -> None:
        if self.state is LinkState.UP:
            log.warning("LED controller link down: %s", reason)
            self._blind_all_off()
        self.state = LinkState.DOWN
        self.last_error = reason
        self.transport.close()

    def _blind_all_off(self) -> None:
        """ALL_OFF written without waiting for a reply. A controller whose replies stopped
        may still hear the host (a broken reply line), and then the reconnection attempts'
        frames keep its watchdog from ever switching the LEDs off."""
        self._seq = (self._seq + 1) & 0xFF
        try:
            self.transport.write(DELIMITER + encode_message(self._seq, AllOff()))
        except (TransportLost, OSError):
            pass  # the line is gone too: the watchdog switches them off

    def _note_reboot(self, evidence: str) -> None:
        self.counters.reboots += 1
        log.warning("LED controller on %s rebooted (%s); handshaking again", self.transport.description, evidence)
        self._handshake()

    # Keeper thread ----------------------------------------------------------------------

    def _keep(self) -> None:
        backoff_s = self.settings.reconnect_initial_s
        delay_s = self.settings.heartbeat_s
        while not self._stop.wait(delay_s):
            with self._lock:
                if self._stop.is_set():
                    break
                if self.state is LinkState.UP:
                    idle_s = time.monotonic() - self._last_sent_s
                    if idle_s >= self.settings.heartbeat_s:
                        self._beat()
                        idle_s = 0.0
                    delay_s = max(0.001, self.settings.heartbeat_s - idle_s)
                    backoff_s = self.settings.reconnect_initial_s
                elif self._reconnect():
                    delay_s = self.settings.heartbeat_s
                else:
                    delay_s = backoff_s
                    backoff_s = min(2 * backoff_s, self.settings.reconnect_max_s)

    def _beat(self) -> None:
        try:
            try:
                ack, _ = self._exchange(Heartbeat())
            except ControllerRefused as exc:
                if exc.extra.get("code") != ErrorCode.NO_SESSION:
                    self.last_error = exc.detail  # It answered, so the link itself is fine.
                    return
                self._note_reboot("it answered NO_SESSION")
                return
            alive = self.parse_data(Alive, ack, "HEARTBEAT")
            if self.info is not None and alive.boot_id != self.info.boot_id:
                self._note_reboot(f"boot id changed from {self.info.boot_id:#010x} to {alive.boot_id:#010x}")
        except HardwareError as exc:
            # A controller that stops answering is reset by reopening it, as after an unplug.
            if self.state is LinkState.UP:
                self._lose(exc.detail)

    def _reconnect(self) -> bool:
        self.state = LinkState.RECONNECTING
        try:
            self._connect()
        except HardwareError as exc:
            self.transport.close()
            self.state = LinkState.RECONNECTING
            self.last_error = exc.detail
            return False
        self.counters.reconnects += 1
        log.info("LED controller on %s reconnected", self.transport.description)
        return True
