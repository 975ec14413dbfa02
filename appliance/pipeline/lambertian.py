"""Lambertian photometric stereo with shadow, saturation and specular rejection.

Pixels are handled as columns: intensities are ``(K, N)`` for K lights and N pixels.
Everything is vectorised over pixels; no Python loop runs over pixels or patterns, only
over blocks of pixels small enough for their K values to stay in cache while every rule
works on them.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from appliance.pipeline import parallel
from appliance.pipeline.symmetric3 import symmetric_adjugate

MIN_LIGHTS = 3
# A normal matrix L^T L whose determinant is below this times its trace cubed is too close
# to singular (lights spanning nearly a plane, about 0.002 in eigenvalue ratio) to solve.
MIN_CONDITION = 1e-5


def well_conditioned(determinant: np.ndarray, trace: np.ndarray) -> np.ndarray:
    return determinant > MIN_CONDITION * trace**3


@dataclasses.dataclass(frozen=True)
class RejectionSettings:
    """Which measured values to leave out of the solve.

    shadow_fraction
        A value below this fraction of the pixel's brightest valid value is shadow.
    specular_rejection
        Rank-based rejection of the brightest value and, with 6 or more lights left, the
        darkest, for a first estimate; then refinement rounds that drop values inside the
        specular cone and values inconsistent with the Lambertian prediction.
    specular_cone_deg
        A light whose half vector ``(l + v) / |l + v|`` lies within this angle of the
        estimated normal sees the skin's specular lobe and is dropped. It must stay below
        half the LEDs' angle from the view axis (22.5 deg for a 45 deg ring), or a pixel
        facing the camera would lose every light. 0 disables the test.
    outlier_above, outlier_below
        A value more than this fraction above (a highlight) or below (a cast shadow) its
        Lambertian prediction, relative to the pixel's brightest prediction, is dropped.
    refinement_rounds
        Rounds of (reject against the current estimate, solve again).
    min_lights
        Never keep fewer values than this (3 for Lambertian, 4 for the HK model).
    """

    shadow_fraction: float = 0.06
    specular_rejection: bool = True
    specular_cone_deg: float = 20.0
    outlier_above: float = 0.08
    outlier_below: float = 0.2
    refinement_rounds: int = 2
    min_lights: int = MIN_LIGHTS


@dataclasses.dataclass(frozen=True)
class PixelSolution:
    """Per-pixel Lambertian solution for N pixels.

    scaled_normals : (N, 3) float, ``rho * n``; zero where unsolved (float32 from float32
        inputs, like ``residual``).
    valid : (K, N) bool, the values the solution used.
    solved : (N,) bool, at least ``MIN_LIGHTS`` values and a well-conditioned system.
    residual : (N,) float, RMS of (measured - predicted) over the used values.
    known_albedo : (N,) float, optional: ``rho``, the scaled normals' lengths, when the
        solve has them already (it makes them while each block is in cache); ``albedo``
        works them out otherwise, once, when first read.
    """

    scaled_normals: np.ndarray
    valid: np.ndarray
    solved: np.ndarray
    residual: np.ndarray
    known_albedo: np.ndarray | None = None

    @classmethod
    def concatenate(cls, parts: list["PixelSolution"]) -> "PixelSolution":
        """The solutions of consecutive runs of pixels as one."""
        return cls(np.concatenate([part.scaled_normals for part in parts]),
                   np.concatenate([part.valid for part in parts], axis=1),
                   np.concatenate([part.solved for part in parts]),
                   np.concatenate([part.residual for part in parts]),
                   np.concatenate([part.albedo for part in parts]))

    # Worked out once, when first read (the plain baseline's timing never reads it), frozen
    # as the fields are.
    @functools.cached_property
    def albedo(self) -> np.ndarray:
        return _lengths(self.scaled_normals) if self.known_albedo is None else self.known_albedo

    @property
    def normals(self) -> np.ndarray:
        """Unit normals ``(N, 3)``, zero where unsolved (``0 / tiny``: no masked copies)."""
        return self.normals_of(slice(None))

    def normals_of(self, pixels: slice) -> np.ndarray:
        """``normals[pixels]``, made for those pixels alone."""
        rho = self.albedo[pixels]
        return self.scaled_normals[pixels] / np.maximum(rho, np.finfo(rho.dtype).tiny)[:, None]

    # Worked out once (the pipeline reads it three times), frozen as the fields are.
    @functools.cached_property
    def lights_used(self) -> np.ndarray:
        return counts(self.valid).astype(np.int64) * self.solved


def _lengths(vectors: np.ndarray) -> np.ndarray:
    """Length ``(N,)`` of each row of ``vectors`` ``(N, 3)``."""
    x, y, z = (vectors[:, axis] for axis in range(3))
    # Column by column: twice as fast as an einsum over the rows' three values.
    return np.sqrt(x * x + y * y + z * z)


def counts(valid: np.ndarray) -> np.ndarray:
    """Number of True values per pixel of a ``(K, N)`` bool array, ``(N,)`` uint8.

    A byte-wise sum: ten times faster than ``valid.sum(axis=0)``, and K is at most 255.
    """
    return np.add.reduce(valid.view(np.uint8), axis=0, dtype=np.uint8)


def initial_validity(
    intensities: np.ndarray,
    saturated: np.ndarray,
    dark_floor: np.ndarray | float,
    settings: RejectionSettings,
) -> np.ndarray:
    """Values that are neither clipped nor in shadow, ``(K, N)`` bool.

    Parameters
    ----------
    intensities : (K, N) float, non-negative
        Ambient-subtracted values divided by the light's irradiance factor.
    saturated : (K, N) bool
        Values the sensor clipped.
    dark_floor : (K, N) or (N,) or float
        Ambient-subtracted values at or below this (in intensity units) are noise.
    """
    valid = ~saturated
    brightest = (intensities * valid).max(axis=0)
    valid &= intensities > settings.shadow_fraction * brightest
    valid &= intensities > dark_floor
    return valid


def _first_of_ties(chosen: np.ndarray) -> np.ndarray:
    """``chosen`` (K, N) bool with only the first True of each pixel kept (in place).

    One pass down the K rows, remembering which pixels have had theirs: three byte-wise
    operations a row, cheaper than finding the tied pixels and gathering them.
    """
    seen = chosen[0].copy()
    for row in chosen[1:]:
        taken = row & seen
        seen |= row
        row ^= taken
    return chosen


# Larger than any intensity, small enough that adding it to one stays finite.
_FAR_ABOVE = 1e30


def rank_rejection(intensities: np.ndarray, valid: np.ndarray, *, min_lights: int) -> np.ndarray:
    """Drop the brightest valid value (specular), and the darkest with 6 or more left.

    Never leaves fewer than ``min_lights`` values; with 4 or 5 LEDs it shrinks
    accordingly (one dropped, or none). Of equal values the first LED's goes. Valid
    values must be positive (``initial_validity`` makes them so).
    """
    count = counts(valid)
    masked = intensities * valid
    brightest = _first_of_ties(masked == masked.max(axis=0))
    brightest &= count > min_lights
    out = valid & ~brightest
    # The left-out values raised far above the rest (the same sum as ``intensities +
    # (~out) * far``, without numpy's slow bool-times-float loop).
    raised = (~out).astype(intensities.dtype)
    raised *= np.asarray(_FAR_ABOVE, intensities.dtype)
    raised += intensities
    darkest = _first_of_ties(raised == raised.min(axis=0))
    darkest &= count > min_lights + 2
    out &= ~darkest
    return out


def _light_products(directions: np.ndarray) -> np.ndarray:
    """``(6, K)``: ``l_x l_x, l_x l_y, l_x l_z, l_y l_y, l_y l_z, l_z l_z`` of each shared light."""
    lx, ly, lz = directions.T
    return np.stack([lx * lx, lx * ly, lx * lz, ly * ly, ly * lz, lz * lz])


def _per_pixel_system(intensities: np.ndarray, weights: np.ndarray,
                      directions: np.ndarray) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
    """The six distinct entries of ``L_v^T L_v`` and the three of ``L_v^T I_v`` per pixel,
    for per-pixel directions ``(3, K, N)`` and weights ``(K, N)`` (1 where valid)."""
    lx, ly, lz = directions
    weighted = (weights * lx, weights * ly, weights * lz)

    def total(first: np.ndarray, second: np.ndarray) -> np.ndarray:
        return np.einsum("kn,kn->n", first, second)

    return ((total(weighted[0], lx), total(weighted[0], ly), total(weighted[0], lz),
             total(weighted[1], ly), total(weighted[1], lz), total(weighted[2], lz)),
            tuple(total(part, intensities) for part in weighted))


def _adjugate(entries: tuple[np.ndarray, ...], enough: np.ndarray) -> tuple[np.ndarray, ...]:
    """Cofactors of the symmetric matrices ``[[a b c] [b d e] [c e f]]`` (``entries``), the
    factor ``solved / determinant``, and ``solved``: ``enough`` values, well conditioned."""
    a, _, _, d, _, f = entries
    co_a, co_b, co_c, co_d, co_e, co_f, determinant = symmetric_adjugate(*entries)
    solved = enough & well_conditioned(determinant, a + d + f)
    # A solved system has a determinant well above zero; 1 / max(det, tiny) stays finite
    # elsewhere, and the factor ``solved`` zeroes those pixels without a masked copy.
    inverse = solved / np.maximum(determinant, np.finfo(determinant.dtype).tiny)
    return co_a, co_b, co_c, co_d, co_e, co_f, inverse, solved


# Up to this many shared (distant) lights, the adjugate of every subset of them is worked
# out once (1024 subsets at most) and each pixel looks up that of its valid values.
PATTERN_LIGHTS = 10


@functools.lru_cache(maxsize=16)
def _subset_adjugates(direction_bytes: bytes, dtype: str, count: int) -> tuple[np.ndarray, np.ndarray]:
    """``_adjugate`` of every subset of K shared lights: the seven factors ``(7, 2^K)`` and
    ``solved`` ``(2^K,)``; subset i holds LED k where bit k of i is set.

    Made by the same operations in the same precision as a pixel's own (the weights'
    product with the light products, then the adjugate), so a pixel's look-up is what it
    would compute itself.
    """
    directions = np.frombuffer(direction_bytes, dtype=dtype).reshape(count, 3)
    subsets = ((np.arange(2**count)[None, :] >> np.arange(count)[:, None]) & 1).astype(dtype)
    *factors, solved = _adjugate(tuple(_light_products(directions) @ subsets),
                                 subsets.sum(axis=0) >= MIN_LIGHTS)
    return np.stack(factors), solved


def solve_normal_equations(
    intensities: np.ndarray, valid: np.ndarray, directions: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Least squares ``rho n`` of every pixel over its valid values.

    Each pixel's 3x3 normal equations ``L_v^T L_v b = L_v^T I_v`` are solved in closed
    form (adjugate over determinant). With up to ``PATTERN_LIGHTS`` shared lights the
    adjugate depends only on which values are valid: each pixel looks it up by that bit
    pattern (its index is one product of the weights with powers of two), which halves the
    cost of forming and inverting every pixel's matrix, with the same result. Near lights
    give every pixel its own system.

    Parameters
    ----------
    intensities : (K, N) float
    valid : (K, N) bool
    directions : (K, 3) float or (3, K, N) float
        Unit vectors toward the lights: shared (distant lights) or per pixel (near
        lights, component-major).

    Returns
    -------
    scaled_normals : (3, N) float, component-major; zero where unsolved
    solved : (N,) bool
        At least three values and a well-conditioned system (``well_conditioned``).
    """
    weights = valid.astype(directions.dtype)
    count = len(weights)
    if directions.ndim == 3:
        entries, (rx, ry, rz) = _per_pixel_system(intensities, weights, directions)
        factors = _adjugate(entries, counts(valid) >= MIN_LIGHTS)
    else:
        rx, ry, rz = directions.T @ (weights * intensities)
        if count <= PATTERN_LIGHTS:
            table, table_solved = _subset_adjugates(directions.tobytes(), directions.dtype.str, count)
            # Exact in floating point: at most 2^10, sums of distinct powers of two.
            patterns = (np.exp2(np.arange(count, dtype=weights.dtype)) @ weights).astype(np.intp)
            factors = (*np.take(table, patterns, axis=1), table_solved[patterns])
        else:
            factors = _adjugate(tuple(_light_products(directions) @ weights), counts(valid) >= MIN_LIGHTS)
    co_a, co_b, co_c, co_d, co_e, co_f, inverse, solved = factors
    scaled = np.empty((3, len(inverse)), dtype=np.result_type(inverse, rx))
    term = np.empty_like(scaled[0])
    # Row by row ``(c1 rx + c2 ry + c3 rz) / determinant``, summed in that order (the
    # rounding of the whole-array form), without a temporary per product.
    for row, (first, second, third) in zip(scaled, ((co_a, co_b, co_c), (co_b, co_d, co_e), (co_c, co_e, co_f))):
        np.multiply(first, rx, out=row)
        row += np.multiply(second, ry, out=term)
        row += np.multiply(third, rz, out=term)
        row *= inverse
    return scaled, solved


