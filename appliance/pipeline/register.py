"""The finger's moves between the LED frames, found from the frames themselves.

A finger held in the air trembles by some hundredths of a millimetre between the frames
of one capture (8 frames, 133 ms at 60 frames/s): half a pixel to a pixel at 1.3 MP.
Photometric stereo reads a pixel's normal from its K values, so a frame a pixel off mixes
one ridge's flank with its neighbour's: a tremor of 0.02 mm trebled the normals' mean
error at 1.3 MP (0.89 -> 2.8 degrees). No two frames look alike (each LED lights the
finger from its own side), so they cannot be matched to one another; what ties them
together is the model: aligned, a pixel's K values are the dot products of one vector
``b`` (albedo times normal) with the K lights.

Frame ``k`` is the aligned image seen shifted by ``s_k`` pixels. Linearised about the
current shifts, its value at pixel ``x`` is off by ``e_k . g_k(x)`` (``g_k`` its gradient,
``e_k`` the shift still to undo). Each pixel's ``b`` is eliminated by least squares over
the values the robust solve keeps there (``V``: no shadow, highlight or clipping; variable
projection): with ``Q_V = I - L_V L_V^+`` the projector off the span of those lights, the
shifts minimise ``sum_x |Q_V (r(x) - G(x) e)|^2``, ``r`` the values, ``G(x)`` (K, 2K) the
gradients, in normal equations of 2K unknowns whose right side is the fit's own residuals
against the gradients. A shift common to every frame leaves every pixel's values
consistent, so it cannot be seen: the solve holds the shifts' mean at zero, and the
registered frames show the finger at its mean pose. Gauss-Newton, the values and
gradients read at the shifted places between rounds, converges in three or four rounds to
a few hundredths of a pixel.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from appliance.pipeline import parallel
from appliance.pipeline.integrate import bounding_box
from appliance.pipeline.symmetric3 import symmetric_adjugate

# Gauss-Newton rounds at most, and the update (pixels) below which it has converged.
MAX_ROUNDS = 5
CONVERGED_PX = 0.1
# The pixels the shifts are told from: at most about this many, on a lattice (more cost
# time: the shifts' precision is set by the model's own errors long before).
MAX_PIXELS = 15_000
# Pixels whose fit leaves this many times the median residual (per value beyond the
# three a normal takes) are left out of the round's sums.
OUTLIER_RESIDUALS = 3.0
# A pixel's values tell a shift only beyond the three that fix its ``b``.
MIN_VALUES = 4
# Rows of a remap's map: OpenCV maps must be under 32767 wide.
_MAP_WIDTH = 4096

# ``fit(values, pixels)``: the robust solve of the values ``(K, n)`` at the pixels ``(n,)``
# (flat indices into the frames' box): which values it kept ``(K, n)`` bool, and its
# prediction of every value ``(K, n)``.
Fit = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def frame_shifts(signal: np.ndarray, pixels: np.ndarray, light_matrix: np.ndarray,
                 fit: Fit) -> tuple[np.ndarray, int, bool]:
    """Each frame's shift from the frames' mean pose, the Gauss-Newton rounds it took, and
    whether they converged.

    Parameters
    ----------
    signal : (K, h, w) float32
        Each frame's signal (ambient removed, flat-fielded) over the finger's box.
    pixels : (h, w) bool
        Pixels inside the finger, away from its rim, saturated in no frame.
    light_matrix : (K, 3) float
        Each light's direction times its irradiance at the finger, for the equations'
        matrix (its errors slow the convergence but do not move its end: the right side
        comes from ``fit``).
    fit : Fit
        The robust solve, at the shifted values.

    Returns
    -------
    shifts : (K, 2) float64
        (column, row) pixels: frame ``k`` shows the finger that far right of and below its
        mean pose; their mean is zero.
    rounds : int
    converged : bool
        The last round moved no shift by ``CONVERGED_PX`` or more (a finger that moved by
        several pixels may not get there in ``MAX_ROUNDS``: its shifts are the nearest found).
    """
    count = len(signal)
    rows, cols = np.nonzero(_lattice(pixels))
    places = rows * pixels.shape[1] + cols
    # Each frame with its two gradients as one 3-channel image: one lookup a frame a round.
    with_gradients = parallel.map_pieces(_with_gradients, list(signal))
    shifts = np.zeros((count, 2))
    mean_rows = np.kron(np.ones((1, count)), np.eye(2))
    # Single precision: the equations' sums run over some ten thousand pixels.
    lights = np.asarray(light_matrix, dtype=np.float32)
    rounds = 0
    for rounds in range(1, MAX_ROUNDS + 1):
        def at_shifts(k: int) -> np.ndarray:
            # (3, n): the frame and its two gradients at the pixels moved by the frame's shift.
            return read_at(with_gradients[k], cols + shifts[k, 0], rows + shifts[k, 1]).T

        read = np.stack(parallel.map_pieces(at_shifts, range(count)))
        values, gradients = read[:, 0], read[:, 1:]
        valid, predicted = fit(values, places)
        residual, informative = _residuals(values, valid, predicted)
        if not informative.any():
            return shifts, rounds, False
        gradients, residual = gradients[..., informative], residual[:, informative]
        normal = _normal_matrix(gradients, valid[:, informative], lights)
        # The shifts' mean held at zero: a penalty on it, scaled like the equations.
        normal += mean_rows.T @ mean_rows * (np.trace(normal) / (2 * count))
        right = np.einsum("kin,kn->ki", gradients, residual).reshape(-1).astype(np.float64)
        try:
            step = np.linalg.solve(normal, right).reshape(count, 2)
        except np.linalg.LinAlgError:  # too few pixels to tell the shifts
            return np.zeros((count, 2)), rounds, False
        shifts -= step
        shifts -= shifts.mean(axis=0)
        if np.abs(step).max() < CONVERGED_PX:
            return shifts, rounds, True
    return shifts, rounds, False


def mean_pose_mask(mask: np.ndarray, shifts: np.ndarray) -> np.ndarray:
    """``(H, W)`` bool: the pixels of ``mask`` that every frame, read at its shift ``(K,
    2)`` (``frame_shifts``), shows on the finger: where the finger is at its mean pose.

    A mask segmented from the moving frames holds every place the finger passed through
    (their brightest values); its pixels off the finger in some frame would read that
    frame's background. For a finger's convex outline, the pixels whose every shifted
    place is in the mask are its outline at the mean pose, in every direction.
    """
    rows, cols = bounding_box(mask)
    margin = int(np.ceil(np.abs(shifts).max())) + 1
    window = np.s_[max(rows.start - margin, 0) : rows.stop + margin, max(cols.start - margin, 0) : cols.stop + margin]
    inside = mask[window].astype(np.uint8) * np.uint8(255)
    kept = inside.copy()
    for shift in shifts:
        moved = np.array([[1.0, 0.0, shift[0]], [0.0, 1.0, shift[1]]])
        # Beyond the image the mask repeats its edge: the finger runs on past the frame.
        np.minimum(kept, cv2.warpAffine(inside, moved, inside.shape[::-1], flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                        borderMode=cv2.BORDER_REPLICATE), out=kept)
    out = np.zeros(mask.shape, dtype=bool)
    out[window] = kept >= 128
    return out


def _residuals(values: np.ndarray, valid: np.ndarray, predicted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The fit's residuals ``(K, n)`` (0 on the values it left out), and ``(n,)`` bool: the
    pixels they tell the shifts from (a value to spare, and no outlier)."""
    residual = np.where(valid, values - predicted, np.float32(0.0))
    kept = valid.sum(axis=0)
    misfit = np.einsum("kn,kn->n", residual, residual) / np.maximum(kept - 3, 1)
    informative = kept >= MIN_VALUES
    if informative.any():
        informative &= misfit <= OUTLIER_RESIDUALS**2 * np.median(misfit[informative])
    return residual, informative


