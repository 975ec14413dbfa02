"""When the hardware thread opens its failed devices again, and which faults are news.

A fault after the devices stayed open ``STEADY_AFTER_OPEN_S`` is fresh: they are opened
again at once, then after 1, 2, 4 and at most 10 s while opening fails. A fault sooner
after they opened (a controller that drops each time it is opened) goes on with the
back-off rather than start it over, or the rig would be opened and closed in a tight loop.
"""

from __future__ import annotations

import time
from collections.abc import Callable

FIRST_RETRY_S = 1.0
LONGEST_RETRY_S = 10.0
STEADY_AFTER_OPEN_S = 30.0


class ReopenSchedule:
    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self._delay_s = FIRST_RETRY_S
        self._due_s = 0.0
        self._opened_s: float | None = None
        self._last_kind: str | None = None  # the kind of the last fault, until a steady spell
        self._dropped_again = False  # the last fault while open repeated the one before

    def due(self) -> bool:
        """Whether the devices may be opened now."""
        return self._clock() >= self._due_s

    def failed(self, kind: str, *, while_open: bool) -> bool:
        """Note a fault of problem type ``kind``: an open that failed, or devices that failed
        while open. Returns whether it repeats the last one (same kind, no steady spell
        between), which the log has told already."""
        now = self._clock()
        if while_open and self._opened_s is not None and now - self._opened_s >= STEADY_AFTER_OPEN_S:
            self._delay_s, self._last_kind = FIRST_RETRY_S, None
            self._due_s = now
        else:
            self._due_s = now + self._delay_s
            self._delay_s = min(2 * self._delay_s, LONGEST_RETRY_S)
        repeated = kind == self._last_kind
        self._last_kind = kind
        if while_open:
            self._dropped_again = repeated
        return repeated

    def opened(self) -> bool:
        """Note that the devices opened. Returns whether they had dropped again soon after
        the last opening (a recovery the log need not tell again)."""
        self._opened_s = self._clock()
        return self._dropped_again