def _shading(scaled_normals: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """``b . l`` for every light and pixel, ``(K, N)``; b (3, N), directions (K, 3) or (3, K, N)."""
    if directions.ndim == 2:
        return directions @ scaled_normals
    bx, by, bz = scaled_normals
    return directions[0] * bx + directions[1] * by + directions[2] * bz


def predicted_values(solution: PixelSolution, directions: np.ndarray, irradiance: np.ndarray) -> np.ndarray:
    """Every value ``(K, N)`` as the solution's model has it, ``irradiance * (b . l)``
    (unclipped), for the lights ``directions`` (K, 3) or (3, K, N) and ``irradiance``
    broadcastable to (K, N) it was solved with."""
    return irradiance * _shading(solution.scaled_normals.T, directions)


def _predict(scaled_normals: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Lambertian prediction ``(K, N)`` of ``max(0, b . l)``."""
    shading = _shading(scaled_normals, directions)
    return np.maximum(shading, 0.0, out=shading)


def _rms_residual(intensities: np.ndarray, predicted: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """RMS of (measured - predicted) over the valid values, ``(N,)``; ``predicted`` is overwritten."""
    difference = np.subtract(intensities, predicted, out=predicted)
    difference *= valid.astype(difference.dtype)  # numpy's bool-times-float loop is slower
    squared = np.einsum("kn,kn->n", difference, difference)
    return np.sqrt(squared / np.maximum(counts(valid), 1))


@functools.lru_cache(maxsize=16)
def _half_vectors(direction_bytes: bytes, dtype: str, count: int) -> np.ndarray:
    """Unit half vectors ``(K, 3)`` between K shared lights and the view axis, made in
    double precision and given in the lights' dtype (worked out once per light set; see
    ``half_vectors``)."""
    half = np.frombuffer(direction_bytes, dtype=dtype).reshape(count, 3).astype(np.float64) + (0.0, 0.0, 1.0)
    half /= np.linalg.norm(half, axis=1, keepdims=True)
    return half.astype(dtype)


def half_vectors(directions: np.ndarray) -> np.ndarray:
    """Unit half vectors ``(K, 3)`` of shared light ``directions`` ``(K, 3)``, in their dtype,
    made once per light set."""
    return _half_vectors(directions.tobytes(), directions.dtype.str, len(directions))


def specular_cone(
    scaled_normals: np.ndarray, directions: np.ndarray, cone_deg: float, *, shading: np.ndarray | None = None
) -> np.ndarray:
    """True where a light's half vector lies within ``cone_deg`` of the normal, ``(K, N)``.

    The camera looks along v = (0, 0, 1); the specular lobe of skin peaks where the normal
    bisects light and view, whatever the lobe's exact shape. With unit l the half vector
    is ``(l + v) / sqrt(2 (1 + l_z))``, so with ``b = rho n`` (``(3, N)``) the test reads
    ``b . l + b_z > cos(cone) sqrt(2 (1 + l_z)) |b|``: no normalised copies. ``shading``
    (``b . l``, ``(K, N)``) may be passed when the caller has it already (per-pixel
    directions; shared ones compare ``h . b`` with the lights' half vectors ``h``).
    """
    length = np.sqrt(np.einsum("jn,jn->n", scaled_normals, scaled_normals))
    if directions.ndim == 2:
        # Shared lights: their unit half vectors once, one product with b, one comparison.
        half = half_vectors(directions)
        cosine = np.asarray(np.cos(np.radians(cone_deg)), dtype=length.dtype)
        return half @ scaled_normals > cosine * length
    if shading is None:
        shading = _shading(scaled_normals, directions)
    lz = directions[2]
    reach = np.sqrt(2.0 * (1.0 + lz)).astype(shading.dtype) * (np.cos(np.radians(cone_deg)) * length)
    reach -= scaled_normals[2]
    return shading > reach


def consistent_values(
    intensities: np.ndarray,
    predicted: np.ndarray,
    candidates: np.ndarray,
    *,
    above: float,
    below: float,
    min_lights: int,
) -> np.ndarray:
    """Keep the candidate values that agree with the Lambertian prediction.

    A value is inconsistent when it lies more than ``above`` (a highlight) or ``below``
    (a cast shadow) times the pixel's brightest prediction away from its prediction. Where
    that leaves fewer than ``min_lights`` values, the ``min_lights`` candidates closest to
    the prediction are kept instead.
    """
    scale = np.maximum(predicted.max(axis=0), 1e-12)
    deviation = intensities - predicted
    keep = candidates & (deviation <= above * scale)
    keep &= deviation >= -below * scale
    short = counts(keep) < min_lights
    if short.any():
        ranked = np.argsort(np.where(candidates[:, short], np.abs(deviation[:, short]), np.inf), axis=0, kind="stable")
        fallback = np.zeros((candidates.shape[0], int(short.sum())), dtype=bool)
        np.put_along_axis(fallback, ranked[:min_lights], True, axis=0)
        keep[:, short] = fallback & candidates[:, short]
    return keep


# Pixels solved together: K rows of this many pixels and the temporaries of one block
# (0.5 MB each for 7 LEDs in float32) stay in cache, so the rules' passes cost little
# more than numpy's call overhead (smaller blocks pay more of it: 2048 is 20 % slower,
# whole arrays 40 %); and no temporary ever has the size of the whole stack. On the
# pipeline's two threads a block of 16k pixels held the GIL 29 % of its time (that call
# overhead), one of 32k 17 %: normals 2.3-2.9x -> 1.8-2.1x of plain least squares at 1.3 MP,
# idle (bench.reconstruct), for about 10 % more CPU on one thread.
BLOCK_PIXELS = 32768


def solve_lambertian(
    intensities: np.ndarray,
    saturated: np.ndarray,
    directions: np.ndarray,
    *,
    dark_floor: np.ndarray | float = 0.0,
    irradiance: np.ndarray | None = None,
    settings: RejectionSettings = RejectionSettings(),
) -> PixelSolution:
    """Robust Lambertian normals for N pixels.

    Parameters
    ----------
    intensities : (K, N) float
        Ambient-subtracted values (non-negative), divided by each light's irradiance
        factor unless ``irradiance`` is given.
    saturated : (K, N) bool
        Values the sensor clipped.
    directions : (K, 3) or (3, K, N) float
        Unit light vectors: shared (distant lights) or per pixel (near lights).
    dark_floor : float or array broadcastable to (K, N)
        Values at or below this are noise, not light (in the units of ``intensities``
        as given).
    irradiance : array broadcastable to (K, N), optional
        Irradiance factor of each light at each pixel; ``intensities`` and ``dark_floor``
        are divided by it block by block, so that no full-size quotient is made.

    Returns
    -------
    PixelSolution
        Without specular rejection, a plain solve on the shadow- and saturation-free values.
        With it, rank-based rejection gives a robust first estimate; each refinement round
        then drops, from the shadow- and saturation-free candidates, the values inside the
        specular cone of the current estimate and those inconsistent with its prediction,
        and solves again. A pixel whose refit is undetermined keeps its previous estimate.

    Every rule runs on blocks of ``BLOCK_PIXELS`` pixels: each pixel's K values are read
    from memory once, and all the rules work on them while they are in cache. The blocks
    are shared out among ``parallel.thread_count()`` threads.
    """
    count, pixels = intensities.shape
    dtype = np.result_type(intensities.dtype, directions.dtype, np.float32)
    floor = np.broadcast_to(dark_floor, (count, pixels))
    divisor = None if irradiance is None else np.broadcast_to(irradiance, (count, pixels))
    scaled = np.zeros((pixels, 3), dtype=dtype)
    valid = np.zeros((count, pixels), dtype=bool)
    solved = np.zeros(pixels, dtype=bool)
    residual = np.zeros(pixels, dtype=dtype)
    albedo = np.zeros(pixels, dtype=dtype)

    def solve_block(start: int) -> None:
        block = slice(start, start + BLOCK_PIXELS)
        values, noise = intensities[:, block].astype(dtype, copy=False), floor[:, block]
        if divisor is not None:
            values, noise = values / divisor[:, block], noise / divisor[:, block]
        lights = directions if directions.ndim == 2 else directions[:, :, block]
        block_scaled, valid[:, block], solved[block], residual[block] = _solve_block(
            values, saturated[:, block], noise, lights.astype(dtype, copy=False), settings)
        scaled[block] = block_scaled.T
        albedo[block] = _lengths(block_scaled.T)  # on the block's contiguous rows

    # Each block writes only its own pixels: the blocks run on the pipeline's threads.
    parallel.map_pieces(solve_block, range(0, pixels, BLOCK_PIXELS))
    return PixelSolution(scaled, valid, solved, residual, known_albedo=albedo)


def _solve_block(values: np.ndarray, saturated: np.ndarray, dark_floor: np.ndarray, directions: np.ndarray,
                 settings: RejectionSettings) -> tuple[np.ndarray, ...]:
    """``solve_lambertian`` on one block: scaled normals (3, n), values used, solved, residual."""
    candidates = initial_validity(values, saturated, dark_floor, settings)
    if not settings.specular_rejection:
        used = candidates
        scaled, solved = solve_normal_equations(values, used, directions)
    else:
        used = rank_rejection(values, candidates, min_lights=settings.min_lights)
        scaled, solved = solve_normal_equations(values, used, directions)
        for _ in range(settings.refinement_rounds):
            shading = _shading(scaled, directions)
            eligible = candidates
            if settings.specular_cone_deg > 0:
                eligible = candidates & ~specular_cone(scaled, directions, settings.specular_cone_deg, shading=shading)
            keep = consistent_values(
                values, np.maximum(shading, 0.0, out=shading), eligible,
                above=settings.outlier_above, below=settings.outlier_below, min_lights=settings.min_lights,
            )
            changed = (keep != used).any(axis=0)
            if not changed.any():  # every estimate stays: so would the next round's values
                break
            _refit_changed(values, keep, directions, changed, scaled, used, solved)
    return scaled, used, solved, _rms_residual(values, _predict(scaled, directions), used)


def _refit_changed(values: np.ndarray, keep: np.ndarray, directions: np.ndarray, changed: np.ndarray,
                   scaled: np.ndarray, used: np.ndarray, solved: np.ndarray) -> None:
    """Solve again on the values ``keep`` where they ``changed``; update the rest in place.

    ``scaled`` (3, n), ``used`` (K, n) and ``solved`` (n,) take the refit where it is
    determined; where it is not, the previous estimate and its values stay. A pixel whose
    values are those of its current estimate would get that estimate again; after the
    first refinement round that is most pixels, so when fewer than half changed only
    they are solved (gathered by ``np.compress``, which keeps rows contiguous).
    """
    if 2 * np.count_nonzero(changed) > len(changed):
        refit, refit_solved = solve_normal_equations(values, keep, directions)
        # The refit is exactly zero where undetermined, so the previous estimate stays
        # there by arithmetic: numpy's masked copy (``np.copyto(..., where=)``) of the
        # same selection is ten times slower.
        scaled *= ~refit_solved
        scaled += refit
        used &= ~refit_solved
        used |= keep & refit_solved
        solved |= refit_solved
        return
    index = np.flatnonzero(changed)
    lights = directions if directions.ndim == 2 else np.compress(changed, directions, axis=-1)
    part, part_solved = solve_normal_equations(np.compress(changed, values, axis=1),
                                               np.compress(changed, keep, axis=1), lights)
    taken = index[part_solved]
    scaled[:, taken] = np.compress(part_solved, part, axis=1)
    used[:, taken] = keep[:, taken]
    solved[taken] = True


def plain_least_squares(intensities: np.ndarray, directions: np.ndarray) -> PixelSolution:
    """Textbook least squares on every value, the baseline robust solves are compared with."""
    valid = np.ones(intensities.shape, dtype=bool)
    scaled, solved = solve_normal_equations(intensities, valid, directions)
    predicted = _predict(scaled, directions)
    return PixelSolution(scaled.T, valid, solved, _rms_residual(intensities, predicted, valid))
