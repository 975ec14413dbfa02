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

import dataclasses
from collections.abc import Callable

import cv2
import numpy as np

from appliance.pipeline import parallel
from appliance.pipeline.integrate import bounding_box
from appliance.pipeline.symmetric3 import symmetric_adjugate

# Gauss-Newton rounds at most, and the update (pixels) below which it has converged.
MAX_ROUNDS = 8
CONVERGED_PX = 0.1
# The pixels the shifts are told from: at most about this many, on a lattice (more cost
# time: the shifts' precision is set by the model's own errors long before).
MAX_PIXELS = 8_000
# Pixels whose fit leaves this many times the median residual (per value beyond the
# three a normal takes) are left out of the round's sums.
OUTLIER_RESIDUALS = 3.0
# A finger that moved further than the ridges' linearisation reaches (about a quarter of
# a ridge period: 2-3 pixels RMS at 0.3 MP, 3.5 at 1.3 MP, where the ridges' pass did not
# converge) has its shifts told first from its shading alone: the frames blurred over this
# share of the finger's width (0.25 mm of a 16 mm finger), which leaves no ridge (2 % of
# a 0.55 mm period's contrast). The blur holds pixels in only where at least this share of
# what it averages is of pixels.
SHADING_SIGMA_SHARE = 1 / 64
SHADING_MIN_WEIGHT = 0.9
# Fewer grid pixels than this (a finger broken up by clipped spots) tell the shading's shifts poorly.
SHADING_MIN_PIXELS = 200
# A pixel's values tell a shift only beyond the three that fix its ``b``.
MIN_VALUES = 4
# Fewer frames tell no shift: of four values the robust solve drops the brightest, and the
# three left fix ``b`` alone (four LEDs of the small rig: unconverged after 15 rounds,
# shifts of 21 px found for a finger that moved 0.3).
MIN_FRAMES = 5
# Rows of a remap's map: OpenCV maps must be under 32767 wide.
_MAP_WIDTH = 4096

# ``fit(values, pixels)``: the robust solve of the values ``(K, n)`` at the pixels ``(n,)``
# (flat indices into the frames' box): which values it kept ``(K, n)`` bool,
# and its prediction of every value ``(K, n)``.
Fit = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclasses.dataclass(frozen=True)
class FrameShifts:
    """``frame_shifts``' answer.

    Attributes
    ----------
    shifts : (K, 2) float64
        (column, row) pixels: frame ``k`` shows the finger that far right of and below its
        mean pose; their mean is zero.
    rounds : int
        Gauss-Newton rounds, of every pass.
    converged : bool
        The last round moved no shift by ``CONVERGED_PX`` or more. When not, the shifts
        are the nearest the ridges' first pass found.
    from_shading : bool
        The ridges' first pass did not converge and the shifts were told first from the
        frames' shading (``SHADING_SIGMA_SHARE``), then refined on the ridges.
    """

    shifts: np.ndarray
    rounds: int
    converged: bool
    from_shading: bool


def frame_shifts(signal: np.ndarray, pixels: np.ndarray, light_matrix: np.ndarray, fit: Fit) -> FrameShifts:
    """Each frame's shift from the frames' mean pose (``FrameShifts``).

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

    A pass on the ridges that does not converge is followed by one on the frames'
    shading and a pass on the ridges from there; that is taken if it converged to a
    closer fit (a pass can also end unconverged next to the answer, its last steps
    swinging by a tenth of a pixel along a direction the frames hardly tell).
    """
    shifts, rounds, converged, misfit = _gauss_newton(signal, pixels, light_matrix, fit)
    shading = None if converged else _shading(signal, pixels)
    if shading is None:
        return FrameShifts(shifts, rounds, converged, False)
    blurred, kept, factor, places = shading
    coarse, coarse_rounds, *_ = _gauss_newton(blurred, kept, light_matrix, lambda values, at: fit(values, places[at]))
    refined, fine_rounds, refined_converged, refined_misfit = _gauss_newton(signal, pixels, light_matrix, fit,
                                                                            start=coarse * factor)
    rounds += coarse_rounds + fine_rounds
    if refined_converged and refined_misfit <= misfit:
        return FrameShifts(refined, rounds, True, True)
    return FrameShifts(shifts, rounds, False, False)


