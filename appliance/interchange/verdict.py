"""The verdict a kiosk acts on: ``accept`` the print, or ``retry`` with named reasons.

Pure: the figures a capture measured and the configured limits in, the verdict out.
Reasons come in the order a person at the kiosk should fix things (hold still, then
placement, then what only a new attempt can improve).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from appliance.interchange.nbis_engine import Nfiq2


@dataclasses.dataclass(frozen=True)
class Limits:
    """What a print must reach to be accepted (``quality`` in config.yaml)."""

    min_nfiq2: int = 30
    min_usable_area_mm2: float = 50.0
    max_unsolved_fraction: float = 0.05
    min_leds_per_pixel: int = 4
    max_few_leds_fraction: float = 0.25
    max_motion_fraction: float = 0.002


@dataclasses.dataclass(frozen=True)
class PrintFigures:
    """What one capture measured.

    usable_area_mm2: print area whose ridges run one way (None: no print at all).
    unsolved_fraction: finger pixels left with fewer than three valid LEDs.
    few_leds_fraction: finger pixels solved from fewer than ``min_leds_per_pixel`` LEDs.
    motion_fraction: image fraction that changed between the ambient frames (None: unknown).
    frames_aligned: whether the pipeline's registration converged on the LED frames' shifts
    (None: not registered, or too few frames or finger pixels to tell them).
    """

    nfiq2: Nfiq2
    usable_area_mm2: float | None
    unsolved_fraction: float
    few_leds_fraction: float
    motion_fraction: float | None = None
    frames_aligned: bool | None = None


def _reason(code: str, detail: str) -> dict[str, str]:
    return {"code": code, "detail": detail}


def judge(figures: PrintFigures, limits: Limits) -> dict[str, Any]:
    """``{"nfiq2", "nfiq2_reason", "nfiq2_attempted", "verdict", "reasons"}``, JSON-ready."""
    reasons = []
    if figures.motion_fraction is not None and figures.motion_fraction > limits.max_motion_fraction:
        reasons.append(_reason("finger_moved", f"{figures.motion_fraction:.2%} of the image changed during "
                               f"the capture (at most {limits.max_motion_fraction:.2%}): hold the finger still"))
    elif figures.frames_aligned is False:
        reasons.append(_reason("finger_moved", "the LED frames could not be aligned: the finger moved too far "
                               "between them; hold the finger still"))
    if figures.unsolved_fraction > limits.max_unsolved_fraction:
        reasons.append(_reason("finger_unsolved", f"{figures.unsolved_fraction:.1%} of the finger could not be "
                               f"measured (at most {limits.max_unsolved_fraction:.1%}): use more LEDs, hold the finger flatter"))
    if figures.few_leds_fraction > limits.max_few_leds_fraction:
        reasons.append(_reason("too_few_leds", f"{figures.few_leds_fraction:.1%} of the finger was lit by fewer than "
                               f"{limits.min_leds_per_pixel} LEDs (at most {limits.max_few_leds_fraction:.1%})"))
    area = figures.usable_area_mm2
    if area is None or area < limits.min_usable_area_mm2:
        shown = "no print" if area is None else f"{area:.0f} mm² of usable print"
        reasons.append(_reason("print_area_small", f"{shown} (at least {limits.min_usable_area_mm2:.0f} mm²): "
                               "present the flat of the finger, closer to the camera"))
    nfiq2 = figures.nfiq2
    if limits.min_nfiq2 == 0:
        pass  # NFIQ 2 not required: it is reported, never a reason
    elif nfiq2.score is None and nfiq2.attempted:
        reasons.append(_reason("nfiq2_failed", f"{nfiq2.reason}: the print shows too few ridge features"))
    elif nfiq2.score is not None and nfiq2.score < limits.min_nfiq2:
        reasons.append(_reason("nfiq2_low", f"NFIQ 2 is {nfiq2.score} (at least {limits.min_nfiq2})"))
    return {
        "nfiq2": nfiq2.score,
        "nfiq2_reason": nfiq2.reason,
        "nfiq2_attempted": nfiq2.attempted,
        "verdict": "retry" if reasons else "accept",
        "reasons": reasons,
    }
