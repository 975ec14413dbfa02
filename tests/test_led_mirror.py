"""MirroringLedController reports acknowledged changes, and all-off after any failure."""

from __future__ import annotations

import pytest

from appliance.errors import ControllerTimeout
from appliance.hardware.interfaces import LedController
from appliance.hardware.mirror import MirroringLedController


class ScriptedLeds(LedController):
    name = "scripted"

    def __init__(self) -> None:
        self.calls: list[tuple] = []
        self.fail_next = False

    @property
    def led_count(self) -> int:
        return 7

    def _record(self, *call) -> float:
        if self.fail_next:
            self.fail_next = False
            raise ControllerTimeout("no ack")
        self.calls.append(call)
        return 42.0

    def open(self) -> None:
        self._record("open")

    def close(self) -> None:
        self._record("close")

    def set_led(self, led: int, level: float) -> float:
        return self._record("set_led", led, level)

    def all_off(self) -> float:
        return self._record("all_off")

    def status(self):
        return {"link": "up", "counters": {"retries": 3}}


@pytest.fixture
def mirrored():
    inner, changes = ScriptedLeds(), []
    return inner, changes, MirroringLedController(inner, lambda led, level: changes.append((led, level)))


def test_changes_are_forwarded_then_reported(mirrored) -> None:
    inner, changes, mirror = mirrored
    with mirror:
        assert mirror.set_led(3, 0.5) == 42.0
        assert mirror.all_off() == 42.0
    assert inner.calls == [("open",), ("set_led", 3, 0.5), ("all_off",), ("close",)]
    assert changes == [(None, 0), (3, 0.5), (None, 0), (None, 0)]


def test_an_unacknowledged_change_is_not_reported_as_lit(mirrored) -> None:
    inner, changes, mirror = mirrored
    inner.fail_next = True
    with pytest.raises(ControllerTimeout):
        mirror.set_led(2, 1.0)
    # A controller's error path ends with its LEDs off, so the mirror says so too.
    assert changes == [(None, 0)]


def test_identity_and_status_are_the_inner_controllers(mirrored) -> None:
    _, _, mirror = mirrored
    assert mirror.name == "scripted" and mirror.led_count == 7
    assert mirror.status() == {"link": "up", "counters": {"retries": 3}}
    assert mirror.info() == {"backend": "scripted", "led_count": 7}
