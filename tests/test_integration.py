"""Normals to depth on analytic surfaces, for every solver."""

import numpy as np
import pytest

from appliance.errors import BadInput
from appliance.pipeline.integrate import DEPTH_TOLERANCE_PITCHES, INTEGRATION_METHODS, integrate_normals

PITCH = 0.05


def grid(shape=(120, 160)):
    rows, cols = shape
    x = (np.arange(cols) - (cols - 1) / 2) * PITCH
    y = ((rows - 1) / 2 - np.arange(rows)) * PITCH
    return np.meshgrid(x, y)


def normals_of(dz_dx, dz_dy):
    n = np.stack([-dz_dx, -dz_dy, np.ones_like(dz_dx)], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def sphere_cap():
    x, y = grid()
    radius = 5.0
    r2 = x**2 + y**2
    mask = r2 < 3.5**2
    z = np.sqrt(np.clip(radius**2 - r2, 1e-9, None))
    return normals_of(-x / z, -y / z), z, mask


def wavy_on_an_l_shaped_mask():
    """Ridge-like waves on a non-convex mask: the natural boundary must hold everywhere."""
    x, y = grid()
    z = 0.3 * np.sin(2 * x) * np.cos(1.5 * y) + 0.04 * np.cos(2 * np.pi * x / 0.45)
    dz_dx = 0.6 * np.cos(2 * x) * np.cos(1.5 * y) - 0.04 * 2 * np.pi / 0.45 * np.sin(2 * np.pi * x / 0.45)
    dz_dy = -0.45 * np.sin(2 * x) * np.sin(1.5 * y)
    mask = np.zeros(x.shape, bool)
    mask[10:110, 10:70] = True
    mask[70:110, 10:150] = True
    return normals_of(dz_dx, dz_dy), z, mask


@pytest.mark.parametrize("surface", [sphere_cap, wavy_on_an_l_shaped_mask])
@pytest.mark.parametrize("method", INTEGRATION_METHODS)
def test_recovers_the_surface(surface, method):
    normals, truth, mask = surface()
    depth = integrate_normals(normals, mask, pixel_pitch=PITCH, method=method)
    assert np.isnan(depth[~mask]).all() and np.isfinite(depth[mask]).all()
    assert abs(np.mean(depth[mask])) < 1e-9  # mean zero: the constant is the caller's
    error = depth[mask] - (truth[mask] - truth[mask].mean())
    # Discretisation error of the central-difference gradients only; the preview is
    # three iterations of the fast solver.
    limit_mm = 0.02 if method == "preview" else 0.005
    assert np.sqrt(np.mean(error**2)) < limit_mm, (method, np.sqrt(np.mean(error**2)))


def test_fast_solver_matches_the_direct_solve():
    normals, _, mask = wavy_on_an_l_shaped_mask()
    direct = integrate_normals(normals, mask, pixel_pitch=PITCH, method="direct")
    fast = integrate_normals(normals, mask, pixel_pitch=PITCH, method="dct-pcg")
    # The default stop: no pixel moved more than a fortieth of a pixel (1.25 um here).
    assert np.abs(fast[mask] - direct[mask]).max() < DEPTH_TOLERANCE_PITCHES * PITCH
    tight = integrate_normals(normals, mask, pixel_pitch=PITCH, depth_tolerance=1e-6)
    assert np.abs(tight[mask] - direct[mask]).max() < 1e-5


def test_a_good_start_needs_fewer_iterations_and_lands_on_the_same_depth(monkeypatch):
    import appliance.pipeline.integrate as integrate

    normals, truth, mask = wavy_on_an_l_shaped_mask()
    iterations = []
    solve = integrate._conjugate_gradients

    def counting(*args, **kwargs):
        solution, count = solve(*args, **kwargs)
        iterations.append(count)
        return solution, count

    monkeypatch.setattr(integrate, "_conjugate_gradients", counting)
    cold = integrate_normals(normals, mask, pixel_pitch=PITCH)
    guess = np.where(mask, truth + 3.0, np.nan)  # any constant offset
    warm = integrate_normals(normals, mask, pixel_pitch=PITCH, initial=guess)
    assert iterations[1] < iterations[0]
    assert np.abs(warm[mask] - cold[mask]).max() < 2 * DEPTH_TOLERANCE_PITCHES * PITCH


def test_depth_scales_with_the_pitch():
    normals, _, mask = sphere_cap()
    in_mm = integrate_normals(normals, mask, pixel_pitch=PITCH)
    in_px = integrate_normals(normals, mask, pixel_pitch=1.0)
    # The solve runs in single precision: rounding differs by nanometres between the scales.
    np.testing.assert_allclose(in_mm[mask], in_px[mask] * PITCH, atol=1e-5)


def test_a_mask_of_one_pixel_is_bad_input():
    normals, _, _ = sphere_cap()
    mask = np.zeros(normals.shape[:2], bool)
    mask[5, 5] = True
    with pytest.raises(BadInput, match="fewer than 2 pixels"):
        integrate_normals(normals, mask)


def test_unknown_method():
    normals, _, mask = sphere_cap()
    with pytest.raises(ValueError, match="unknown integration method"):
        integrate_normals(normals, mask, method="magic")


def test_the_median_level_shifts_the_same_depth_to_median_zero():
    normals, _, mask = wavy_on_an_l_shaped_mask()
    by_mean = integrate_normals(normals, mask, pixel_pitch=PITCH)
    by_median = integrate_normals(normals, mask, pixel_pitch=PITCH, level="median")
    assert abs(np.median(by_median[mask])) < 1e-9
    shift = by_mean[mask] - by_median[mask]
    assert np.ptp(shift) < 1e-9 and abs(shift[0]) > 1e-4  # one constant, and not zero here
    assert np.isnan(by_median[~mask]).all()
    with pytest.raises(ValueError, match="unknown depth level"):
        integrate_normals(normals, mask, level="mode")


def test_a_band_left_out_of_the_solve_takes_its_depth_from_the_rest_unbent_by_its_noise():
    # A cap steep at its edge (77°), as a finger's sides are.
    x, y = grid()
    r2 = x**2 + y**2
    mask = r2 < 3.9**2
    truth = np.sqrt(np.clip(4.0**2 - r2, 1e-9, None))
    normals = normals_of(-x / truth, -y / truth)
    band = mask & (r2 >= 3.75**2)  # three pixels wide, sloping 70-77°
    # As the steepest skin's normals are: flattened (blurred with the background) and noisy.
    rng = np.random.default_rng(7)
    noisy = normals.copy()
    noisy[band, 2] *= 1.5
    noisy[band] += rng.normal(0.0, 0.1, (int(band.sum()), 3))
    noisy /= np.linalg.norm(noisy, axis=-1, keepdims=True)

    def rms_error(depth: np.ndarray, where: np.ndarray) -> float:
        error = depth[where] - truth[where]
        return float(np.sqrt(np.mean((error - error.mean()) ** 2)))

    inner = mask & ~band
    weighed_all = integrate_normals(noisy, mask, pixel_pitch=PITCH)
    band_left_out = integrate_normals(noisy, mask, pixel_pitch=PITCH, weighed=inner)
    assert np.isfinite(band_left_out[mask]).all() and np.isnan(band_left_out[~mask]).all()
    # Measured: 0.4 um left out, 1.6 um weighed.
    assert rms_error(band_left_out, inner) < 0.001 and 3 * rms_error(band_left_out, inner) < rms_error(weighed_all, inner)
    # Inside, the same depth as a solve of the inner part alone; the band carried out
    # from it, each ring by its own gradients.
    alone = integrate_normals(noisy, inner, pixel_pitch=PITCH)
    np.testing.assert_allclose(band_left_out[inner], alone[inner], atol=1e-6)
    clean = integrate_normals(normals, mask, pixel_pitch=PITCH, weighed=inner)
    assert rms_error(clean, band) < 0.005


def test_a_mask_in_pieces_the_weighed_part_does_not_reach_is_solved_whole():
    normals, truth, mask = sphere_cap()
    pieces = mask.copy()
    pieces[58:62] = False  # two halves
    upper = pieces & (np.arange(mask.shape[0])[:, None] < 58)
    depth = integrate_normals(normals, pieces, pixel_pitch=PITCH, weighed=upper)
    np.testing.assert_array_equal(depth, integrate_normals(normals, pieces, pixel_pitch=PITCH))
