"""A scripted stand-in for ``cv2.VideoCapture``, for the camera's property logic.

Each ``read()`` performs the next step of a script: deliver a frame with a buffer
timestamp, fail as an unplugged device does, raise, or block until released. ``set()``
can be refused per property and ``get()`` can report another value than was set, the
two ways real drivers refuse a control.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable, Iterable

import cv2
import numpy as np

# Longest a Block step waits for its release, so a failing test cannot hang the run.
BLOCK_LIMIT_S = 5.0


@dataclasses.dataclass
class Shot:
    """Deliver ``image``; ``pos_msec`` is fixed or computed from ``time.monotonic()`` at read time."""

    image: np.ndarray | None
    pos_msec: float | Callable[[float], float] = 0.0

    def perform(self, capture: "FakeVideoCapture") -> tuple[bool, np.ndarray | None]:
        stamp = self.pos_msec(time.monotonic()) if callable(self.pos_msec) else self.pos_msec
        capture.pos_msec = stamp
        return True, self.image


@dataclasses.dataclass
class Unplug:
    """``read()`` fails, as OpenCV reports a device that went away."""

    def perform(self, capture: "FakeVideoCapture") -> tuple[bool, None]:
        return False, None


@dataclasses.dataclass
class Raise:
    error: Exception

    def perform(self, capture: "FakeVideoCapture") -> tuple[bool, None]:
        raise self.error


@dataclasses.dataclass
class Block:
    """Block until ``release`` is set (a stalled camera), then perform ``then``."""

    release: threading.Event
    then: Shot | Unplug

    def perform(self, capture: "FakeVideoCapture") -> tuple[bool, np.ndarray | None]:
        self.release.wait(BLOCK_LIMIT_S)
        return self.then.perform(capture)


def stamped_at(instant_s: float) -> float:
    """A ``CAP_PROP_POS_MSEC`` value for a buffer stamped at monotonic ``instant_s``."""
    return instant_s * 1000.0


class FakeVideoCapture:
    """Implements what ``OpenCvCamera`` uses of ``cv2.VideoCapture``."""

    def __init__(
        self,
        script: Iterable[Shot | Unplug | Raise | Block] = (),
        *,
        opened: bool = True,
        refuse: Iterable[int] = (),
        reports: dict[int, float] | None = None,
    ) -> None:
        self.script = list(script)
        self.opened = opened
        self.refuse = set(refuse)
        self.reports = dict(reports or {})
        self.properties: dict[int, float] = {}
        self.set_calls: list[tuple[int, float]] = []
        self.pos_msec = 0.0
        self.reads = 0
        self.released = False

    def isOpened(self) -> bool:  # noqa: N802 - OpenCV's name
        return self.opened and not self.released

    def set(self, prop_id: int, value: float) -> bool:
        self.set_calls.append((prop_id, value))
        if prop_id in self.refuse:
            return False
        self.properties[prop_id] = value
        return True

    def get(self, prop_id: int) -> float:
        if prop_id == cv2.CAP_PROP_POS_MSEC:
            return self.pos_msec
        if prop_id in self.reports:
            return self.reports[prop_id]
        return self.properties.get(prop_id, -1.0)

    def read(self) -> tuple[bool, np.ndarray | None]:
        self.reads += 1
        if not self.script:
            return False, None
        return self.script.pop(0).perform(self)

    def release(self) -> None:
        self.released = True


class FakeDevice:
    """Hands out one prepared capture per open, like a device that can be re-plugged.

    With no capture left, an open finds the device busy (``isOpened()`` False).
    """

    def __init__(self, *captures: FakeVideoCapture) -> None:
        self.captures = list(captures)
        self.opened_with: list[tuple[str, int]] = []

    def __call__(self, path: str, api_preference: int) -> FakeVideoCapture:
        self.opened_with.append((path, api_preference))
        return self.captures.pop(0) if self.captures else FakeVideoCapture(opened=False)