def _normal_matrix(gradients: np.ndarray, valid: np.ndarray, lights: np.ndarray) -> np.ndarray:
    """``sum_x G(x)^T Q_V(x) G(x)`` ``(2K, 2K)`` over the pixels, ``V`` each pixel's kept values.

    With ``W`` the kept values' indicator, ``Q_V = W - W L S^-1 L^T W``, ``S = L^T W L``:
    a block-diagonal sum of the kept gradients' products, less ``A^T S^-1 A`` with
    ``A = L^T W G`` (3, 2K) a pixel, every pixel's 3 x 3 ``S`` inverted in closed form;
    ``lights`` is ``L`` (K, 3) float32, ``gradients`` (K, 2, n) and ``valid`` (K, n).
    """
    count, pixels = valid.shape
    weight = valid.astype(np.float32)
    weighted = gradients * weight[:, None, :]  # (K, 2, n)
    normal = np.zeros((2 * count, 2 * count))
    for k in range(count):
        block = np.s_[2 * k : 2 * k + 2]
        normal[block, block] = weighted[k] @ gradients[k].T
    # A[c] (2K, n): A[c, (k, i), x] = L[k, c] w_k g_ki(x)
    across = [(lights[:, c, None, None] * weighted).reshape(2 * count, pixels) for c in range(3)]
    products = [lights[:, a] * lights[:, b] for a, b in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))]
    entries = [product @ weight for product in products]  # S's six distinct entries, (n,) each
    co_a, co_b, co_c, co_d, co_e, co_f, determinant = symmetric_adjugate(*entries)
    inverse = [[co_a, co_b, co_c], [co_b, co_d, co_e], [co_c, co_e, co_f]]
    for c in range(3):
        solved = sum(across[d] * (inverse[c][d] / determinant) for d in range(3))
        normal -= across[c] @ solved.T
    return normal


def _lattice(pixels: np.ndarray) -> np.ndarray:
    """``pixels`` ``(h, w)`` bool thinned to at most about ``MAX_PIXELS`` on a regular lattice."""
    step = 1
    while np.count_nonzero(pixels[::step, ::step]) > MAX_PIXELS:
        step += 1
    thinned = np.zeros_like(pixels)
    thinned[::step, ::step] = pixels[::step, ::step]
    return thinned


def _with_gradients(image: np.ndarray) -> np.ndarray:
    """``(h, w, 3)`` float32: the image, its gradient along columns and along rows."""
    return cv2.merge([image, *(cv2.Sobel(image, cv2.CV_32F, dx, dy, ksize=3, scale=0.125) for dx, dy in ((1, 0), (0, 1)))])


def read_at(image: np.ndarray, cols: np.ndarray, rows: np.ndarray, *,
            interpolation: int = cv2.INTER_CUBIC) -> np.ndarray:
    """``image`` ``(h, w)`` or ``(h, w, C)`` interpolated at the fractional places ``(cols,
    rows)`` ``(n,)``: ``(n,)`` or ``(n, C)`` float32. Beyond the image its edge repeats: the
    finger runs on past the frame's bottom edge (zeros there would pull the last rows'
    values down, and the bicubic's overshoot push the next ones up)."""
    n = cols.size
    width = min(n, _MAP_WIDTH) or 1
    padded = -(-n // width) * width
    maps = [np.resize(np.asarray(places, np.float32), padded).reshape(-1, width) for places in (cols, rows)]
    out = cv2.remap(np.asarray(image, np.float32), *maps, interpolation, borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(padded, *image.shape[2:])[:n]
