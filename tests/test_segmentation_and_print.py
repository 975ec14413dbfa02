"""Finger segmentation, the 500 ppi print and pipeline input checks."""

import struct
import zlib

import cv2
import numpy as np
import pytest

from appliance.config import AppConfig
from appliance.errors import BadInput, FingerNotDetected
from appliance.hardware.simulated import SimulatedWorld
from appliance.pipeline.evaluate import MODERATE_SLOPE_DEG, STEEP_SLOPE_DEG, slope_deg, spacing_errors
from appliance.pipeline.lights import LightSet
from appliance.pipeline.mask import segment_finger
from appliance.pipeline.quality import block_figures
from appliance.pipeline.reconstruct import reconstruct
from appliance.pipeline.ridges import EDGE_FADE_MM, PPI_500_MM, edge_fade
from appliance.reconstruction.inputs import rig_lights
from appliance.storage.formats import png_bytes
from tests.conftest import SMALL_RIG, deep_merge, render_stack


@pytest.fixture(scope="module")
def default_capture():
    config = AppConfig()
    world = SimulatedWorld.from_config(config)
    ambient, frames = render_stack(world)
    lights = rig_lights(config, list(range(1, 8)))
    result = reconstruct(frames, lights, bit_depth=10, ambient=ambient, pixel_pitch_mm=config.rig.pixel_pitch_mm)
    return world, ambient, frames, lights, result


def test_mask_from_frames_alone_is_one_filled_region_inside_the_finger(default_capture):
    world, ambient, frames, _, _ = default_capture
    lit = np.clip(frames.astype(np.float32) - ambient, 0, None)
    lit[:, 300:304, 300:304] = 0  # a dust speck: a hole the mask must fill
    mask = segment_finger(lit.max(axis=0), rim_px=3)
    truth = world.surface.mask
    assert cv2.connectedComponents(mask.astype(np.uint8))[0] == 2  # background + one region
    assert mask[300:304, 300:304].all()
    assert not (mask & ~truth).any()  # eroded inside the silhouette
    assert mask.sum() > 0.85 * truth.sum()


def test_no_finger_is_a_named_failure():
    with pytest.raises(FingerNotDetected):
        segment_finger(np.zeros((50, 60), np.float32))
    speck = np.zeros((100, 100), np.float32)
    speck[10:18, 10:18] = 100  # bright, but far too small for a finger
    with pytest.raises(FingerNotDetected, match="no finger detected"):
        segment_finger(speck)


def _kept_by_slope(mask: np.ndarray, world) -> tuple[float, float]:
    """Shares of the truly visible skin sloping under 60° and 60-80° that ``mask`` keeps."""
    truth = world.surface.mask
    slope = slope_deg(world.surface.smooth_normals)
    moderate, steep = truth & (slope < MODERATE_SLOPE_DEG), truth & (slope >= MODERATE_SLOPE_DEG) & (slope <= STEEP_SLOPE_DEG)
    return (mask & moderate).sum() / moderate.sum(), (mask & steep).sum() / steep.sum()


