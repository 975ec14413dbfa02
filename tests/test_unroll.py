"""The unrolling's building blocks against their plain definitions."""

import numpy as np

from appliance.pipeline.quality import _quartiles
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
