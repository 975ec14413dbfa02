"""NFIQ 2 and the ISO/IEC 19794-2 template on real simulated prints: a sharp capture scores
above a blurred one (which the verdict sends back), and a template read back matches its
own print but not another finger's."""

import numpy as np
import pytest

pytest.importorskip("nbis")  # NIST's tools ship for x86-64 only

from appliance.config import AppConfig
from appliance.errors import BadInput
from appliance.hardware.simulated import SimulatedWorld
from appliance.interchange import nbis_engine
from appliance.interchange.iso19794_2 import read_minutiae_record
from appliance.interchange.verdict import Limits, PrintFigures, judge
from appliance.pipeline.reconstruct import reconstruct
from appliance.reconstruction.inputs import rig_lights
from tests.conftest import SMALL_RIG, deep_merge
from tests.test_interchange_minutiae_record import standard_record

# Between what the sharp (47) and the 0.3 mm-blurred (28) small-rig prints score.
NFIQ2_LIMIT = 38


def simulated_print(**simulator) -> np.ndarray:
    config = AppConfig(**deep_merge(SMALL_RIG, {"simulator": simulator}))
    ambient, frames = SimulatedWorld.from_config(config).render_sequence()
    result = reconstruct(frames, rig_lights(config, list(range(1, 8))), bit_depth=config.camera.bit_depth,
                         ambient=ambient, pixel_pitch_mm=config.rig.pixel_pitch_mm)
    assert result.fingerprint is not None
    return result.fingerprint


@pytest.fixture(scope="module")
def sharp() -> np.ndarray:
    return simulated_print()


def verdict_for(score: nbis_engine.Nfiq2) -> dict:
    """The verdict with every other figure passing, so that NFIQ 2 alone decides."""
    figures = PrintFigures(nfiq2=score, usable_area_mm2=1000.0, unsolved_fraction=0.0, few_leds_fraction=0.0)
    return judge(figures, Limits(min_nfiq2=NFIQ2_LIMIT))


def test_a_sharp_capture_scores_above_a_blurred_one_which_is_sent_back(sharp):
    sharp_score = nbis_engine.nfiq2(sharp)
    blurred_score = nbis_engine.nfiq2(simulated_print(subsurface_blur_mm=0.3))
    assert sharp_score.score is not None and blurred_score.score is not None
    assert sharp_score.score > blurred_score.score
    assert verdict_for(sharp_score)["verdict"] == "accept"
    blurred = verdict_for(blurred_score)
    assert blurred["verdict"] == "retry"
    assert [reason["code"] for reason in blurred["reasons"]] == ["nfiq2_low"]


def test_the_template_read_back_matches_its_own_print_and_not_another_finger(sharp):
    template = nbis_engine.load_template(nbis_engine.iso19794_2_template(sharp))
    own = nbis_engine.bozorth3(nbis_engine.minutiae(sharp), template)
    other = nbis_engine.bozorth3(nbis_engine.minutiae(simulated_print(finger_id=2)), template)
    assert own >= 40  # Bozorth3's usual threshold for a match
    assert other < own / 2


def test_the_template_follows_the_standard_and_loads_back_to_the_prints_own_minutiae(sharp):
    data = nbis_engine.iso19794_2_template(sharp, finger=2, quality=47)
    record = read_minutiae_record(data)
    found = nbis_engine.minutiae(sharp)
    assert (record.finger, record.quality, record.height_px, record.width_px) == (2, 47, *sharp.shape)
    assert round(record.ppi) == 500
    assert len(record.minutiae) == nbis_engine.minutiae_count(found) > 0
    assert all(1 <= m.quality <= 100 for m in record.minutiae)
    loaded = nbis_engine.load_template(data)
    assert [(m.x(), m.y(), m.angle(), m.kind()) for m in loaded.get()] == [
        (m.x(), m.y(), m.angle(), m.kind()) for m in found.get()]


def test_a_template_written_to_the_standard_elsewhere_loads_every_minutia():
    loaded = nbis_engine.load_template(standard_record())
    assert [(m.x(), m.y(), m.angle()) for m in loaded.get()] == [(10, 20, 90.0), (300, 400, 180.0), (55, 66, 270.0)]


def test_the_nfiq2_model_built_ahead_on_its_own_thread_serves_the_next_score(sharp, monkeypatch):
    # reconstruct starts the build before reading its frames; nfiq2 must then reuse that model.
    built = []
    original = nbis_engine._nbis.new_nbis_extractor
    monkeypatch.setattr(nbis_engine._nbis, "new_nbis_extractor", lambda settings: built.append(1) or original(settings))
    nbis_engine._extractor.cache_clear()
    nbis_engine.prepare_nfiq2()
    score = nbis_engine.nfiq2(sharp)  # waits for the build if it is still running
    assert score.score is not None
    assert built == [1]


def test_nfiq2_reports_the_native_measures_its_score_weighs(sharp):
    # What tells why two prints score apart (bench/print_match.py --nfiq2-detail compares them).
    features = nbis_engine.nfiq2(sharp).features
    assert len(features) == 69
    assert 0.0 < features["OCL_Bin10_Mean"] <= 1.0
    assert features["FingerJetFX_MinutiaeCount"] >= 10
    assert {"FDA_Bin10_Mean", "LCS_Bin10_Mean", "RVUP_Bin10_Mean", "Mu", "MMB"} <= set(features)


def test_a_template_without_minutiae_is_refused_before_nbis_reads_it():
    with pytest.raises(BadInput, match="reference holds no minutiae"):
        nbis_engine.load_template(standard_record([]), what="reference")


@pytest.mark.parametrize("shape", [(10, 10), (11, 200), (64, 5000)])
def test_a_print_nbis_cannot_take_is_refused_before_it_runs(shape):
    # MINDTCT overruns its stack on a side of 9-11 pixels, which would kill the daemon.
    image = np.full(shape, 255, np.uint8)
    with pytest.raises(BadInput, match="64 to 4096 pixels on each side"):
        nbis_engine.minutiae(image)
    with pytest.raises(BadInput, match="64 to 4096 pixels"):
        nbis_engine.iso19794_2_template(image)
    score = nbis_engine.nfiq2(image)
    assert score.score is None and score.attempted and "64 to 4096 pixels" in score.reason
