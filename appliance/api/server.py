"""uvicorn with systemd's life cycle: readiness, watchdog, SIGTERM, SIGHUP.

- ``READY=1`` once the socket listens and the hardware has been probed once (a missing
  device is a reported fault; the hardware thread keeps retrying).
- ``WATCHDOG=1`` every half ``WATCHDOG_USEC``, only while the hardware thread is alive;
  it is sent from uvicorn's tick on the event loop, so a stalled loop stops it too.
- SIGTERM/SIGINT: cancel the running capture at once, end the live streams, then shut the
  server down; the caller joins the hardware thread. Unlike stock uvicorn the signal is not re-raised
  afterwards, so the daemon can switch the LEDs off and exit 0.
- SIGHUP: reload what is safe to reload (see ``CaptureService.reload``) and the keys.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
import time
from collections.abc import Callable, Generator
from types import FrameType

import uvicorn

from appliance.config import AppConfig
from appliance.errors import ApplianceError
from appliance.service.capture_service import CaptureService
from appliance.service.keys import KeyRing
from appliance.service.sd_notify import Notifier

log = logging.getLogger("appliance.serve")


class CutShortResponses(logging.Filter):
    """uvicorn logs a response the application ended before its last byte as an ERROR, and
    at shutdown, connections still open once every request has ended too. The daemon ends
    responses so on purpose, having logged why (a stream's or a download's client reading
    too slowly, or the daemon stopping), and such a client's connection stays open until it
    reads or the process ends: WARNINGs, saying what they mean. Requests cancelled at
    shutdown (a count above 0) stay ERRORs."""

    RENAMED = {
        "ASGI callable returned without completing response.": "a response was cut short and its connection closed",
        "Cancel 0 running task(s), timeout graceful shutdown exceeded":
            "connections of clients that stopped reading were still open at shutdown; they close with the process",
    }

    def filter(self, record: logging.LogRecord) -> bool:
        renamed = self.RENAMED.get(record.getMessage())
        if renamed is not None:
            record.levelno, record.levelname = logging.WARNING, logging.getLevelName(logging.WARNING)
            record.msg, record.args = renamed, ()
        return True


class ApplianceServer(uvicorn.Server):
    def __init__(
        self,
        config: uvicorn.Config,
        *,
        service: CaptureService,
        keyring: KeyRing,
        notifier: Notifier,
        load_config: Callable[[], AppConfig],
        streams_end: asyncio.Event,
    ) -> None:
        super().__init__(config)
        uvicorn_log = logging.getLogger("uvicorn.error")
        if not any(isinstance(known, CutShortResponses) for known in uvicorn_log.filters):
            uvicorn_log.addFilter(CutShortResponses())
        self.streams_end = streams_end
        self.service = service
        self.keyring = keyring
        self.notifier = notifier
        self.load_config = load_config
        self.ready = False
        self._reload_requested = False
        self._next_watchdog_s = 0.0

    @contextlib.contextmanager
    def capture_signals(self) -> Generator[None, None, None]:
        handlers = {signal.SIGINT: self.handle_exit, signal.SIGTERM: self.handle_exit, signal.SIGHUP: self._on_hup}
        originals = {sig: signal.signal(sig, handler) for sig, handler in handlers.items()}
        try:
            yield
        finally:
            for sig, handler in originals.items():
                signal.signal(sig, handler)

    def handle_exit(self, sig: int, frame: FrameType | None) -> None:
        if not self.should_exit:
            log.info("%s: cancelling captures and shutting down", signal.Signals(sig).name)
            self.notifier.stopping()
            self.service.request_stop()
        super().handle_exit(sig, frame)

    async def shutdown(self, sockets=None) -> None:
        # Before uvicorn waits for the open responses: the endless ones end now, cleanly.
        self.streams_end.set()
        await super().shutdown(sockets)

    def _on_hup(self, sig: int, frame: FrameType | None) -> None:
        self._reload_requested = True  # handled on the next tick, outside the signal handler

    def reload(self) -> None:
        try:
            config = self.load_config()
            self.keyring.reload()
        except ApplianceError as exc:
            log.error("SIGHUP: configuration not reloaded, keeping the running one: %s", exc.detail)
            return
        needs_restart = self.service.reload(config)
        log.info("SIGHUP: reloaded capture, pipeline, retention and daemon settings and the API keys")
        if needs_restart:
            log.warning("SIGHUP: changes to %s take effect only after a restart", ", ".join(needs_restart))

    async def on_tick(self, counter: int) -> bool:
        if self._reload_requested:
            self._reload_requested = False
            self.reload()
        if not self.ready and self.started and self.service.probed.is_set():
            self.ready = True
            self.notifier.ready(f"serving; rig {self.service.rig_state}")
            log.info("ready: API listening, rig %s", self.service.rig_state)
        interval = self.notifier.watchdog_interval_s
        now = time.monotonic()
        if interval and now >= self._next_watchdog_s and self.service.hardware_alive:
            self._next_watchdog_s = now + interval
            self.notifier.watchdog()
        return await super().on_tick(counter)