def _gauss_newton(signal: np.ndarray, pixels: np.ndarray, light_matrix: np.ndarray, fit: Fit, *,
                  start: np.ndarray | None = None) -> tuple[np.ndarray, int, bool, float]:
    """``frame_shifts``' one pass, from the shifts ``start`` (K, 2) (default none): the
    shifts, the rounds it took, whether they converged (``FrameShifts``) and the last
    round's misfit (the median over the pixels it told the shifts from of their mean
    square residual a value beyond three; infinite when none did)."""
    count = len(signal)
    rows, cols = np.nonzero(_lattice(pixels))
    places = rows * pixels.shape[1] + cols
    # Each frame with its two gradients as one 3-channel image: one lookup a frame a round.
    with_gradients = parallel.map_pieces(_with_gradients, list(signal))
    shifts = np.zeros((count, 2)) if start is None else start - start.mean(axis=0)
    mean_rows = np.kron(np.ones((1, count)), np.eye(2))
    # Single precision: the equations' sums run over some thousands of pixels.
    lights = np.asarray(light_matrix, dtype=np.float32)
    rounds = 0
    for rounds in range(1, MAX_ROUNDS + 1):
        def at_shifts(k: int) -> np.ndarray:
            # (3, n): the frame and its two gradients at the pixels moved by the frame's shift.
            return read_at(with_gradients[k], cols + shifts[k, 0], rows + shifts[k, 1]).T

        read = np.stack(parallel.map_pieces(at_shifts, range(count)))
        values, gradients = read[:, 0], read[:, 1:]
        valid, predicted = fit(values, places)
        residual, informative, misfits = _residuals(values, valid, predicted)
        if not informative.any():
            return shifts, rounds, False, np.inf
        misfit = float(np.median(misfits[informative]))
        gradients, residual = gradients[..., informative], residual[:, informative]
        normal = _normal_matrix(gradients, valid[:, informative], lights)
        # The shifts' mean held at zero: a penalty on it, scaled like the equations.
        normal += mean_rows.T @ mean_rows * (np.trace(normal) / (2 * count))
        right = np.einsum("kin,kn->ki", gradients, residual).reshape(-1).astype(np.float64)
        try:
            step = np.linalg.solve(normal, right).reshape(count, 2)
        except np.linalg.LinAlgError:  # too few pixels to tell the shifts
            return np.zeros((count, 2)), rounds, False, np.inf
        shifts -= step
        shifts -= shifts.mean(axis=0)
        if np.abs(step).max() < CONVERGED_PX:
            return shifts, rounds, True, misfit
    return shifts, rounds, False, misfit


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


