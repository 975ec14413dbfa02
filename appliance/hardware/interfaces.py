"""The two interfaces the capture sequencer drives: an LED controller and a camera.

Backends implement these and nothing else; the sequencer never knows which backend it
has. LEDs are numbered from 1 here, as people see them.
"""

from __future__ import annotations

import abc
import dataclasses
import time
from typing import Any

import numpy as np

from appliance.errors import ApplianceError, ExposureUnsupported


@dataclasses.dataclass(frozen=True)
class Frame:
    """One camera frame.

    Attributes
    ----------
    pixels : ndarray, (H, W), uint8 or uint16
        Raw sensor values at ``bit_depth`` bits, never rescaled.
    bit_depth : int
        Significant bits per pixel (8, 10, 12 or 16).
    exposure_start_s : float or None
        ``time.monotonic()`` instant the exposure started, where the source gives a
        timestamp; ``None`` for sources without one (image sequences).
    sequence : int
        Frame counter of the source.
    """

    pixels: np.ndarray
    bit_depth: int
    exposure_start_s: float | None
    sequence: int


class LedController(abc.ABC):
    """A controller that switches single LEDs of the ring.

    Every method that changes an LED returns the ``time.monotonic()`` instant the
    controller acknowledged the change; a frame is only usable if its exposure began
    after that instant plus the settle time.
    """

    name: str = "led-controller"

    @property
    @abc.abstractmethod
    def led_count(self) -> int:
        """Number of LEDs on the ring."""

    @abc.abstractmethod
    def open(self) -> None:
        """Connect and handshake; raises ``ControllerUnavailable`` on failure."""

    @abc.abstractmethod
    def close(self) -> None:
        """Switch every LED off (best effort) and release the device."""

    @abc.abstractmethod
    def set_led(self, led: int, level: float) -> float:
        """Set LED ``led`` (1-based) to ``level`` in [0, 1]; return the ack instant."""

    @abc.abstractmethod
    def all_off(self) -> float:
        """Switch every LED off; return the ack instant."""

    def info(self) -> dict[str, Any]:
        """Identity of the controller (firmware, serial, LED count)."""
        return {"backend": self.name, "led_count": self.led_count}

    def status(self) -> dict[str, Any]:
        """Link state and error counters."""
        return {"link": "up"}

    def link_problem(self) -> ApplianceError | None:
        """What keeps the controller from working that it knows without any I/O (a link it
        lost and is reconnecting), else None: asked while the rig is idle, which holds its
        jobs back for ``LINK_GRACE_S`` before it takes this for a fault."""
        return None

    def generation(self) -> int:
        """A number that changes whenever the controller may have lost the levels it was
        set to (a reconnection, a reboot): whoever keeps LEDs lit must set them again."""
        return 0

    def __enter__(self) -> "LedController":
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Camera(abc.ABC):
    """A camera that delivers raw frames on request."""

    name: str = "camera"

    @property
    @abc.abstractmethod
    def bit_depth(self) -> int:
        """Significant bits per pixel of delivered frames."""

    @property
    @abc.abstractmethod
    def shape(self) -> tuple[int, int]:
        """Frame shape ``(H, W)``."""

    @abc.abstractmethod
    def open(self) -> None:
        """Open and configure the device; raises ``CameraUnavailable`` on failure."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the device."""

    @abc.abstractmethod
    def grab(self, *, not_before_s: float, timeout_s: float) -> Frame:
        """Return the first frame whose exposure started at or after ``not_before_s``.

        Stale frames (exposure started earlier) are discarded. Raises ``CameraTimeout``
        if no such frame arrives within ``timeout_s`` seconds.
        """

    @property
    def supports_exposure(self) -> bool:
        """Whether ``set_exposure_us`` can change the exposure time."""
        return False

    @property
    def exposure_us(self) -> float | None:
        """The exposure time frames are taken with, µs; None where the camera does not say."""
        return None

    def set_exposure_us(self, exposure_us: float) -> float:
        """Set the exposure time; return the value the device actually uses.

        Raises ``ExposureUnsupported`` unless ``supports_exposure``.
        """
        raise ExposureUnsupported(f"camera {self.name} has no exposure control")

    def info(self) -> dict[str, Any]:
        return {"backend": self.name, "shape": list(self.shape), "bit_depth": self.bit_depth}

    def ground_truth(self) -> dict[str, np.ndarray] | None:
        """Known normals, depth and mask of the scene, for a camera that renders one."""
        return None

    def __enter__(self) -> "Camera":
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def monotonic_s() -> float:
    """The clock every timestamp of the capture path is read from."""
    return time.monotonic()
