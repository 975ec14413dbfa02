"""Tell a listener what a real LED controller has lit, e.g. a simulated camera's world.

``MirroringLedController`` wraps any controller and reports each acknowledged change,
so that a simulated camera can render the finger under the LEDs that a real controller
switched on.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from appliance.errors import ApplianceError, HardwareError
from appliance.hardware.interfaces import LedController

LedChange = Callable[[int | None, float], None]
"""``on_change(led_1based, level)`` after a change; ``on_change(None, 0)`` for all off."""


class MirroringLedController(LedController):
    """Forward every call to ``inner``; report acknowledged changes to ``on_change``.

    Parameters
    ----------
    inner : LedController
        The controller that really drives the LEDs.
    on_change : callable
        Called with ``(led, level)`` after ``inner`` acknowledged ``set_led``, and with
        ``(None, 0)`` after ``all_off``, ``open`` and ``close`` and after any hardware
        error (every error path of a controller ends with its LEDs off).
    """

    def __init__(self, inner: LedController, on_change: LedChange) -> None:
        self.inner = inner
        self.on_change = on_change
        self.name = inner.name

    @property
    def led_count(self) -> int:
        return self.inner.led_count

    def open(self) -> None:
        self._mirror_off_on_error(self.inner.open)
        self.on_change(None, 0)

    def close(self) -> None:
        try:
            self.inner.close()
        finally:
            self.on_change(None, 0)

    def set_led(self, led: int, level: float) -> float:
        acknowledged_s = self._mirror_off_on_error(self.inner.set_led, led, level)
        self.on_change(led, level)
        return acknowledged_s

    def all_off(self) -> float:
        acknowledged_s = self._mirror_off_on_error(self.inner.all_off)
        self.on_change(None, 0)
        return acknowledged_s

    def info(self) -> dict[str, Any]:
        return self.inner.info()

    def status(self) -> dict[str, Any]:
        return self.inner.status()

    def link_problem(self) -> ApplianceError | None:
        return self.inner.link_problem()

    def generation(self) -> int:
        return self.inner.generation()

    def _mirror_off_on_error(self, method, *args):
        try:
            return method(*args)
        except HardwareError:
            self.on_change(None, 0)
            raise
