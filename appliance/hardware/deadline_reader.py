"""Read frames from a blocking ``VideoCapture`` without ever blocking past a deadline.

OpenCV's V4L2 backend ignores its read-timeout property and waits for a stalled camera
(about 10 s by default). Every call on the capture object therefore runs on one worker
thread owned by this reader, and callers wait for it only until their deadline. A read
that outlives its caller's deadline keeps running; its result is handed to the next
caller, who judges it like any other frame. Release also runs on the worker, so it never
races a read in progress.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import logging
from collections.abc import Callable
from typing import TypeVar

import numpy as np

from appliance.hardware.capture_controls import CaptureLike
from appliance.hardware.interfaces import monotonic_s

T = TypeVar("T")
logger = logging.getLogger(__name__)


class ReadDeadlineExceeded(Exception):
    """No read result before the caller's deadline; the read goes on in the background."""


@dataclasses.dataclass(frozen=True)
class RawRead:
    """One ``read()`` and the buffer timestamp taken right after it, on the same thread."""

    ok: bool
    image: np.ndarray | None
    pos_msec: float
    finished_s: float
    error: str | None = None


class DeadlineReader:
    """Serialises every call on one capture object onto a worker thread."""

    def __init__(self, capture: CaptureLike, *, thread_name: str, pos_msec_prop: int) -> None:
        self._capture = capture
        self._pos_msec_prop = pos_msec_prop
        self._executor = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix=thread_name)
        self._pending: concurrent.futures.Future[RawRead] | None = None

    @property
    def has_pending_read(self) -> bool:
        """A read started by an earlier caller whose result nobody has taken yet."""
        return self._pending is not None

    def read(self, *, deadline_s: float) -> RawRead:
        """The next frame, or ``ReadDeadlineExceeded`` at ``deadline_s``."""
        if self._pending is None:
            self._pending = self._executor.submit(self._read_once)
        try:
            result = self._pending.result(timeout=max(0.0, deadline_s - monotonic_s()))
        except concurrent.futures.TimeoutError:
            raise ReadDeadlineExceeded() from None
        self._pending = None
        return result

    def call(self, function: Callable[[CaptureLike], T], *, timeout_s: float) -> T:
        """Run ``function(capture)`` on the worker, after any read in progress."""
        future = self._executor.submit(function, self._capture)
        try:
            return future.result(timeout=timeout_s)
        except concurrent.futures.TimeoutError:
            raise ReadDeadlineExceeded() from None

    def close(self, *, wait_s: float) -> bool:
        """Release the capture once any read in progress returns; wait up to ``wait_s``.

        Returns True if the capture was released within ``wait_s``; otherwise the worker
        releases it as soon as the stuck read gives up.
        """
        release = self._executor.submit(self._capture.release)
        self._executor.shutdown(wait=False, cancel_futures=False)
        self._pending = None
        try:
            release.result(timeout=wait_s)
        except concurrent.futures.TimeoutError:
            return False
        except Exception as exc:  # a failing release must not stop a re-open
            logger.warning("releasing the camera failed: %s", exc)
        return True

    def _read_once(self) -> RawRead:
        try:
            ok, image = self._capture.read()
            pos_msec = float(self._capture.get(self._pos_msec_prop)) if ok else -1.0
        except Exception as exc:  # cv2.error and driver failures: the caller decides what they mean
            return RawRead(False, None, -1.0, monotonic_s(), error=f"{type(exc).__name__}: {exc}")
        return RawRead(bool(ok), image if ok else None, pos_msec, monotonic_s())
