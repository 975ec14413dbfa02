"""The accept/retry verdict: each limit gives its own named reason."""

import numpy as np
import pytest

from appliance.config import AppConfig
from appliance.hardware.simulated import SimulatedWorld
from appliance.interchange.nbis_engine import Nfiq2
from appliance.interchange.verdict import Limits, PrintFigures, judge
from appliance.pipeline.reconstruct import reconstruct
from appliance.reconstruction.assess import assess
from appliance.reconstruction.inputs import rig_lights
from appliance.storage.capture_folder import CaptureData
from tests.conftest import SMALL_RIG

GOOD = PrintFigures(nfiq2=Nfiq2(score=60), usable_area_mm2=120.0, unsolved_fraction=0.0,
                    few_leds_fraction=0.02, motion_fraction=0.0001)


def codes(figures: PrintFigures, limits: Limits = Limits()) -> list[str]:
    return [reason["code"] for reason in judge(figures, limits)["reasons"]]


def test_a_good_print_is_accepted():
    verdict = judge(GOOD, Limits())
    assert verdict["verdict"] == "accept" and verdict["reasons"] == [] and verdict["nfiq2"] == 60


@pytest.mark.parametrize("change, code", [
    ({"nfiq2": Nfiq2(score=12)}, "nfiq2_low"),
    ({"nfiq2": Nfiq2(score=None, reason="NFIQ 2 could not score the print")}, "nfiq2_failed"),
    ({"usable_area_mm2": 20.0}, "print_area_small"),
    ({"usable_area_mm2": None}, "print_area_small"),
    ({"unsolved_fraction": 0.16}, "finger_unsolved"),
    ({"few_leds_fraction": 0.9}, "too_few_leds"),
    ({"motion_fraction": 0.004}, "finger_moved"),
    ({"frames_aligned": False}, "finger_moved"),
    ({"motion_fraction": 0.004, "frames_aligned": False}, "finger_moved"),
])
def test_each_shortfall_has_its_reason(change, code):
    verdict = judge(GOOD.__class__(**{**GOOD.__dict__, **change}), Limits())
    assert verdict["verdict"] == "retry"
    assert [reason["code"] for reason in verdict["reasons"]] == [code]
    assert verdict["reasons"][0]["detail"]


def test_without_nfiq2_the_verdict_rests_on_the_other_figures():
    unavailable = Nfiq2(score=None, reason="NFIQ 2 unavailable: nbis-py is not installed", attempted=False)
    verdict = judge(GOOD.__class__(**{**GOOD.__dict__, "nfiq2": unavailable}), Limits())
    assert verdict["verdict"] == "accept" and verdict["nfiq2"] is None
    assert verdict["nfiq2_reason"].startswith("NFIQ 2 unavailable") and verdict["nfiq2_attempted"] is False
    assert codes(GOOD.__class__(**{**GOOD.__dict__, "nfiq2": unavailable, "unsolved_fraction": 0.2})) == [
        "finger_unsolved"]


def test_a_four_led_capture_with_unsolved_finger_is_retried():
    config = AppConfig(**SMALL_RIG)
    ambient, frames = SimulatedWorld.from_config(config).render_sequence()
    leds = [1, 3, 5, 7]
    lights = rig_lights(config, leds)
    chosen = frames[np.array(leds) - 1]
    result = reconstruct(chosen, lights, bit_depth=config.camera.bit_depth, ambient=ambient,
                         pixel_pitch_mm=config.rig.pixel_pitch_mm)
    quality = assess(result, CaptureData(frames=chosen, lights=lights, bit_depth=10, led_numbers=leds),
                     config.quality)
    assert quality["unsolved_fraction"] > config.quality.max_unsolved_fraction
    assert quality["verdict"] == "retry"
    assert {"finger_unsolved", "too_few_leds"} <= {reason["code"] for reason in quality["reasons"]}


def test_without_nbis_py_nfiq2_is_null_with_its_reason(monkeypatch):
    from appliance.interchange import nbis_engine

    monkeypatch.setattr(nbis_engine, "_nbis", None)
    monkeypatch.setattr(nbis_engine, "UNAVAILABLE_REASON", "NFIQ 2 unavailable: nbis-py is not installed here")
    outcome = nbis_engine.nfiq2(np.full((64, 64), 200, np.uint8))
    assert outcome.score is None and outcome.attempted is False and outcome.reason.startswith("NFIQ 2 unavailable")
    with pytest.raises(nbis_engine.NbisUnavailable) as error:
        nbis_engine.minutiae(np.full((64, 64), 200, np.uint8))
    assert error.value.status == 503
    verdict = judge(GOOD.__class__(**{**GOOD.__dict__, "nfiq2": outcome}), Limits())
    assert verdict["verdict"] == "accept" and verdict["nfiq2_reason"] == outcome.reason
