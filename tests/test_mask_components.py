"""The finger mask's largest region keeps its holes filled and its bays open; the
segmentation's scale is numpy's percentile."""

import numpy as np
import pytest

from appliance.pipeline.mask import deepest_point, largest_component, percentile, without_rim


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.uint16])
@pytest.mark.parametrize("size", [1, 2, 7, 1001])
def test_percentile_is_numpys(dtype, size):
    values = (np.random.default_rng(size).random(size) * 1000).astype(dtype)
    for q in (0.0, 0.5, 50.0, 73.1, 99.5, 100.0):
        assert percentile(values, q) == pytest.approx(float(np.percentile(values, q)), rel=1e-6), (q, size, dtype)


def test_largest_region_with_holes_filled_and_bays_left_open():
    mask = np.zeros((40, 60), bool)
    mask[5:35, 5:45] = True          # the largest region
    mask[2:4, 50:58] = True          # a smaller one: dropped
    expected = mask.copy()
    expected[2:4, 50:58] = False
    mask[10:14, 10:14] = False       # a hole: filled
    mask[20:24, 30:34] = False       # another: filled
    mask[15:20, 40:45] = False       # a bay open at the region's edge: stays background
    mask[5:25, 20:22] = False        # a slot from the region's top edge: background too
    expected[15:20, 40:45] = False
    expected[5:25, 20:22] = False
    np.testing.assert_array_equal(largest_component(mask), expected)


def test_background_reaching_the_image_border_is_no_hole():
    mask = np.ones((20, 20), bool)
    mask[8:12, 8:12] = False         # enclosed: a hole
    mask[0:6, 3] = False             # a slot from the image's top border: background
    region = largest_component(mask)
    assert region[8:12, 8:12].all() and not region[0:6, 3].any()


def test_nothing_in_view_gives_an_empty_mask():
    assert not largest_component(np.zeros((10, 10), bool)).any()


def test_a_rim_taken_off_a_mask_with_a_pinhole_by_its_deepest_point_keeps_the_mask():
    # The deepest point is found on every fourth row and column: a pinhole next to it,
    # widened by the erosion, swallowed the seed, and the flood from it took the hole.
    yy, xx = np.mgrid[:200, :200]
    region = (((xx - 100) ** 2 + (yy - 100) ** 2) < 80**2).astype(np.uint8) * 255
    (x, y), _ = deepest_point(region)
    region[y, x + 1] = 0
    inner = without_rim(region, 0.0, rim_px=2) > 0
    assert inner.sum() > 0.9 * (region > 0).sum() and not inner[y, x + 1]
