"""The unrolling's building blocks against their plain definitions."""

import numpy as np
import pytest

from appliance.config import SceneConfig
from appliance.pipeline.finger_frame import roll_of_sections, sections, shaft_lines
from appliance.pipeline.quality import PEAK_SPREAD, _peak_radii, _quartiles, block_figures, print_quality
from appliance.pipeline.lines import interp_rows
from appliance.pipeline.unroll import SKIN_BAND_MM, SkinBands, _centre_line, finger_pitch, skin_bands, smooth_along_lines
from appliance.simulation.finger import finger_pattern, make_finger, truth_print

POSED_SHAPE, POSED_PITCH = (240, 320), 0.064


def test_rows_interpolated_at_once_are_each_rows_own_interpolation():
    rng = np.random.default_rng(3)
    x = np.cumsum(rng.uniform(0.1, 1.0, (5, 40)), axis=1) + rng.uniform(-20, 20, (5, 1))
    y = rng.normal(size=(5, 40))
    valid = rng.random((5, 40)) > 0.3
    queries = np.sort(rng.uniform(x.min() - 1, x.max() + 1, (5, 25)), axis=1)
    together = interp_rows(queries, x, y, valid)
    for k in range(5):
        on = valid[k]
        inside = (queries[k] >= x[k, on].min()) & (queries[k] <= x[k, on].max())
        np.testing.assert_allclose(together[k, inside], np.interp(queries[k, inside], x[k, on], y[k, on]), atol=1e-9)
        assert np.isnan(together[k, ~inside]).all()


def test_quartiles_are_numpys_percentiles():
    values = np.random.default_rng(4).integers(0, 256, (7, 4096)).astype(np.float32)
    low, high = _quartiles(values)
    expected = np.percentile(values, [25, 75], axis=1)
    np.testing.assert_array_equal(low, expected[0])
    np.testing.assert_array_equal(high, expected[1])


def _forked_stripes(period_px: float, fork_at: tuple[float, float], size: int = 64) -> tuple[np.ndarray, float]:
    """Vertical ridges ``period_px`` apart with a fork (one ridge splits in two) at
    ``fork_at`` (row, col), and the block's mean ridge period: the phase winds once around
    the fork, so the ridges close to it and below it are closer together than those above.
    The mean is of the local ridge frequency (the phase gradient over 2 pi), weighted as
    the block's power spectrum weighs it (by the square of the Hann window)."""
    rows, cols = np.mgrid[0:size, 0:size].astype(float)
    d_row, d_col = rows - fork_at[0], cols - fork_at[1]
    phase = 2 * np.pi * cols / period_px + np.arctan2(d_row, d_col)
    radius_sq = d_row**2 + d_col**2 + 1e-9
    local = np.hypot(2 * np.pi / period_px - d_row / radius_sq, d_col / radius_sq) / (2 * np.pi)
    weight = np.outer(np.hanning(size), np.hanning(size)) ** 2
    return (128 + 100 * np.cos(phase)).astype(np.uint8), 1.0 / float(np.average(local, weights=weight))


def test_block_period_of_ridges_with_a_fork_is_their_mean():
    # A minutia splits the block's spectral peak into a lobe above and one below the
    # ridges' frequency; the block's period must be that of all its ridges, not of one lobe.
    for shift in (0.0, 0.5, 1.0, 1.5, 2.0, 3.0):
        image, mean_period = _forked_stripes(9.0, (32.0 + shift, 32.0))
        blocks = block_figures(image, np.ones(image.shape, bool), pitch_mm=1.0, centres_px=np.array([[32, 32]]))
        assert abs(blocks.period_mm[0] / mean_period - 1) < 0.03


def _plain_peak_radius(block: np.ndarray, padded: int) -> float:
    """A block's ridge frequency by its definition: the power-weighted mean radius of its
    whole zero-padded spectrum, within PEAK_SPREAD of the highest peak between a quarter
    of the block and three pixels."""
    size = block.shape[0]
    windowed = (block - block.mean()) * np.outer(np.hanning(size), np.hanning(size))
    power = np.abs(np.fft.fft2(windowed, s=(padded, padded))) ** 2
    radius = np.hypot(*np.meshgrid(np.fft.fftfreq(padded), np.fft.fftfreq(padded), indexing="ij"))
    power = np.where((radius > 4.0 / size) & (radius < 1.0 / 3.0), power, 0.0)
    peak = radius.flat[np.argmax(power)]
    near = (radius > peak / PEAK_SPREAD) & (radius < peak * PEAK_SPREAD)
    return float((power * radius)[near].sum() / power[near].sum())


