"""Checks for numbers read from files we did not write (capture folders, calibration records)."""

from __future__ import annotations

import math
from typing import Any

from appliance.errors import BadInput


def number(value: Any, *, what: str, positive: bool = False, minimum: float | None = None) -> float:
    """``value`` as a float, or ``BadInput`` naming ``what`` and the offending value."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise BadInput(f"{what} must be a number, got {value!r}")
    if positive and value <= 0:
        raise BadInput(f"{what} must be positive, got {value!r}")
    if minimum is not None and value < minimum:
        raise BadInput(f"{what} must be at least {minimum}, got {value!r}")
    return float(value)
