"""bench/print_match.py: which prints it scores against which (its figures are its own table's)."""

import pytest

pytest.importorskip("nbis")  # NIST's tools ship for x86-64 only

from bench.print_match import print_tables, score, score_prints, truth_prints  # noqa: E402


def test_every_print_is_scored_against_every_other_fingers_truth_print():
    # The truth prints used to be made as the fingers came, so the first size's prints met
    # only the truths of the fingers before them: at 0.3 MP finger 1 met none, and the
    # table's 0.3 MP max impostor covered half of its 380 pairs.
    ids = [3, 1, 2]
    rows = score_prints(ids, ["0.3"], *truth_prints(ids), surface="truth", detail=False)
    assert [(row["finger"], len(row["impostors"])) for row in rows] == [(3, 2), (1, 2), (2, 2)]


def test_a_finger_without_a_print_counts_as_its_worst_in_the_summary(capsys):
    # The medians and worst figures were taken over the prints made, so a finger that got
    # none vanished from them (seen only in the prints count).
    ids = [1, 2]
    truths, truth_minutiae = truth_prints(ids)
    rows = [score(1, "0.3", truths[1].image, {}, truths, truth_minutiae),
            score(2, "0.3", None, {"reason": "usable area too small"}, truths, truth_minutiae)]
    print_tables(rows, ["0.3"], per_finger=False, fingers=2)
    summary = capsys.readouterr().out.strip().splitlines()[-1].split()
    prints, worst_share, worst_cover = int(summary[1]), float(summary[5]), float(summary[12])
    assert prints == 1 and worst_share == 0.0 and worst_cover == 0.0, summary
    # The worst NFIQ 2 drop is the whole truth print's score.
    assert int(summary[9]) == rows[1]["truth_nfiq2"]


def test_the_worst_spacing_block_is_placed_where_the_print_is_wrong():
    # Which block of a print misses its spacing tells a tip's error (the unrolling of a
    # steep end) from a side's: here the top fifth of a truth print, the tip, is squeezed by
    # 15 % along the finger, and the worst block must be found there, not just its figure.
    import cv2
    import numpy as np

    from appliance.pipeline.ridges import PPI_500_MM

    ids = [1, 2]
    truths, truth_minutiae = truth_prints(ids)
    truth = truths[1]
    rows = np.flatnonzero(truth.mask.any(axis=1))
    cut = rows[0] + (rows[-1] - rows[0]) // 5
    squeezed = cv2.resize(truth.image[:cut], (truth.image.shape[1], int(round(cut * 0.85))),
                          interpolation=cv2.INTER_AREA)
    image = np.vstack([np.full((cut - squeezed.shape[0], truth.image.shape[1]), 255, np.uint8), squeezed,
                       truth.image[cut:]])
    row = score(1, "0.3", image, {}, truths, truth_minutiae)
    below_top_mm, across = row["worst_block"]
    assert row["spacing_max_pct"] > 4.0, row["spacing_max_pct"]
    assert below_top_mm < (cut - rows[0]) * PPI_500_MM and -1.0 <= across <= 1.0, row["worst_block"]
    untouched = score(1, "0.3", truth.image, {}, truths, truth_minutiae)
    assert untouched["spacing_max_pct"] < 1.0, untouched["spacing_max_pct"]


def test_scene_overrides_are_checked_against_the_simulator_settings():
    from bench.print_match import scene_overrides

    assert scene_overrides(["subsurface_blur_mm=0", "ridge_amplitude_mm = 0.03"]) == {
        "subsurface_blur_mm": 0, "ridge_amplitude_mm": 0.03}
    with pytest.raises(ValueError, match="subsurface_blurr_mm"):
        scene_overrides(["subsurface_blurr_mm=0"])
    with pytest.raises(ValueError, match="subsurface_blur_mm"):
        scene_overrides(["subsurface_blur_mm=-1"])
    with pytest.raises(ValueError, match="KEY=VALUE"):
        scene_overrides(["subsurface_blur_mm"])
    for own in ("finger_id=3", "seed=5"):  # each finger's, and its truth print's
        with pytest.raises(ValueError, match="every finger has its own"):
            scene_overrides([own])


def test_pipeline_overrides_are_checked_against_the_pipeline_settings():
    from bench.print_match import main, overrides

    assert overrides("--pipeline", ["register_frames=false"], "pipeline") == {"register_frames": False}
    with pytest.raises(ValueError, match="register_frame"):
        overrides("--pipeline", ["register_frame=false"], "pipeline")
    assert main(["--pipeline", "shadow_fraction=2", "--fingers", "2"]) == 2


def test_a_scene_that_changes_the_finger_changes_its_truth_print_too():
    # A capture on wider ridges scored against the truth print of the default ones would
    # count the scene's change as the print's error.
    plain, _ = truth_prints([1])
    wide, _ = truth_prints([1], {"ridge_period_range_mm": [0.6, 0.7]})
    assert wide[1].image.shape != plain[1].image.shape or not (wide[1].image == plain[1].image).all()
