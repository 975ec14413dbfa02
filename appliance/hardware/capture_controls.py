"""Apply camera controls through ``VideoCapture.set()`` and prove they took effect.

Drivers refuse controls in two ways: ``set()`` returns False, or it returns True and
the device keeps (or clamps to) another value. Both are caught here: every control is
set, then every control is read back, because a later control (a format change
restarting the stream, say) can undo an earlier one. All refusals are reported in one
``CameraUnavailable`` so that a technician fixes the configuration in one round.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Protocol

from appliance.errors import CameraUnavailable


class CaptureLike(Protocol):
    """The part of ``cv2.VideoCapture`` the camera backends use."""

    def isOpened(self) -> bool: ...  # noqa: N802 - OpenCV's name

    def set(self, prop_id: int, value: float) -> bool: ...

    def get(self, prop_id: int) -> float: ...

    def read(self) -> tuple[bool, object]: ...

    def release(self) -> None: ...


@dataclasses.dataclass(frozen=True)
class Control:
    """One property to set, the value wanted and how far the read-back may stray.

    ``name`` says what a person configured (``exposure_us``, ``fourcc``). ``value`` and
    ``tolerance`` are in the driver's units; ``scale`` converts them to the units of
    ``name`` (exposure: 100 µs per driver unit). ``show`` renders a driver value for
    people, by default in the units of ``name``.
    """

    name: str
    prop_id: int
    value: float
    tolerance: float = 0.0
    scale: float = 1.0
    show: Callable[[float], str] | None = None

    def accepts(self, actual: float) -> bool:
        return abs(actual - self.value) <= self.tolerance

    def describe(self, driver_value: float) -> str:
        if self.show is not None:
            return self.show(driver_value)
        return f"{driver_value * self.scale:g}"


def apply_controls(capture: CaptureLike, controls: Sequence[Control], *, device: str) -> dict[str, float]:
    """Set every control, read each back; return the read-back values by name.

    Read-back values are in the units of each control's name (``scale`` applied).

    Raises ``CameraUnavailable`` listing every control the device refused.
    """
    set_results = [(control, bool(capture.set(control.prop_id, control.value))) for control in controls]
    readback: dict[str, float] = {}
    refusals = []
    for control, accepted in set_results:
        actual = float(capture.get(control.prop_id))
        readback[control.name] = actual * control.scale
        wanted = f"{control.name}={control.describe(control.value)}"
        if not accepted:
            refusals.append(f"{wanted}: set() refused (device reports {control.describe(actual)})")
        elif not control.accepts(actual):
            refusals.append(f"{wanted}: device reports {control.describe(actual)}")
    if refusals:
        raise CameraUnavailable(
            f"camera {device} refused {len(refusals)} of {len(controls)} controls: " + "; ".join(refusals),
            refused=refusals,
        )
    return readback
