"""Normals to depth: least squares on the finger mask with natural boundary.

The finite-difference gradient equations between 4-neighbours inside the mask form
``D z = g``; the normal equations ``D^T D z = D^T g`` are a graph Laplacian, symmetric
positive semi-definite, solved by conjugate gradients preconditioned with algebraic
multigrid. Depth is fixed only up to a constant; the solution has mean zero.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pyamg
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from appliance.errors import BadInput

# Slopes are clamped at about 84 degrees: beyond that n_z is noise and p, q explode.
MAX_SLOPE = 10.0


def gradients_from_normals(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Surface gradients ``p = dz/dx`` and ``q = dz/dy`` (dimensionless), each ``(H, W)``.

    ``p = -n_x / n_z`` and ``q = -n_y / n_z`` with y up; NaN normals give NaN.
    """
    nz = np.maximum(normals[..., 2], 1.0 / MAX_SLOPE)
    p = np.clip(-normals[..., 0] / nz, -MAX_SLOPE, MAX_SLOPE)
    q = np.clip(-normals[..., 1] / nz, -MAX_SLOPE, MAX_SLOPE)
    return p, q


@dataclasses.dataclass(frozen=True)
class MaskedSystem:
    """The masked Poisson system: ``laplacian @ z = rhs`` on the mask's pixels."""

    laplacian: sp.csr_matrix
    rhs: np.ndarray
    index: np.ndarray  # (H, W) int64, the unknown's number or -1 off the mask


def masked_system(p: np.ndarray, q: np.ndarray, mask: np.ndarray, pixel_pitch: float) -> MaskedSystem:
    """Assemble ``D^T D`` and ``D^T g`` for gradients ``p, q`` on ``mask``.

    The gradient between neighbours is the mean of their two gradients, times the pitch.
    Rows run against y, so a step down a row changes depth by ``-q * pitch``.
    """
    index = np.full(mask.shape, -1, dtype=np.int64)
    count = int(mask.sum())
    index[mask] = np.arange(count)
    right = mask[:, :-1] & mask[:, 1:]
    down = mask[:-1, :] & mask[1:, :]
    a_h, b_h = index[:, :-1][right], index[:, 1:][right]
    a_v, b_v = index[:-1, :][down], index[1:, :][down]
    g_h = pixel_pitch * 0.5 * (p[:, :-1][right] + p[:, 1:][right])
    g_v = -pixel_pitch * 0.5 * (q[:-1, :][down] + q[1:, :][down])
    first = np.concatenate([a_h, a_v])
    second = np.concatenate([b_h, b_v])
    difference = np.concatenate([g_h, g_v])  # z[second] - z[first]
    degree = np.bincount(first, minlength=count) + np.bincount(second, minlength=count)
    rows = np.concatenate([first, second, np.arange(count)])
    cols = np.concatenate([second, first, np.arange(count)])
    values = np.concatenate([-np.ones(len(first) * 2), degree.astype(float)])
    laplacian = sp.csr_matrix((values, (rows, cols)), shape=(count, count))
    rhs = np.bincount(second, weights=difference, minlength=count) - np.bincount(
        first, weights=difference, minlength=count
    )
    return MaskedSystem(laplacian, rhs, index)


def integrate_normals(
    normals: np.ndarray,
    mask: np.ndarray,
    *,
    pixel_pitch: float = 1.0,
    method: str = "multigrid",
    tolerance: float = 1e-7,
) -> np.ndarray:
    """Depth ``(H, W)`` float64 from normals on ``mask``, mean zero, NaN off the mask.

    Parameters
    ----------
    normals : (H, W, 3) float
        Unit normals; only pixels in ``mask`` are read.
    mask : (H, W) bool
        One connected region (the finger).
    pixel_pitch : float
        Pixel size; depth comes out in its unit (mm, or pixels for 1.0).
    method : {"multigrid", "direct"}
        Multigrid-preconditioned conjugate gradients (fast), or a sparse direct solve.
    tolerance : float
        Relative residual at which CG stops.
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.sum() < 2:
        raise BadInput("the mask has fewer than 2 pixels: nothing to integrate")
    p, q = gradients_from_normals(np.nan_to_num(normals))
    system = masked_system(p, q, mask, pixel_pitch)
    count = system.laplacian.shape[0]
    # A tiny diagonal shift makes the singular Laplacian definite; it pulls the mean to zero
    # and biases depth by far less than the sensor noise.
    shift = sp.identity(count, format="csr") * 1e-9
    matrix = (system.laplacian + shift).tocsr()
    if method == "direct":
        solution = spla.spsolve(matrix.tocsc(), system.rhs)
    elif method == "multigrid":
        hierarchy = pyamg.ruge_stuben_solver(matrix, max_coarse=500)
        solution = hierarchy.solve(system.rhs, tol=tolerance, accel="cg", maxiter=200)
    else:
        raise ValueError(f"unknown integration method {method!r}")
    solution -= solution.mean()
    depth = np.full(mask.shape, np.nan)
    depth[mask] = solution
    return depth
