"""Lambertian photometric stereo with shadow, saturation and specular rejection.

Pixels are handled as columns: intensities are ``(K, N)`` for K lights and N pixels.
Everything is vectorised over pixels; the only Python loops run over validity patterns
(at most 2^K) or over lights.
"""

from __future__ import annotations

import dataclasses

import numpy as np

MIN_LIGHTS = 3


@dataclasses.dataclass(frozen=True)
class RejectionSettings:
    """Which measured values to leave out of the solve.

    shadow_fraction
        A value below this fraction of the pixel's brightest valid value is shadow.
    saturation_level
        Raw values at or above this are clipped.
    specular_rejection
        Rank-based rejection of the brightest value and, with 6 or more lights left,
        the darkest, followed by an outlier test against the Lambertian prediction.
    outlier_ratio
        A value more than this fraction above (specular) or below (cast shadow) the
        Lambertian prediction, relative to the pixel's brightest prediction, is dropped.
    min_lights
        Never keep fewer values than this (3 for Lambertian, 4 for the HK model).
    """

    shadow_fraction: float = 0.06
    saturation_level: float = np.inf
    specular_rejection: bool = True
    outlier_ratio: float = 0.12
    min_lights: int = MIN_LIGHTS


@dataclasses.dataclass(frozen=True)
class PixelSolution:
    """Per-pixel Lambertian solution for N pixels.

    scaled_normals : (N, 3) float64, ``rho * n``; zero where unsolved.
    valid : (K, N) bool, the values the solution used.
    solved : (N,) bool, at least ``MIN_LIGHTS`` values and a well-conditioned system.
    residual : (N,) float64, RMS of (measured - predicted) over the used values.
    """

    scaled_normals: np.ndarray
    valid: np.ndarray
    solved: np.ndarray
    residual: np.ndarray

    @property
    def albedo(self) -> np.ndarray:
        return np.linalg.norm(self.scaled_normals, axis=1)

    @property
    def normals(self) -> np.ndarray:
        rho = self.albedo
        out = np.zeros_like(self.scaled_normals)
        ok = rho > 0
        out[ok] = self.scaled_normals[ok] / rho[ok, None]
        return out

    @property
    def lights_used(self) -> np.ndarray:
        return self.valid.sum(axis=0) * self.solved


def initial_validity(
    intensities: np.ndarray,
    raw: np.ndarray,
    dark_floor: np.ndarray | float,
    settings: RejectionSettings,
) -> np.ndarray:
    """Values that are neither clipped nor in shadow, ``(K, N)`` bool.

    Parameters
    ----------
    intensities : (K, N) float
        Ambient-subtracted values divided by the light's irradiance factor.
    raw : (K, N) float
        The raw sensor values, for the saturation test.
    dark_floor : (K, N) or (N,) or float
        Ambient-subtracted values at or below this (in intensity units) are noise.
    """
    valid = raw < settings.saturation_level
    brightest = np.max(np.where(valid, intensities, 0.0), axis=0)
    valid &= intensities > settings.shadow_fraction * brightest
    valid &= intensities > dark_floor
    return valid


def rank_rejection(intensities: np.ndarray, valid: np.ndarray, *, min_lights: int) -> np.ndarray:
    """Drop the brightest valid value (specular), and the darkest with 6 or more left.

    Never leaves fewer than ``min_lights`` values; with 4 or 5 LEDs it shrinks
    accordingly (one dropped, or none).
    """
    count = valid.sum(axis=0)
    out = valid.copy()
    columns = np.arange(intensities.shape[1])
    drop_bright = count > min_lights
    brightest = np.argmax(np.where(valid, intensities, -np.inf), axis=0)
    out[brightest[drop_bright], columns[drop_bright]] = False
    drop_dark = count - 1 > min_lights + 1
    darkest = np.argmin(np.where(out, intensities, np.inf), axis=0)
    out[darkest[drop_dark], columns[drop_dark]] = False
    return out