@pytest.mark.parametrize("zero_padding", [2, 4])
def test_block_frequencies_are_their_definition(zero_padding):
    rng = np.random.default_rng(5)
    rows, cols = np.mgrid[0:64, 0:64]
    blocks = np.stack([128 + 90 * np.cos(2 * np.pi * (cols * np.cos(angle) + rows * np.sin(angle)) / period)
                       + rng.normal(0, 20, (64, 64))
                       for period, angle in zip(rng.uniform(5, 14, 40), rng.uniform(0, np.pi, 40))]).astype(np.float32)
    # The last with ridges so close that the spread of its peak runs past the band.
    blocks[-1] = 128 + 90 * np.cos(2 * np.pi * cols / 3.2)
    radii = _peak_radii(blocks, 64, zero_padding)
    expected = [_plain_peak_radius(block.astype(float), 64 * zero_padding) for block in blocks]
    np.testing.assert_allclose(radii, expected, rtol=1e-5)


def test_the_summary_period_is_the_fourfold_padded_blocks():
    # The print's summary reads its blocks padded twofold (cheaper), the per-block figures
    # fourfold: on a rolled print their median periods agree to a hundredth of a percent.
    scene = SceneConfig()
    truth = truth_print(scene, finger_pattern(scene))
    summary = print_quality(truth.image, truth.mask, pitch_mm=truth.pitch_mm)
    blocks = block_figures(truth.image, truth.mask, pitch_mm=truth.pitch_mm)
    assert summary["usable_blocks"] == blocks.usable.sum() > 40
    assert abs(summary["ridge_period_mm"] / np.median(blocks.period_mm[blocks.usable]) - 1) < 2e-4

def _posed_finger(roll_deg: float, pitch_deg: float, **shape):
    """The default finger (15 mm wide, 6 mm high: a section flatter than round, unless
    ``shape`` says otherwise) posed on a small grid."""
    scene = SceneConfig(tip_offset_mm=2.0, roll_deg=roll_deg, pitch_deg=pitch_deg, **shape)
    return scene, make_finger(POSED_SHAPE, POSED_PITCH, scene)


# Bench finger 4 (bench.print_match): 14.41 x 6.84 mm, a section only 5 % longer than high,
# rolled -5.27 degrees. Taken as level (a floor of 8 % elongation), its print's tip was
# sheared by the roll times its sections' radius: 5 % off in period on the true surface.
NEARLY_ROUND = {"finger_width_mm": 14.41, "finger_height_mm": 6.84}


@pytest.mark.parametrize("roll_deg, pitch_deg, shape", [(0.0, 0.0, {}), (8.0, 4.0, {}), (-6.0, -3.0, {}),
                                                        (-5.27, 2.0, NEARLY_ROUND)])
def test_the_pose_is_found_from_the_surface_alone(roll_deg, pitch_deg, shape):
    _, surface = _posed_finger(roll_deg, pitch_deg, **shape)
    depth = np.where(surface.mask, surface.height_mm, np.nan)
    factor = max(1, int(round(SKIN_BAND_MM / POSED_PITCH)))
    pitch = finger_pitch(depth, surface.mask, pixel_pitch_mm=POSED_PITCH)
    assert abs(np.degrees(pitch) - pitch_deg) < 0.2
    cut = sections(depth, surface.mask, pitch_rad=pitch, pixel_pitch_mm=POSED_PITCH)
    bands = skin_bands(cut.depth, cut.mask, factor=factor)
    along = np.broadcast_to(bands.cols * POSED_PITCH, bands.valid.shape)
    heights = smooth_along_lines(bands.depth, bands.valid, positions_mm=along, step_mm=POSED_PITCH,
                                 line_step_mm=POSED_PITCH * factor)[0]
    shaft = shaft_lines(bands.valid, line_mm=POSED_PITCH * factor, pixel_pitch_mm=POSED_PITCH)
    assert shaft.sum() * POSED_PITCH * factor > 3.0
    roll = roll_of_sections(heights, bands.valid, bands.cols * POSED_PITCH, shaft)
    assert abs(np.degrees(roll) - roll_deg) < 0.3