def test_mask_keeps_the_steep_sides_up_to_the_rim(default_capture):
    world, _, _, _, result = default_capture
    moderate, steep = _kept_by_slope(result.mask, world)
    assert moderate > 0.999 and steep > 0.95  # Otsu's threshold alone kept 63 % of the steep skin
    # Nothing of the background, but for pixels next to the finger's rim, where the camera's
    # blur (half a pixel) mixes the two.
    beside_rim = cv2.dilate(world.surface.mask.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    assert not (result.mask & ~beside_rim).any()


def test_a_given_mask_in_pieces_gets_depth_everywhere_and_a_print(default_capture):
    # A capture folder's own mask.png may hold several pieces; the integration's weighed
    # part (the mask less its steep rim) is one of them, and must not leave the rest unsolved.
    world, ambient, frames, lights, _ = default_capture
    pieces = world.surface.mask.copy()
    rows = np.flatnonzero(pieces.any(axis=1))
    pieces[(rows[0] + rows[-1]) // 2 + np.arange(-2, 2)] = False
    pieces[5:9, 5:9] = True
    result = reconstruct(frames, lights, bit_depth=10, ambient=ambient, pixel_pitch_mm=AppConfig().rig.pixel_pitch_mm,
                         mask=pieces)
    assert np.isfinite(result.depth[pieces]).all() and result.fingerprint is not None


def test_a_given_mask_too_small_for_a_finger_is_bad_input(default_capture):
    # A DiLiGenT folder's mask.png: a strip three pixels high used to crash the unrolling.
    _, ambient, frames, lights, _ = default_capture
    strip = np.zeros(frames.shape[1:], bool)
    strip[200:203, 50:-50] = True
    with pytest.raises(BadInput, match="the given mask covers 0.[0-9]+ % of the image; a finger covers at least 2 %"):
        reconstruct(frames, lights, bit_depth=10, ambient=ambient, pixel_pitch_mm=AppConfig().rig.pixel_pitch_mm,
                    mask=strip)


def test_a_given_mask_of_the_whole_frame_is_reconstructed_not_a_crash(default_capture):
    # A DiLiGenT folder's all-white mask.png: no background, so no edge to measure the
    # finger's half-width from (a kernel of billions of pixels was asked for).
    _, ambient, frames, lights, _ = default_capture
    whole = np.ones(frames.shape[1:], bool)
    result = reconstruct(frames, lights, bit_depth=10, ambient=ambient, pixel_pitch_mm=AppConfig().rig.pixel_pitch_mm,
                         mask=whole)
    assert result.mask.all() and np.isfinite(result.depth).all()


def test_mask_keeps_dark_skin_on_a_rolled_finger():
    # Mottled skin (30 % albedo variation) on a finger rolled by 8°: Otsu's threshold
    # alone lost a tenth of the moderately sloping skin and two thirds of the steep. A
    # still finger, whose silhouette is the truth's (a trembling one's frames cover more:
    # ``register.mean_pose_mask``).
    world = SimulatedWorld.from_config(AppConfig(**deep_merge(SMALL_RIG, {"simulator": {
        "albedo_variation": 0.3, "roll_deg": 8.0, "tremor_mm": 0.0}})))
    ambient, frames = render_stack(world)
    mask = segment_finger(np.clip(frames.astype(np.float32) - ambient, 0, None).max(axis=0))
    moderate, steep = _kept_by_slope(mask, world)
    assert moderate > 0.995 and steep > 0.95
    assert not (mask & ~world.surface.mask).any()


def test_mask_grows_only_into_dim_skin_joined_to_the_finger():
    lit = np.full((120, 160), 5.0, np.float32)       # dark background
    lit[20:100, 40:100] = 200.0                      # the finger's confident core
    lit[20:100, 30:40] = 60.0                        # its steep side: dim, but joined to it
    lit[30:60, 120:150] = 60.0                       # as dim, apart from it: not the finger
    lit[70:74, 60:64] = 15.0                         # a dark spot on the skin: a hole, filled
    mask = segment_finger(lit, rim_px=0)
    assert mask[25:95, 32:98].all()
    assert not mask[:, 110:].any() and not mask[:, :29].any() and not mask[:19].any()


def test_print_keeps_ridge_spacing_within_3_percent_out_to_the_edges_at_true_scale(default_capture):
    world, _, _, _, result = default_capture
    blocks = block_figures(result.fingerprint, result.fingerprint < 255, pitch_mm=PPI_500_MM)
    assert blocks.usable.sum() >= 30
    truth = world.truth_print()
    error = spacing_errors(result.fingerprint, result.fingerprint < 255, truth.image, truth.mask,
                           pitch_mm=PPI_500_MM)
    # Measured: 1.01 % at worst, -0.09 % median. The print resized by 2 % gives 2.7 % and
    # +1.9 %: the signed median is the print's scale, which must be 500 ppi within 1 %.
    assert error.size >= 30 and np.abs(error).max() < 0.03, np.abs(error).max()
    assert abs(np.median(error)) < 0.01, np.median(error)
    # Blocks far from the print's centre line (the finger's steep sides) count too.
    columns = blocks.centres_px[blocks.usable, 1]
    spread = np.abs(columns - np.median(columns)) * PPI_500_MM
    assert spread.max() > 4.0
    figures = result.figures["print"]
    assert 0.40 <= figures["ridge_period_mm"] <= 0.55
    assert figures["orientation_coherence"] > 0.7 and figures["usable_area_mm2"] > 80


def test_print_is_dark_ridges_at_500_ppi(default_capture):
    _, _, _, _, result = default_capture
    image = result.fingerprint
    assert image.dtype == np.uint8 and (image == 255).any()  # white off the finger
    data = png_bytes(image, dpi=500)
    chunk = data.index(b"pHYs")
    per_metre_x, per_metre_y, unit = struct.unpack(">IIB", data[chunk + 4 : chunk + 13])
    assert unit == 1 and round(per_metre_x * 0.0254) == 500 == round(per_metre_y * 0.0254)
    assert struct.unpack(">I", data[chunk + 13 : chunk + 17])[0] == zlib.crc32(data[chunk : chunk + 13])
    assert cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED).shape == image.shape


def test_the_print_edge_fades_in_over_its_last_millimetre():
    usable = np.zeros((100, 100), bool)
    usable[10:90, 10:90] = True
    fade = edge_fade(usable, pitch_mm=PPI_500_MM)
    inward = fade[50, 10:50]  # from the left edge to the middle
    assert fade[~usable].max() == 0.0 and 0.0 < inward[0] < 0.05
    assert np.all(np.diff(inward) >= 0)
    depth_mm = (np.arange(inward.size) + 1) * PPI_500_MM  # a pixel's distance to the nearest pixel off usable
    assert np.all(inward[depth_mm >= EDGE_FADE_MM] == 1.0) and np.all(inward[depth_mm < EDGE_FADE_MM - 0.1] < 1.0)
    assert abs(inward[np.argmin(np.abs(depth_mm - EDGE_FADE_MM / 2))] - 0.5) < 0.1


def test_ridges_are_dark_where_the_skin_is_high(default_capture):
    world, _, _, _, result = default_capture
    mask = result.mask & (result.ridges < 255)
    assert mask.sum() > 0.9 * result.mask.sum()
    crest = world.surface.relief  # 1 on a ridge's crest
    assert np.corrcoef(crest[mask], result.ridges[mask].astype(float))[0, 1] < -0.7


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda f, a: (np.stack([f[0], f[1], a, f[3], f[4], f[5], f[6]]), a), "frame 3 is dark"),
        (lambda f, a: (np.stack([f[0], np.full_like(f[1], 1023)] + list(f[2:])), a), "frame 2 is saturated"),
        (lambda f, a: (f, a[:-1]), "ambient frame is"),
        (lambda f, a: (f[:, None], a), r"\(K, H, W\) stack"),
    ],
)
def test_unusable_frames_are_named(default_capture, change, message):
    _, ambient, frames, lights, _ = default_capture
    frames, ambient = change(frames, ambient)
    with pytest.raises(BadInput, match=message):
        reconstruct(frames, lights, bit_depth=10, ambient=ambient, pixel_pitch_mm=0.04)


