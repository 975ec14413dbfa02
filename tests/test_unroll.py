"""The unrolling's building blocks against their plain definitions."""

import numpy as np

from appliance.pipeline.quality import _quartiles, block_figures
from appliance.pipeline.unroll import _interp_rows


def test_rows_interpolated_at_once_are_each_rows_own_interpolation():
    rng = np.random.default_rng(3)
    x = np.cumsum(rng.uniform(0.1, 1.0, (5, 40)), axis=1) + rng.uniform(-20, 20, (5, 1))
    y = rng.normal(size=(5, 40))
    valid = rng.random((5, 40)) > 0.3
    queries = np.sort(rng.uniform(x.min() - 1, x.max() + 1, (5, 25)), axis=1)
    together = _interp_rows(queries, x, y, valid)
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
