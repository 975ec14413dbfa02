"""The verdict on a reconstructed capture: NFIQ 2 of its print and the pipeline's own figures."""

from __future__ import annotations

from typing import Any

from appliance.config import QualityConfig
from appliance.interchange import nbis_engine
from appliance.interchange.verdict import Limits, PrintFigures, judge
from appliance.pipeline.reconstruct import Reconstruction
from appliance.storage.capture_folder import CaptureData


def limits_of(quality: QualityConfig) -> Limits:
    return Limits(
        min_nfiq2=quality.min_nfiq2,
        min_usable_area_mm2=quality.min_usable_area_mm2,
        max_unsolved_fraction=quality.max_unsolved_fraction,
        min_leds_per_pixel=quality.min_leds_per_pixel,
        max_few_leds_fraction=quality.max_few_leds_fraction,
        max_motion_fraction=quality.max_motion_fraction,
    )


def print_figures(result: Reconstruction, data: CaptureData, limits: Limits) -> PrintFigures:
    """The figures the verdict rests on, from the pipeline's output and the capture's checks."""
    has_print = result.fingerprint is not None
    # NFIQ 2 first: the longest of them, and NIST's library lets go of the GIL, which the
    # writer of the results folder wants meanwhile.
    nfiq2 = nbis_engine.nfiq2(result.fingerprint) if has_print else nbis_engine.Nfiq2(
        score=None, reason="no print: the capture has no pixel pitch", attempted=False)
    finger_pixels = max(int(result.mask.sum()), 1)
    few_leds = int((result.lights_used[result.mask] < limits.min_leds_per_pixel).sum())
    motion = (data.metadata.get("acceptance") or {}).get("changed_fraction")
    registration = result.figures.get("registration")
    # No rounds: too few frames or finger pixels to tell shifts from, which says nothing of motion.
    aligned = registration["converged"] if registration and registration["rounds"] else None
    return PrintFigures(
        nfiq2=nfiq2,
        usable_area_mm2=result.figures.get("print", {}).get("usable_area_mm2", 0.0) if has_print else None,
        unsolved_fraction=result.figures["unsolved_pixels"] / finger_pixels,
        few_leds_fraction=few_leds / finger_pixels,
        motion_fraction=float(motion) if motion is not None else None,
        frames_aligned=aligned,
    )


def assess(result: Reconstruction, data: CaptureData, quality: QualityConfig) -> dict[str, Any]:
    """``result.json``'s ``quality``: NFIQ 2, the verdict, its reasons and the figures behind them."""
    limits = limits_of(quality)
    figures = print_figures(result, data, limits)
    return {
        **judge(figures, limits),
        "unsolved_fraction": round(figures.unsolved_fraction, 4),
        "few_leds_fraction": round(figures.few_leds_fraction, 4),
        "usable_area_mm2": None if figures.usable_area_mm2 is None else round(figures.usable_area_mm2, 1),
        "motion_fraction": figures.motion_fraction,
        "frames_aligned": figures.frames_aligned,
        "nfiq2_actionable": figures.nfiq2.actionable,
    }
