"""The rolled-equivalent print: true scale, the truth's ridges, seen as a contact print is."""

import dataclasses

import cv2
import numpy as np
import pytest

from appliance.config import AppConfig, SceneConfig
from appliance.hardware.simulated import SimulatedWorld
from appliance.pipeline.evaluate import on_truth_grid, register_print, spacing_errors, truth_coverage
from appliance.pipeline.quality import block_figures
from appliance.pipeline.reconstruct import reconstruct
from appliance.pipeline.ridges import EDGE_FADE_MM, PPI_500_MM, contact_print
from appliance.pipeline.unroll import rolled_print
from appliance.reconstruction.inputs import rig_lights
from appliance.simulation.finger import finger_pattern, make_finger, truth_print
from tests.conftest import SMALL_RIG, deep_merge, render_stack

SHAPE, PITCH = (240, 320), 0.064
SMALL_FINGER = SceneConfig(**SMALL_RIG["simulator"])


def _print_of_the_true_surface(scene: SceneConfig, pattern=None):
    surface = make_finger(SHAPE, PITCH, scene, pattern=pattern)
    normals = np.where(surface.mask[..., None], surface.normals, np.nan)
    depth = np.where(surface.mask, surface.height_mm, np.nan)
    return rolled_print(normals, depth, surface.mask, pixel_pitch_mm=PITCH)


def _agreement(image: np.ndarray, usable: np.ndarray, truth) -> np.ndarray:
    """The print on the truth's grid, NaN where it has nothing, after registration."""
    offset = register_print(image, usable, truth.image, truth.mask)
    return on_truth_grid(image, usable, truth.image.shape, offset)


def _correlation(placed: np.ndarray, truth_image: np.ndarray, where: np.ndarray) -> float:
    both = where & np.isfinite(placed)
    return float(np.corrcoef(placed[both], truth_image[both].astype(float))[0, 1])


@pytest.mark.parametrize("finger_id", [1, 4])
def test_a_print_showing_more_skin_than_its_truth_is_laid_on_the_same_skin(monkeypatch, finger_id):
    # The camera sees more of a finger than a rolled print keeps (the bench's prints cover
    # 1.1-1.35 times their truth's area): here the same skin further round the sides and
    # down the finger, blurred as a reconstruction's is. Phase correlation locked onto the
    # outlines and laid every such print 8 columns off ((-7, 0) for (-8, -8), whatever the
    # pattern), and finger 4's 1.3 MP print a ridge period off, so that one of its blocks'
    # ridge spacing read 4.4 % off where it is 0.9 %.
    scene = SceneConfig(finger_id=finger_id)
    truth = truth_print(scene)
    monkeypatch.setattr("appliance.simulation.finger.NAIL_EDGE_TILT_DEG", 85.0)
    wider = truth_print(scene.model_copy(update={"distal_phalanx_length_mm": scene.distal_phalanx_length_mm + 3}))
    blurred = np.where(wider.mask, cv2.GaussianBlur(wider.image, (0, 0), 1.5), 255).astype(np.uint8)
    # Truth pixel (r + rows, c + cols) holds the skin of the wider print's (r, c): rows step
    # -pitch in v, columns -pitch in u (an impression).
    expected = (round((truth.v0_mm - wider.v0_mm) / PPI_500_MM), round((truth.u0_mm - wider.u0_mm) / PPI_500_MM))
    assert expected != (0, 0)
    assert register_print(blurred, wider.mask, truth.image, truth.mask) == expected


def test_registration_refuses_what_it_cannot_place():
    truth = truth_print(SMALL_FINGER)
    blank = np.full(truth.image.shape, 200, np.uint8)
    with pytest.raises(ValueError, match="no offset"):
        register_print(blank, truth.mask, truth.image, truth.mask)  # no ridges to correlate
    with pytest.raises(ValueError, match="no offset"):
        register_print(truth.image, np.zeros_like(truth.mask), truth.image, truth.mask)


@pytest.mark.parametrize("along", ["u", "v"])
def test_the_print_has_true_scale_across_and_along_the_finger(along):
    period = 0.45
    template = finger_pattern(SMALL_FINGER)
    u, v = template.coordinates()
    stripes = (np.cos(2 * np.pi * u / period)[None, :].repeat(len(v), axis=0) if along == "u"
               else np.cos(2 * np.pi * v / period)[:, None].repeat(len(u), axis=1))
    rolled = _print_of_the_true_surface(SMALL_FINGER, dataclasses.replace(template, relief=stripes.astype(np.float32)))
    blocks = block_figures(rolled.image, rolled.usable, pitch_mm=PPI_500_MM)
    assert blocks.usable.sum() >= 15
    # 500 ppi within 1 % on every block, out to the steep sides and over the tip.
    assert np.all(np.abs(blocks.period_mm[blocks.usable] / period - 1) < 0.01)