def _residuals(values: np.ndarray, valid: np.ndarray,
               predicted: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The fit's residuals ``(K, n)`` (0 on the values it left out); ``(n,)`` bool: the
    pixels they tell the shifts from (a value to spare, and no outlier); and ``(n,)``
    each pixel's mean square residual a value beyond three."""
    residual = np.where(valid, values - predicted, np.float32(0.0))
    kept = valid.sum(axis=0)
    misfit = np.einsum("kn,kn->n", residual, residual) / np.maximum(kept - 3, 1)
    informative = kept >= MIN_VALUES
    if informative.any():
        informative &= misfit <= OUTLIER_RESIDUALS**2 * np.median(misfit[informative])
    return residual, informative, misfit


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


def _shading(signal: np.ndarray, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray, int, np.ndarray] | None:
    """The frames blurred until no ridge is left, on a grid coarser by ``factor``: ``(K,
    h', w')`` float32, the grid's pixels to tell shifts from ``(h', w')`` bool, the
    factor, and each grid pixel's middle as a flat index into the frames ``(h' w',)``
    (None if the finger is too small or too broken up for a grid).

    Only ``pixels`` are blurred in (normalised convolution): the same weights in every
    frame make each blurred value the lights' product with one blurred ``b``, so the
    blurred frames are as Lambertian as the frames, without the rim or a clip.
    """
    height, width = pixels.shape
    sigma = SHADING_SIGMA_SHARE * min(height, width)
    factor = max(1, int(sigma // 2))  # the blur sampled at about half its sigma
    rows, cols = height // factor, width // factor
    if min(rows, cols) < 16:
        return None
    cut = np.s_[: rows * factor, : cols * factor]

    def blurred(image: np.ndarray) -> np.ndarray:
        # Block means (OpenCV's area resize of an exact multiple), then the blur on their grid.
        small = cv2.resize(np.ascontiguousarray(image[cut]), (cols, rows), interpolation=cv2.INTER_AREA)
        return cv2.GaussianBlur(small, (0, 0), sigma / factor, borderType=cv2.BORDER_CONSTANT)

    weight = pixels.astype(np.float32)
    norm = blurred(weight)
    kept = norm >= SHADING_MIN_WEIGHT
    if np.count_nonzero(kept) < SHADING_MIN_PIXELS:
        return None
    scale = 1.0 / np.maximum(norm, np.float32(1e-6))
    frames = np.stack(parallel.map_pieces(lambda frame: blurred(frame * weight) * scale, list(signal)))
    middles = (np.arange(rows)[:, None] * factor + factor // 2) * width + (np.arange(cols) * factor + factor // 2)
    return frames, kept, factor, middles.ravel()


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


def cubic_weights(fraction: float) -> np.ndarray:
    """``(4,)`` float64: the bicubic's weights (OpenCV's: Keys' kernel, ``a = -0.75``) of
    the pixels at -1, 0, 1 and 2 about a place ``fraction`` (0 to 1) past pixel 0."""
    a, near, far = -0.75, fraction, 1.0 - fraction
    before = ((a * (near + 1) - 5 * a) * (near + 1) + 8 * a) * (near + 1) - 4 * a
    at = ((a + 2) * near - (a + 3)) * near * near + 1
    after = ((a + 2) * far - (a + 3)) * far * far + 1
    return np.array([before, at, after, 1.0 - before - at - after])


def shifted_read(frame: np.ndarray, window: tuple[slice, slice], shift: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``frame`` (H, W) read bicubically at every pixel of ``window`` (row and column
    slices) moved by ``shift`` (column, row pixels): ``(h, w)`` float32, as ``read_at``
    reads it, and the ``(h + 3, w + 3)`` frame pixels read (value ``(i, j)`` took those
    from ``(i, j)`` to ``(i + 3, j + 3)``; beyond the frame its edge repeats).

    One shift for every pixel makes the read a single 4 x 4 correlation: a third of
    ``cv2.remap``'s time for a window of a frame, and exact in the fraction, which remap
    rounds to 1/32 pixel.
    """
    whole = np.floor(shift).astype(int)
    height, width = frame.shape
    first_row, last_row = window[0].start + whole[1] - 1, window[0].stop + whole[1] + 2
    first_col, last_col = window[1].start + whole[0] - 1, window[1].stop + whole[0] + 2
    source = frame[max(first_row, 0) : min(last_row, height), max(first_col, 0) : min(last_col, width)]
    beyond = (max(-first_row, 0), max(last_row - height, 0), max(-first_col, 0), max(last_col - width, 0))
    if any(beyond):
        source = cv2.copyMakeBorder(source, *beyond, cv2.BORDER_REPLICATE)
    fraction = np.asarray(shift, dtype=float) - whole
    kernel = np.outer(cubic_weights(fraction[1]), cubic_weights(fraction[0])).astype(np.float32)
    values = cv2.filter2D(source.astype(np.float32), -1, kernel, anchor=(0, 0), borderType=cv2.BORDER_REPLICATE)
    return values[: last_row - first_row - 3, : last_col - first_col - 3], source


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