def test_either_result_of_the_smoothing_alone_is_the_same_as_both():
    _, surface = _posed_finger(8.0, 4.0)
    depth = np.where(surface.mask, surface.height_mm, np.nan)
    positions = np.broadcast_to(np.arange(depth.shape[1]) * POSED_PITCH, depth.shape)
    both = smooth_along_lines(depth, surface.mask, positions_mm=positions, step_mm=POSED_PITCH)
    heights = smooth_along_lines(depth, surface.mask, positions_mm=positions, step_mm=POSED_PITCH, with_arc=False)
    arc = smooth_along_lines(depth, surface.mask, positions_mm=positions, step_mm=POSED_PITCH, with_heights=False)
    assert heights[1] is None and arc[0] is None
    assert np.array_equal(heights[0], both[0]) and np.array_equal(arc[1], both[1])
    assert np.ptp(both[1][surface.mask]) > 10.0  # arc lengths of a finger's width: something was fitted


def test_each_section_is_a_plane_across_the_pitched_axis():
    _, surface = _posed_finger(5.0, 4.0)
    depth = np.where(surface.mask, surface.height_mm, np.nan)
    cut = sections(depth, surface.mask, pitch_rad=np.radians(4.0), pixel_pitch_mm=POSED_PITCH)
    rows = np.broadcast_to(np.arange(cut.mask.shape[0])[:, None], cut.mask.shape)
    # The camera point of every sample, from its image row and the image's depth there...
    below = np.floor(cut.image_rows).astype(int)
    cols = np.broadcast_to(cut.left + np.arange(cut.mask.shape[1]), cut.mask.shape)
    whole = cut.mask & (below >= 0) & (below < POSED_SHAPE[0] - 1)
    whole[whole] &= surface.mask[below[whole], cols[whole]] & surface.mask[below[whole] + 1, cols[whole]]
    fraction = (cut.image_rows - below)[whole]
    z = (1 - fraction) * depth[below[whole], cols[whole]] + fraction * depth[below[whole] + 1, cols[whole]]
    y = ((POSED_SHAPE[0] - 1) / 2.0 - cut.image_rows[whole]) * POSED_PITCH
    eta = np.cos(np.radians(4.0)) * y + np.sin(np.radians(4.0)) * z
    # ... lies on its row's plane, and the sections give that point back.
    np.testing.assert_allclose(eta, cut.eta_mm(rows)[whole], atol=1e-6)
    back_y, back_z = cut.camera_yz(rows[whole], cut.depth[whole])
    np.testing.assert_allclose(back_y, y, atol=1e-5)
    np.testing.assert_allclose(back_z, z, atol=1e-5)
    # The sections hold the whole finger (a pixel pitch apart along its axis, not in y).
    columns = np.flatnonzero(surface.mask.any(axis=0))
    assert cut.left == columns[0] and cut.mask.shape[1] == columns[-1] + 1 - columns[0]
    assert cut.mask.any(axis=0).all()
    assert abs(cut.mask.sum() / surface.mask.sum() - 1) < 0.05


def test_a_level_finger_is_cut_along_the_image_rows():
    _, surface = _posed_finger(0.0, 0.0)
    depth = np.where(surface.mask, surface.height_mm, np.nan)
    cut = sections(depth, surface.mask, pitch_rad=0.0, pixel_pitch_mm=POSED_PITCH)
    rows = cut.first_row + np.arange(cut.mask.shape[0])
    cols = np.s_[cut.left : cut.left + cut.mask.shape[1]]
    np.testing.assert_allclose(cut.image_rows, np.broadcast_to(rows[:, None], cut.image_rows.shape), atol=1e-4)
    np.testing.assert_array_equal(cut.mask, surface.mask[rows, cols])
    np.testing.assert_allclose(cut.depth[cut.mask], depth[rows, cols][cut.mask], atol=1e-6)


def test_a_round_section_has_no_roll_to_tell():
    across = np.linspace(-5.5, 5.5, 200)
    heights = np.sqrt(36.0 - across**2)
    rows = np.repeat(heights[None, :], 12, axis=0)
    assert roll_of_sections(rows, np.ones(rows.shape, bool), across, np.ones(12, bool)) == 0.0


def test_a_band_whose_slopes_give_no_crossing_leaves_the_centre_line_finite():
    # Found by search: the band's last rising and first falling samples (by count) have the
    # same slope, so there is no crossing between them to interpolate to. At 5 MP one such
    # band made the centre line NaN and the print failed.
    heights = np.array([[-2.0, -3.0, -3.0, -3.0, -3.0, -5.0, -7.0, -9.0, -11.0, -10.0, -10.0, -9.0]])
    valid = np.ones_like(heights, dtype=bool)
    bands = SkinBands(depth=heights, count=valid.astype(float), factor=1, top=0, left=0)
    with np.errstate(divide="raise", invalid="raise"):
        centre = _centre_line(heights, valid, bands, 0.0, valid, pixel_pitch_mm=1.0)
    assert np.isfinite(centre).all()