def test_unrolling_the_true_surface_reproduces_the_truth_print():
    rolled = _print_of_the_true_surface(SMALL_FINGER)
    truth = truth_print(SMALL_FINGER)
    errors = spacing_errors(rolled.image, rolled.usable, truth.image, truth.mask, pitch_mm=PPI_500_MM)
    assert errors.size >= 20 and np.median(np.abs(errors)) < 0.01 and np.all(np.abs(errors) < 0.03)
    placed = _agreement(rolled.image, rolled.usable, truth)
    assert _correlation(placed, truth.image, truth.mask) > 0.8
    nbis = pytest.importorskip("appliance.interchange.nbis_engine")
    if not nbis.AVAILABLE:
        pytest.skip(nbis.UNAVAILABLE_REASON)
    reference = nbis.minutiae(truth.image)
    genuine = nbis.bozorth3(nbis.minutiae(rolled.image), reference)
    # Bozorth3's self-score saturates (499 here), so the share is of a capped figure.
    assert genuine >= 0.4 * nbis.bozorth3(reference, reference) and genuine > 100


@pytest.mark.parametrize("roll_deg, pitch_deg", [(8.0, 4.0), (-8.0, -4.0)])
def test_a_rolled_and_pitched_finger_unrolls_at_true_scale(roll_deg, pitch_deg):
    # Taken along image rows from a fixed column, this finger's print was sheared: up to
    # 7.7 % (8 deg, 4 deg) and 4.6 % off on its worst block, 1.0-1.4 % median. The default
    # finger's section is flatter than round, so that its roll shows in its shape.
    scene = SceneConfig(tip_offset_mm=2.0, roll_deg=roll_deg, pitch_deg=pitch_deg)
    rolled = _print_of_the_true_surface(scene)
    truth = truth_print(scene)
    errors = np.abs(spacing_errors(rolled.image, rolled.usable, truth.image, truth.mask, pitch_mm=PPI_500_MM))
    assert errors.size >= 30 and errors.max() < 0.015 and np.median(errors) < 0.003


def test_the_truth_print_is_an_impression_the_cameras_plus_x_side_on_its_left():
    # A contact print is the skin as it lay on the platen: the mirror of the pad seen from
    # outside, as the camera sees it (a stamp's face mirrors its imprint). Ridges only on
    # the skin towards the camera's +x (u > 1 mm) must come out on the print's left; and a
    # left loop's delta, on the print's right, lies towards the camera's -x. The product's
    # print is held to the truth print's orientation by the test below.
    template = finger_pattern(SMALL_FINGER)
    u, _ = template.coordinates()
    one_side = dataclasses.replace(template, relief=np.where(u[None, :] > 1.0, template.relief, 0.0).astype(np.float32))
    truth = truth_print(SMALL_FINGER, one_side)
    columns = np.flatnonzero(truth.mask.any(axis=0))
    ridged = truth.mask & (truth.image < 128)  # relief-free skin is mid-grey (128 and up)
    middle = (columns[0] + columns[-1]) // 2
    assert ridged[:, :middle].sum() > 1000 and ridged[:, middle:].sum() < 0.05 * ridged[:, :middle].sum()
    left_loop = finger_pattern(SMALL_FINGER.model_copy(update={"finger_id": 3, "pattern_class": "left_loop"}))
    assert left_loop.deltas_uv_mm[0, 0] < 0


def test_the_print_is_seen_as_its_truth_print_is():
    rolled = _print_of_the_true_surface(SMALL_FINGER)
    truth = truth_print(SMALL_FINGER)
    straight = _correlation(_agreement(rolled.image, rolled.usable, truth), truth.image, truth.mask)
    mirror = dataclasses.replace(truth, image=truth.image[:, ::-1].copy(), mask=truth.mask[:, ::-1].copy())
    mirrored = _correlation(_agreement(rolled.image, rolled.usable, mirror), mirror.image, mirror.mask)
    assert straight > 0.8 and mirrored < straight - 0.3