def test_degenerate_lights_and_wrong_counts(default_capture):
    _, ambient, frames, lights, _ = default_capture
    coplanar = LightSet.distant(np.array([[1, 0, 1], [-1, 0, 1], [0.5, 0, 1], [0, 0, 1], [-0.5, 0, 1],
                                          [0.2, 0, 1], [0.7, 0, 1]], float))
    with pytest.raises(BadInput, match="degenerate"):
        reconstruct(frames, coplanar, bit_depth=10, ambient=ambient)
    with pytest.raises(BadInput, match="7 frames but 3 lights"):
        reconstruct(frames, lights.subset([0, 1, 2]), bit_depth=10, ambient=ambient, pixel_pitch_mm=0.04)
    with pytest.raises(BadInput, match="at least 3 lights"):
        reconstruct(frames[:2], lights.subset([0, 1]), bit_depth=10, ambient=ambient, pixel_pitch_mm=0.04)
    with pytest.raises(BadInput, match="need pixel_pitch_mm"):
        reconstruct(frames, lights, bit_depth=10, ambient=ambient)
    with pytest.raises(BadInput, match="gain maps"):
        reconstruct(frames, lights, bit_depth=10, ambient=ambient, pixel_pitch_mm=0.04,
                    gains=np.zeros_like(frames, dtype=np.float32))


def test_a_preview_integration_is_close_to_the_full_solve(default_capture):
    from appliance.pipeline.reconstruct import ReconstructionSettings

    _, ambient, frames, lights, result = default_capture
    preview = reconstruct(frames, lights, bit_depth=10, ambient=ambient, pixel_pitch_mm=0.04,
                          settings=ReconstructionSettings(integration="preview"))
    both = preview.mask & result.mask
    difference = preview.depth[both] - result.depth[both]
    assert np.sqrt(np.mean((difference - difference.mean()) ** 2)) < 0.012  # 12 um