def solve_distant(intensities: np.ndarray, valid: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least squares ``rho n`` per pixel for distant lights.

    Pixels sharing a validity pattern share one pseudo-inverse.

    Parameters
    ----------
    intensities : (K, N) float
    valid : (K, N) bool
    directions : (K, 3) float, unit vectors

    Returns
    -------
    scaled_normals : (N, 3) float64
    solved : (N,) bool
    """
    count, pixels = valid.shape
    weights = 1 << np.arange(count, dtype=np.int64)
    codes = weights @ valid.astype(np.int64)
    scaled = np.zeros((pixels, 3))
    solved = np.zeros(pixels, dtype=bool)
    order = np.argsort(codes, kind="stable")
    sorted_codes = codes[order]
    boundaries = np.flatnonzero(np.diff(sorted_codes)) + 1
    for group in np.split(order, boundaries):
        pattern = valid[:, group[0]]
        if pattern.sum() < MIN_LIGHTS:
            continue
        used = directions[pattern]
        singular = np.linalg.svd(used, compute_uv=False)
        if singular[-1] < 0.05 * singular[0]:
            continue  # the remaining lights nearly span a plane: the normal is undetermined
        scaled[group] = (np.linalg.pinv(used) @ intensities[np.ix_(pattern, group)]).T
        solved[group] = True
    return scaled, solved


def solve_per_pixel(
    intensities: np.ndarray, valid: np.ndarray, directions: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Least squares ``rho n`` per pixel with per-pixel light directions (near lights).

    Parameters
    ----------
    intensities : (K, N) float
    valid : (K, N) bool
    directions : (N, K, 3) float, unit vectors toward each light from each pixel

    Returns
    -------
    scaled_normals : (N, 3) float64
    solved : (N,) bool
    """
    weighted = directions * valid.T[..., None]
    normal_matrix = np.einsum("nki,nkj->nij", weighted, directions)
    rhs = np.einsum("nki,kn->ni", weighted, intensities)
    # Conditioning test on the normal matrix: the smallest eigenvalue relative to the largest.
    eigenvalues = np.linalg.eigvalsh(normal_matrix)
    solved = (valid.sum(axis=0) >= MIN_LIGHTS) & (eigenvalues[:, 0] > 0.0025 * eigenvalues[:, -1])
    scaled = np.zeros((valid.shape[1], 3))
    if solved.any():
        scaled[solved] = np.linalg.solve(normal_matrix[solved], rhs[solved][..., None])[..., 0]
    return scaled, solved


def _solve(intensities: np.ndarray, valid: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if directions.ndim == 2:
        return solve_distant(intensities, valid, directions)
    return solve_per_pixel(intensities, valid, directions)


def _predict(scaled_normals: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Lambertian prediction ``(K, N)`` of ``max(0, b . l)``."""
    if directions.ndim == 2:
        shading = directions @ scaled_normals.T
    else:
        shading = np.einsum("nki,ni->kn", directions, scaled_normals)
    return np.clip(shading, 0.0, None)


def _rms_residual(intensities: np.ndarray, predicted: np.ndarray, valid: np.ndarray) -> np.ndarray:
    squared = np.where(valid, (intensities - predicted) ** 2, 0.0).sum(axis=0)
    return np.sqrt(squared / np.maximum(valid.sum(axis=0), 1))


def outlier_rejection(
    intensities: np.ndarray,
    predicted: np.ndarray,
    candidates: np.ndarray,
    *,
    ratio: float,
    min_lights: int,
) -> np.ndarray:
    """Keep the candidate values that agree with the Lambertian prediction.

    A value is an outlier when it differs from its prediction by more than ``ratio``
    times the pixel's brightest prediction (above: a highlight; below: a cast shadow).
    Where that would leave fewer than ``min_lights`` values, the ``min_lights`` values
    closest to the prediction are kept instead.
    """
    scale = np.maximum(predicted.max(axis=0), 1e-12)
    deviation = np.abs(intensities - predicted) / scale
    keep = candidates & (deviation <= ratio)
    short = keep.sum(axis=0) < min_lights
    if short.any():
        ranked = np.argsort(np.where(candidates[:, short], deviation[:, short], np.inf), axis=0)
        fallback = np.zeros((candidates.shape[0], int(short.sum())), dtype=bool)
        np.put_along_axis(fallback, ranked[:min_lights], True, axis=0)
        keep[:, short] = fallback & candidates[:, short]
    return keep


def solve_lambertian(
    intensities: np.ndarray,
    raw: np.ndarray,
    directions: np.ndarray,
    *,
    dark_floor: np.ndarray | float = 0.0,
    settings: RejectionSettings = RejectionSettings(),
) -> PixelSolution:
    """Robust Lambertian normals for N pixels.

    Parameters
    ----------
    intensities : (K, N) float
        Ambient-subtracted values divided by each light's irradiance factor.
    raw : (K, N) float
        Raw sensor values (saturation test).
    directions : (K, 3) or (N, K, 3) float
        Unit light vectors: shared (distant lights) or per pixel (near lights).
    dark_floor : float or array broadcastable to (K, N)
        Values at or below this are noise, not light.

    Returns
    -------
    PixelSolution
        Without specular rejection, a plain solve on the shadow- and saturation-free values;
        with it, rank-based rejection for a robust first estimate, then an outlier test of
        every candidate value against that estimate and a final solve on the inliers.
    """
    candidates = initial_validity(intensities, raw, dark_floor, settings)
    if not settings.specular_rejection:
        scaled, solved = _solve(intensities, candidates, directions)
        predicted = _predict(scaled, directions)
        return PixelSolution(scaled, candidates, solved, _rms_residual(intensities, predicted, candidates))
    first_pass = rank_rejection(intensities, candidates, min_lights=settings.min_lights)
    scaled, solved = _solve(intensities, first_pass, directions)
    predicted = _predict(scaled, directions)
    inliers = outlier_rejection(
        intensities, predicted, candidates, ratio=settings.outlier_ratio, min_lights=settings.min_lights
    )
    inliers[:, ~solved] = first_pass[:, ~solved]
    final, final_solved = _solve(intensities, inliers, directions)
    # Where the refit is undetermined (the inliers span too little) keep the first pass.
    keep_first = solved & ~final_solved
    final[keep_first] = scaled[keep_first]
    inliers[:, keep_first] = first_pass[:, keep_first]
    final_solved |= solved
    predicted = _predict(final, directions)
    return PixelSolution(final, inliers, final_solved, _rms_residual(intensities, predicted, inliers))


def plain_least_squares(intensities: np.ndarray, directions: np.ndarray) -> PixelSolution:
    """Textbook least squares on every value, the baseline robust solves are compared with."""
    valid = np.ones(intensities.shape, dtype=bool)
    scaled, solved = _solve(intensities, valid, directions)
    predicted = _predict(scaled, directions)
    return PixelSolution(scaled, valid, solved, _rms_residual(intensities, predicted, valid))
