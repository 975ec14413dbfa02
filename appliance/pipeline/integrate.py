"""Normals to depth: least squares on the finger mask with natural boundary.

The finite-difference gradient equations between 4-neighbours inside the mask form
``D z = g``; the normal equations ``D^T D z = D^T g`` are a graph Laplacian ``L`` (the
5-point Laplacian with the mask's edges only), symmetric positive semi-definite. Depth is
fixed only up to a constant; solutions have mean zero.

The solve may weigh a part of the mask only (``weighed``: the finger less its steepest
rim, whose normals are the least true), the rest taking depth carried out from it
(``carry_out``).

The default solver is conjugate gradients preconditioned by a Poisson solve of the mask's
bounding rectangle with the discrete cosine transform. That rectangle's Laplacian equals
``L`` everywhere but next to the silhouette, so the preconditioned system differs from the
identity by a low-rank boundary term and CG converges in a handful of iterations, each
costing two FFT-sized transforms: no multigrid hierarchy to build. Everything works on
images of that rectangle: ``L`` is applied as a stencil (no sparse matrix is assembled),
and the transforms run on as many threads as the pipeline's other work
(``pipeline.threads``). It stops once an iteration moves no pixel's depth by more than
``depth_tolerance``, and starts from a guess when the caller has one (the near-light
alternation's coarse depth). ``"preview"`` stops after three iterations (micrometres
off); ``"multigrid"`` (pyamg) and ``"direct"`` (sparse LU) are the textbook references
and assemble the sparse matrix.
"""

from __future__ import annotations

import dataclasses
import functools

import cv2
import numpy as np

from appliance.errors import BadInput
from appliance.pipeline import blas
from appliance.pipeline import fft as sfft
from appliance.pipeline import parallel

# Slopes are clamped at about 84 degrees: beyond that n_z is noise and p, q explode.
MAX_SLOPE = 10.0
# Default stopping rule: no pixel's depth moved by more than this fraction of the pixel
# pitch in the last iteration (5 um at 0.02 mm, an eighth of a ridge's height). Measured
# against a sparse direct solve in double precision at 1.3 MP, that stop leaves every
# pixel within 1-5 um and 0.06-0.13 um RMS, after 6 iterations where a fortieth of the
# pitch took 8-12 for 0.26-0.31 um at worst: single precision's floor is 0.08 um RMS.
DEPTH_TOLERANCE_PITCHES = 0.25
# Relative residual at which the multigrid reference stops.
REFERENCE_TOLERANCE = 1e-4
# A weighed part of the mask (``integrate_normals``) is the mask less a rim: at least this share.
MIN_WEIGHED_SHARE = 0.75
# Every image of the solve (depth, residuals, transforms): depth of a few mm in single
# precision is exact to nanometres, and each pass over the rectangle costs half.
FLOAT = np.float32