def test_a_steep_sided_finger_keeps_ridge_contrast_to_its_edges():
    # A round cross-section (height = half-width): the sides fall away to 85 degrees.
    config = AppConfig(**deep_merge(SMALL_RIG, {"simulator": {"finger_height_mm": 6.0}}))
    world = SimulatedWorld.from_config(config)
    ambient, frames = render_stack(world)
    result = reconstruct(frames, rig_lights(config, list(range(1, 8))), bit_depth=10, ambient=ambient,
                         pixel_pitch_mm=PITCH)
    truth = world.truth_print()
    usable = result.fingerprint < 255
    placed = _agreement(result.fingerprint, usable, truth)
    covered = np.isfinite(placed)
    columns = np.flatnonzero(covered.any(axis=0))
    # The print's outer 2.5 mm on either side, inside the fade to white that its last
    # EDGE_FADE_MM has on purpose, as the truth print's has.
    fade, band = int(round(EDGE_FADE_MM / PPI_500_MM)), int(round(2.5 / PPI_500_MM))
    cols = np.arange(truth.image.shape[1])[None, :]
    inside = cv2.distanceTransform(covered.astype(np.uint8), cv2.DIST_L2, 5) > fade
    outer = truth.mask & inside & ((cols < columns[0] + fade + band) | (cols > columns[-1] - fade - band))
    middle = truth.mask & (np.abs(cols - columns.mean()) < band)
    assert _correlation(placed, truth.image, outer) > 0.6
    assert _correlation(placed, truth.image, outer) > 0.75 * _correlation(placed, truth.image, middle)
    # The ridges there are as dark against their valleys as in the middle.
    blocks = block_figures(result.fingerprint, usable, pitch_mm=PPI_500_MM, block_px=32)
    edge = np.abs(blocks.centres_px[:, 1] - blocks.centres_px[:, 1].mean()) > 0.7 * np.ptp(blocks.centres_px[:, 1]) / 2
    assert edge.sum() >= 4
    assert np.median(blocks.contrast[edge]) > 0.8 * np.median(blocks.contrast[~edge])


def test_no_pixel_pitch_or_too_little_skin_gives_no_print_and_says_why():
    surface = make_finger(SHAPE, PITCH, SMALL_FINGER)
    normals = np.where(surface.mask[..., None], surface.normals, np.nan)
    depth = np.where(surface.mask, surface.height_mm, np.nan)
    unscaled = rolled_print(normals, depth / PITCH, surface.mask, pixel_pitch_mm=None)
    assert unscaled.image is None and unscaled.figures["reason"] == "no_pixel_pitch"
    assert unscaled.ridges.shape == SHAPE and (unscaled.ridges[surface.mask] < 255).mean() > 0.9
    sliver = surface.mask.copy()
    sliver[:, : SHAPE[1] // 2 - 20] = False
    sliver[:, SHAPE[1] // 2 + 20 :] = False
    sliver[: SHAPE[0] - 60] = False
    small = rolled_print(normals, depth, sliver, pixel_pitch_mm=PITCH)
    assert small.image is None and small.figures["reason"] == "usable_area_too_small"
    assert "mm2" in small.figures["detail"]


def test_the_print_fades_to_white_at_its_edge_as_a_rolled_print_does():
    """A hard cut where the usable skin ends reads as a row of ridge endings; the print's
    ridges fade out over its last EDGE_FADE_MM instead, and are full strength inside it."""
    rows, cols = np.mgrid[0:200, 0:200]
    relief = np.sin(2 * np.pi * cols * PPI_500_MM / 0.45)
    usable = np.zeros((200, 200), dtype=bool)
    usable[20:180, 20:180] = True
    image = contact_print(relief, usable, pitch_mm=PPI_500_MM).astype(float)
    fade_px = int(round(EDGE_FADE_MM / PPI_500_MM))
    edge_band = image[20:180, 20:22]
    inner_band = image[60:140, 20 + fade_px + 2 : 180 - fade_px - 2]
    assert edge_band.min() > 230  # within 0.1 mm of the edge: almost white
    assert inner_band.min() < 60 and inner_band.max() > 195  # full ridge contrast inside
    assert (image[~usable] == 255).all()


def test_the_print_reaches_the_skin_its_truth_print_shows_at_the_fingers_sides():
    # bench.print_match's finger 2 at 0.3 MP, a finger barely rolled: its print covered 0.83
    # of the truth print's ridge blocks while the mask was eroded by 0.05 mm at the
    # silhouette, which at 75-84° is 0.3-0.5 mm of skin on either side.
    from bench.print_match import capture_print

    image, _, world = capture_print(2, "0.3")
    truth = world.truth_print()
    assert truth_coverage(image, image < 255, truth.image, truth.mask, pitch_mm=PPI_500_MM) >= 0.85
