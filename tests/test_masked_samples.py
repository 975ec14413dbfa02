"""The solve's samples made from the raw frames' masked pixels alone are those of the whole
frames' signal, and the segmentation's brightest value is the signal's maximum, with and
without gain maps."""

import numpy as np
import pytest

from appliance.camera_frame import pixel_grid_mm
from appliance.config import AppConfig
from appliance.hardware.simulated import SimulatedWorld
from appliance.pipeline.reconstruct import block_mean, brightest_signal, frame_signals, make_samples, masked_samples
from tests.conftest import SMALL_RIG

BIT_DEPTH = 10


@pytest.fixture(scope="module")
def capture():
    config = AppConfig(**SMALL_RIG)
    world = SimulatedWorld.from_config(config)
    ambient, frames = world.render_sequence()
    return frames, ambient.astype(np.float32), world.ground_truth()["mask"]


@pytest.mark.parametrize("with_gains", [False, True])
def test_masked_samples_are_those_of_the_whole_frames(capture, with_gains):
    frames, ambient, mask = capture
    gains = (1.0 + 0.2 * np.random.default_rng(3).random(frames.shape)).astype(np.float32) if with_gains else None
    level = 0.98 * (2**BIT_DEPTH - 1)
    lit, saturated = frame_signals(frames, gains, ambient, level)
    x, y = pixel_grid_mm(mask.shape, 0.064)
    whole = make_samples(lit, saturated, ambient, mask, x, y)
    masked = masked_samples(frames, gains, ambient, mask, level, x, y)
    for field in ("lit", "saturated", "dark_floor", "x", "y"):
        np.testing.assert_array_equal(getattr(masked, field), getattr(whole, field), err_msg=field)
    assert masked.lit.flags.c_contiguous and masked.lit.shape == (len(frames), int(mask.sum()))
    np.testing.assert_array_equal(brightest_signal(frames, gains, ambient), lit.max(axis=0))


def test_an_empty_mask_gives_no_samples(capture):
    frames, ambient, mask = capture
    samples = masked_samples(frames, None, ambient, np.zeros_like(mask), 1000.0, None, None)
    assert samples.lit.shape == (len(frames), 0) and samples.saturated.shape == (len(frames), 0)


@pytest.mark.parametrize("factor", [3, 4, 8])
def test_block_means_are_numpys_means_of_each_block(capture, factor):
    """The coarse grid's block means: exact for the frames' integer-valued signal (so the
    near-light start is what numpy's mean gives), within rounding for other values."""
    frames, ambient, _ = capture
    lit, _ = frame_signals(frames, None, ambient, 2**BIT_DEPTH)
    count, rows, cols = lit.shape
    whole = lit[:, : rows // factor * factor, : cols // factor * factor]
    blocks = whole.reshape(count, rows // factor, factor, cols // factor, factor)
    assert np.array_equal(block_mean(lit, factor), blocks.mean(axis=(-3, -1)))
    x, _ = pixel_grid_mm((rows, cols), 0.04)
    expected = x[: rows // factor * factor, : cols // factor * factor].reshape(
        rows // factor, factor, cols // factor, factor).mean(axis=(-3, -1))
    assert block_mean(x, factor).dtype == np.float64
    np.testing.assert_allclose(block_mean(x, factor), expected, rtol=1e-14, atol=1e-14)