def gradients_from_normals(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Surface gradients ``p = dz/dx`` and ``q = dz/dy`` (dimensionless), each ``(H, W)``.

    ``p = -n_x / n_z`` and ``q = -n_y / n_z`` with y up; NaN normals give NaN.
    """
    nz = np.maximum(normals[..., 2], 1.0 / MAX_SLOPE)

    def gradient(axis: int) -> np.ndarray:
        return np.clip(-normals[..., axis] / nz, -MAX_SLOPE, MAX_SLOPE)

    p, q = parallel.together(functools.partial(gradient, 0), functools.partial(gradient, 1))
    return p, q


def bounding_box(mask: np.ndarray) -> tuple[slice, slice]:
    """Row and column slices (of Python ints) of the smallest rectangle holding every True
    of ``mask`` (not empty)."""
    rows, cols = (np.flatnonzero(mask.any(axis=axis)) for axis in (1, 0))
    return slice(int(rows[0]), int(rows[-1]) + 1), slice(int(cols[0]), int(cols[-1]) + 1)


@dataclasses.dataclass(frozen=True, eq=False)
class MaskedGrid:
    """The mask's bounding rectangle, padded to fast transform lengths.

    ``rows``, ``cols`` are the slices of the bounding box in the image; the padded arrays
    hold it in their top-left corner. ``mask`` is the padded mask; ``right`` and ``down``
    mark the edges to the right and below a pixel whose two ends are both in the mask.
    """

    rows: slice
    cols: slice
    mask: np.ndarray
    right: np.ndarray
    down: np.ndarray

    @classmethod
    def around(cls, mask: np.ndarray) -> "MaskedGrid":
        rows, cols = bounding_box(mask)
        cropped = mask[rows, cols]
        # A size with small prime factors makes the transforms several times faster
        # (821 rows, a prime, is slow).
        shape = (sfft.next_fast_len(cropped.shape[0], real=True), sfft.next_fast_len(cropped.shape[1], real=True))
        padded = np.zeros(shape, dtype=bool)
        padded[: cropped.shape[0], : cropped.shape[1]] = cropped
        return cls(rows, cols, padded, padded[:, :-1] & padded[:, 1:], padded[:-1, :] & padded[1:, :])

    def crop(self, image: np.ndarray) -> np.ndarray:
        """``image`` (H, W) on the padded rectangle, zero off the mask."""
        return self.pad(image[self.rows, self.cols])

    def pad(self, window: np.ndarray, dtype=FLOAT) -> np.ndarray:
        """The bounding box's ``window`` on the padded rectangle, zero off the mask (NaN there too)."""
        out = np.zeros(self.mask.shape, dtype=dtype)
        rows, cols = window.shape
        np.copyto(out[:rows, :cols], window, where=self.mask[:rows, :cols])
        return out

    def uncrop(self, values: np.ndarray, out: np.ndarray, offset: float = 0.0) -> np.ndarray:
        """``values - offset`` on the padded rectangle written into the (H, W) image ``out``
        on the mask (the rest of ``out`` is left as it is); returns ``out``."""
        window = out[self.rows, self.cols]
        rows, cols = window.shape
        np.subtract(values[:rows, :cols], offset, out=window, where=self.mask[:rows, :cols], dtype=np.float64)
        return out

    def median(self, image: np.ndarray) -> float:
        """Median over the mask of a padded-rectangle image."""
        return float(np.median(image[self.mask]))

    @functools.cached_property
    def degree(self) -> np.ndarray:
        """Number of mask neighbours of each pixel (float, zero off the mask)."""
        # Counted in bytes, converted once: adding booleans to floats converts every time.
        degree = np.zeros(self.mask.shape, dtype=np.uint8)
        for edges, before, after in ((self.right, np.s_[:, :-1], np.s_[:, 1:]),
                                     (self.down, np.s_[:-1, :], np.s_[1:, :])):
            degree[before] += edges
            degree[after] += edges
        return degree.astype(FLOAT)

    def laplacian(self, z: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``L z`` by the 5-point stencil on the mask, for ``z`` zero off the mask.

        ``(L z)_i`` is the pixel's degree times ``z_i`` minus its neighbours' values;
        neighbours off the mask hold zero, so four shifted subtractions and one
        restriction to the mask do it, without temporaries (into ``out`` when given), on
        bands of rows on the pipeline's threads.
        """
        out = np.empty_like(z) if out is None else out
        rows = len(z)

        def band(part: slice) -> None:
            top, bottom = part.start, min(part.stop, rows)
            here, values = out[top:bottom], z[top:bottom]
            np.multiply(self.degree[top:bottom], values, out=here)
            here[:, :-1] -= values[:, 1:]
            here[:, 1:] -= values[:, :-1]
            below = min(bottom, rows - 1)  # the rows below this band's, to the last
            out[top:below] -= z[top + 1 : below + 1]
            above = max(top, 1)
            out[above:bottom] -= z[above - 1 : bottom - 1]
            np.multiply(here, self.mask[top:bottom], out=here)

        parallel.map_pieces(band, parallel.spans(rows, least=64))
        return out

    def divergence(self, p: np.ndarray, q: np.ndarray, pixel_pitch: float) -> np.ndarray:
        """``D^T g`` for gradients ``p, q`` (on the padded rectangle), the system's right side.

        The gradient between neighbours is the mean of their two gradients, times the pitch.
        Rows run against y, so a step down a row changes depth by ``-q * pitch``.
        """
        out = np.zeros(self.mask.shape, dtype=FLOAT)
        across = (0.5 * pixel_pitch) * (p[:, :-1] + p[:, 1:])
        across *= self.right
        out[:, 1:] += across
        out[:, :-1] -= across
        along = (-0.5 * pixel_pitch) * (q[:-1, :] + q[1:, :])
        along *= self.down
        out[1:, :] += along
        out[:-1, :] -= along
        return out

    def mean(self, image: np.ndarray) -> float:
        """Mean over the mask of a padded-rectangle image that is zero off the mask."""
        return float(image.sum(dtype=np.float64)) / int(self.mask.sum())


class RectanglePoisson:
    """The full-rectangle Neumann graph Laplacian's pseudo-inverse by DCT-II, on the mask.

    ``apply(r)`` returns ``R L_rect^+ R^T r`` with ``R`` the restriction to the mask's
    pixels: symmetric positive semi-definite, hence a valid CG preconditioner.
    """

    def __init__(self, grid: MaskedGrid) -> None:
        self.grid = grid
        height, width = grid.mask.shape
        eigen_rows = (2.0 - 2.0 * np.cos(np.pi * np.arange(height) / height)).astype(FLOAT)
        eigen_cols = (2.0 - 2.0 * np.cos(np.pi * np.arange(width) / width)).astype(FLOAT)
        # One outer sum and one reciprocal in place: two passes over the rectangle.
        self.inverse_eigen = np.add.outer(eigen_rows, eigen_cols)
        self.inverse_eigen[0, 0] = 1.0  # the constant mode: set to zero below
        np.reciprocal(self.inverse_eigen, out=self.inverse_eigen)
        self.inverse_eigen[0, 0] = 0.0

    def apply(self, residual: np.ndarray) -> np.ndarray:
        spectrum = sfft.dctn(residual, type=2, norm="ortho", workers=parallel.thread_count())
        spectrum *= self.inverse_eigen
        solved = sfft.idctn(spectrum, type=2, norm="ortho", workers=parallel.thread_count(), overwrite_x=True)
        np.multiply(solved, self.grid.mask, out=solved)
        return solved


# y += a x in one pass, in place on contiguous single-precision images (numpy's
# ``y += a * x`` makes a temporary the size of the rectangle and reads it back).
_AXPY = blas.get_blas_funcs("axpy", dtype=FLOAT)


def _add_scaled(target: np.ndarray, scale: float, source: np.ndarray) -> None:
    _AXPY(source.ravel(), target.ravel(), a=scale)


def _conjugate_gradients(grid: MaskedGrid, rhs: np.ndarray, start: np.ndarray, precondition, *,
                         depth_tolerance: float, max_iterations: int) -> tuple[np.ndarray, int]:
    """Preconditioned CG on the singular, consistent system, on padded-rectangle images.

    Stops once an iteration changes no pixel's depth by more than ``depth_tolerance``
    (with the preconditioner's fast convergence, the error left is of that order).
    """
    solution = start.astype(FLOAT, order="C")  # a copy: the caller's start stays
    residual = rhs - grid.laplacian(solution)
    preconditioned = precondition(residual)
    direction = preconditioned.copy()
    product = np.empty_like(direction)
    rho = np.vdot(residual, preconditioned)
    for iteration in range(1, max_iterations + 1):
        grid.laplacian(direction, out=product)
        curvature = np.vdot(direction, product)
        if not curvature > 0:  # converged to rounding: nothing left to reduce
            return solution, iteration
        step = float(rho / curvature)
        _add_scaled(solution, step, direction)
        if abs(step) * max(direction.max(), -direction.min()) <= depth_tolerance:
            return solution, iteration
        _add_scaled(residual, -step, product)
        preconditioned = precondition(residual)
        rho_next = np.vdot(residual, preconditioned)
        direction *= rho_next / rho
        direction += preconditioned
        rho = rho_next
    return solution, max_iterations


def masked_system(grid: MaskedGrid, rhs: np.ndarray):
    """The sparse matrix ``L`` and right side on the mask's pixels, for the reference solvers."""
    import scipy.sparse as sp  # only the references assemble a matrix

    index = np.full(grid.mask.shape, -1, dtype=np.int64)
    count = int(grid.mask.sum())
    index[grid.mask] = np.arange(count)
    first = np.concatenate([index[:, :-1][grid.right], index[:-1, :][grid.down]])
    second = np.concatenate([index[:, 1:][grid.right], index[1:, :][grid.down]])
    degree = np.bincount(first, minlength=count) + np.bincount(second, minlength=count)
    rows = np.concatenate([first, second, np.arange(count)])
    cols = np.concatenate([second, first, np.arange(count)])
    values = np.concatenate([-np.ones(len(first) * 2), degree.astype(float)])
    return sp.csr_matrix((values, (rows, cols)), shape=(count, count)), rhs[grid.mask]


INTEGRATION_METHODS = ("dct-pcg", "preview", "multigrid", "direct")
# Which statistic of the depth over the mask comes out zero.
DEPTH_LEVELS = ("mean", "median")
PREVIEW_ITERATIONS = 3
# Masks larger than this start CG from the solution on a grid COARSE_FACTOR times coarser.
COARSE_START_PIXELS = 50_000
COARSE_FACTOR = 4


def block_mean_gradients(p: np.ndarray, q: np.ndarray, mask: np.ndarray,
                         factor: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gradients and mask on blocks of ``factor x factor`` pixels.

    A block belongs to the coarse mask when any of its pixels is in the mask, so every
    pixel of the mask has a coarse value; its gradients are the mean over those pixels.
    """
    rows, cols = mask.shape
    shape = (-(-rows // factor) * factor, -(-cols // factor) * factor)

    def block_sum(image: np.ndarray) -> np.ndarray:
        padded = np.zeros(shape, dtype=np.float32)
        np.copyto(padded[:rows, :cols], image, where=mask)
        # Strided sums, columns then rows: five times faster than a reduction over the
        # reshaped block axes, whose innermost run is only ``factor`` long.
        across = padded[:, 0::factor].copy()
        for offset in range(1, factor):
            across += padded[:, offset::factor]
        total = across[0::factor].copy()
        for offset in range(1, factor):
            total += across[offset::factor]
        return total

    count = block_sum(np.ones(mask.shape, dtype=np.float32))
    inverse = 1.0 / np.maximum(count, 1.0)
    return block_sum(p) * inverse, block_sum(q) * inverse, count > 0


def _right_side(grid: MaskedGrid, p: np.ndarray, q: np.ndarray, pixel_pitch: float) -> np.ndarray:
    """``D^T g`` on ``grid``'s padded rectangle for gradients ``p, q`` on the mask's frame."""
    return grid.divergence(grid.crop(p.astype(FLOAT, copy=False)), grid.crop(q.astype(FLOAT, copy=False)), pixel_pitch)


def _dct_solution(grid: MaskedGrid, p: np.ndarray, q: np.ndarray, mask: np.ndarray, *, pixel_pitch: float,
                  method: str, depth_tolerance: float | None, start: np.ndarray | None) -> np.ndarray:
    """Preconditioned CG's depth on ``grid``'s padded rectangle (float32, zero off the mask,
    any constant), from ``start`` or, without one, from the coarse problem's solution."""
    if start is None and np.count_nonzero(mask) > COARSE_START_PIXELS:
        # The right side and the coarse problem's solution are independent: made at once.
        rhs, start = parallel.together(lambda: _right_side(grid, p, q, pixel_pitch),
                                       lambda: _coarse_start(grid, p, q, mask, pixel_pitch, method))
    else:
        rhs = _right_side(grid, p, q, pixel_pitch)
        start = np.zeros_like(rhs) if start is None else start
    tolerance = DEPTH_TOLERANCE_PITCHES * pixel_pitch if depth_tolerance is None else depth_tolerance
    solution, _ = _conjugate_gradients(
        grid, rhs, start, RectanglePoisson(grid).apply,
        depth_tolerance=0.0 if method == "preview" else tolerance,
        max_iterations=PREVIEW_ITERATIONS if method == "preview" else 100,
    )
    return solution


def _coarse_start(grid: MaskedGrid, p: np.ndarray, q: np.ndarray, mask: np.ndarray, pixel_pitch: float,
                  method: str) -> np.ndarray:
    """The problem solved on blocks of ``COARSE_FACTOR`` pixels, each block's depth given
    to its pixels on ``grid``'s padded rectangle (zero off the mask), in single precision."""
    coarse_p, coarse_q, coarse_mask = block_mean_gradients(p, q, mask, COARSE_FACTOR)
    coarse_grid = MaskedGrid.around(coarse_mask)
    coarse = _dct_solution(coarse_grid, coarse_p, coarse_q, coarse_mask, pixel_pitch=pixel_pitch * COARSE_FACTOR,
                           method=method, depth_tolerance=None, start=None)
    # Padded row i is the mask's row rows.start + i, in block (rows.start + i) // factor;
    # every pixel of the mask has its block in the coarse mask, the rest is zeroed.
    height, width = grid.mask.shape
    rows = (grid.rows.start + np.arange(height)) // COARSE_FACTOR - coarse_grid.rows.start
    cols = (grid.cols.start + np.arange(width)) // COARSE_FACTOR - coarse_grid.cols.start
    start = coarse.take(np.clip(rows, 0, coarse.shape[0] - 1), axis=0).take(np.clip(cols, 0, coarse.shape[1] - 1), axis=1)
    start *= grid.mask
    return start


def integrate_gradients(
    p: np.ndarray,
    q: np.ndarray,
    mask: np.ndarray,
    *,
    pixel_pitch: float = 1.0,
    method: str = "dct-pcg",
    depth_tolerance: float | None = None,
    initial: np.ndarray | None = None,
    level: str = "mean",
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Depth ``(H, W)`` float64 from gradients ``p = dz/dx``, ``q = dz/dy`` on ``mask``.

    NaN off the mask; the parameters are those of ``integrate_normals``, and ``out``, if
    given, an (H, W) float64 image to write the mask's depths into and return. Masks
    over ``COARSE_START_PIXELS`` without an ``initial`` guess start from the same problem
    on blocks of ``COARSE_FACTOR`` pixels (the smooth part of the error, which the
    rectangle's preconditioner leaves near the silhouette, is then mostly gone).
    """
    if method not in INTEGRATION_METHODS:
        raise ValueError(f"unknown integration method {method!r}; choose one of {INTEGRATION_METHODS}")
    if level not in DEPTH_LEVELS:
        raise ValueError(f"unknown depth level {level!r}; choose one of {DEPTH_LEVELS}")
    mask = np.asarray(mask, dtype=bool)
    if mask.sum() < 2:
        raise BadInput("the mask has fewer than 2 pixels: nothing to integrate")
    grid = MaskedGrid.around(mask)
    if method in ("dct-pcg", "preview"):
        solution = _dct_solution(grid, p, q, mask, pixel_pitch=pixel_pitch, method=method,
                                 depth_tolerance=depth_tolerance, start=None if initial is None else grid.crop(initial))
    else:
        solution = _reference_solution(grid, p, q, pixel_pitch=pixel_pitch, method=method)
    out = np.full(mask.shape, np.nan) if out is None else out
    # The level in double precision, after the (single-precision) solve.
    return grid.uncrop(solution, out, grid.mean(solution) if level == "mean" else grid.median(solution))


def _reference_solution(grid: MaskedGrid, p: np.ndarray, q: np.ndarray, *, pixel_pitch: float,
                        method: str) -> np.ndarray:
    """The sparse system's depth by a direct solve or multigrid, on ``grid``'s padded
    rectangle (float64, zero off the mask, any constant): the references for CG."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    matrix, vector = masked_system(grid, _right_side(grid, p, q, pixel_pitch))
    # A tiny diagonal shift makes the singular Laplacian definite for the textbook solvers.
    matrix = (matrix + sp.identity(matrix.shape[0], format="csr") * 1e-9).tocsr()
    if method == "direct":
        values = spla.spsolve(matrix.tocsc(), vector)
    else:
        import pyamg  # 0.2 s to import: only when this reference method is chosen

        hierarchy = pyamg.ruge_stuben_solver(matrix, max_coarse=500)
        values = hierarchy.solve(vector, tol=REFERENCE_TOLERANCE, accel="cg", maxiter=200)
    solution = np.zeros(grid.mask.shape)
    solution[grid.mask] = values
    return solution


def integrate_normals(
    normals: np.ndarray,
    mask: np.ndarray,
    *,
    pixel_pitch: float = 1.0,
    method: str = "dct-pcg",
    depth_tolerance: float | None = None,
    initial: np.ndarray | None = None,
    level: str = "mean",
    weighed: np.ndarray | None = None,
) -> np.ndarray:
    """Depth ``(H, W)`` float64 from normals on ``mask``, NaN off the mask.

    Parameters
    ----------
    normals : (H, W, 3) float
        Unit normals; only pixels in ``mask`` are read.
    mask : (H, W) bool
        One connected region (the finger).
    pixel_pitch : float
        Pixel size; depth comes out in its unit (mm, or pixels for 1.0).
    method : {"dct-pcg", "preview", "multigrid", "direct"}
        DCT-preconditioned CG (default), the same stopped after three iterations
        (preview), pyamg's Ruge-Stueben multigrid as CG preconditioner, or a sparse
        direct solve.
    depth_tolerance : float, optional
        CG stops once an iteration moves no pixel by more than this (unit of the depth);
        default ``DEPTH_TOLERANCE_PITCHES`` pixel pitches.
    initial : (H, W) float, optional
        A guess of the depth on the mask (any constant offset), for CG to start from.
    level : {"mean", "median"}
        The depth's mean or its median over the solved pixels is zero (the median taken
        here, on the solve's single-precision rectangle, costs a third of one over the image).
    weighed : (H, W) bool, optional
        The connected part of ``mask`` whose gradients the solve weighs (default: all of
        it; all of it too when the part holds under ``MIN_WEIGHED_SHARE`` of the mask, or
        leaves a piece of it out of reach); the rest of the mask, a band around it, takes
        its depth from it outwards (``carry_out``).
    """
    mask = np.asarray(mask, dtype=bool)
    if not mask.any():
        raise BadInput("the mask has fewer than 2 pixels: nothing to integrate")
    # Only the mask's bounding box is read or converted.
    rows, cols = bounding_box(mask)
    whole = mask[rows, cols]
    solved = whole
    if weighed is not None:
        solved = whole & weighed[rows, cols]
        if np.count_nonzero(solved) < MIN_WEIGHED_SHARE * np.count_nonzero(whole):
            solved = whole  # not a rim left out: carried out ring by ring, it would cost a solve per ring
    # NaN off the mask (a Reconstruction's normals) never reaches the solve: the gradients
    # are read through the mask, so no NaN-free copy of the normals is needed.
    p, q = gradients_from_normals(normals[rows, cols])
    depth = np.full(mask.shape, np.nan)
    solve_on = functools.partial(
        integrate_gradients, p, q, pixel_pitch=pixel_pitch, method=method, depth_tolerance=depth_tolerance,
        initial=None if initial is None else initial[rows, cols], level=level, out=depth[rows, cols],
    )
    solve_on(solved)
    # A weighed part that leaves a piece of the mask out of reach (a mask in pieces): the
    # mask is solved whole.
    if solved is not whole and not carry_out(depth[rows, cols], p, q, solved, whole, pixel_pitch=pixel_pitch):
        solve_on(whole)
    return depth


def carry_out(depth: np.ndarray, p: np.ndarray, q: np.ndarray, known: np.ndarray, mask: np.ndarray, *,
              pixel_pitch: float) -> bool:
    """Fill ``depth`` ``(H, W)`` float64 on ``mask`` beyond ``known`` in place, ring by ring
    outwards: each pixel the mean over its ``known`` 4-neighbours of their depth plus the
    step the gradients ``p``, ``q`` give (as in the solve's equations). Returns whether
    every pixel was reached (those no ring reaches stay as they are).

    For a band a few pixels wide around the solved part: the steepest skin's normals are
    several degrees off and its gradients large (6 at 80°), and weighed in the solve, as
    its natural boundary, they bend the depth of the whole finger.
    """
    height, width = mask.shape
    have = known & mask
    # The band's pixels, row by row: OpenCV finds them in a seventh of np.nonzero's time.
    band = cv2.findNonZero(np.not_equal(mask, have).view(np.uint8))
    if band is None:
        return True
    cols, rows = band.reshape(-1, 2).T  # (x, y) pairs
    half = 0.5 * pixel_pitch
    # (row step, column step, depth change per unit of the two pixels' summed gradient):
    # a step right adds p * pitch, a step down a row (against y) takes q * pitch away.
    steps = ((0, 1, p, -half), (0, -1, p, half), (1, 0, q, half), (-1, 0, q, -half))
    while rows.size:
        total = np.zeros(rows.size)
        count = np.zeros(rows.size, dtype=np.int8)
        for row_step, col_step, gradient, per_gradient in steps:
            # The neighbour at (row + row_step, col + col_step) reached this pixel by the
            # opposite step.
            r, c = rows + row_step, cols + col_step
            inside = (r >= 0) & (r < height) & (c >= 0) & (c < width)
            r, c = np.where(inside, r, rows), np.where(inside, c, cols)
            usable = inside & have[r, c]
            change = per_gradient * (gradient[rows, cols] + gradient[r, c])
            total += np.where(usable, depth[r, c] + change, 0.0)
            count += usable
        reached = count > 0
        if not reached.any():
            return False
        depth[rows[reached], cols[reached]] = total[reached] / count[reached]
        have[rows[reached], cols[reached]] = True
        rows, cols = rows[~reached], cols[~reached]
    return True
