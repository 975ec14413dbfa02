"""Per-pixel HK fit: projected Newton's method with a backtracking line search.

Every pixel is an independent 4-unknown problem ``(p, q, rho, s)``; all pixels still
iterating advance together (batched 4x4 eigen-decompositions, no loop over pixels).
The Hessian is Jacobi-scaled; where it is positive definite the step is the exact
Newton step (batched Cholesky), elsewhere its eigenvalues are replaced by their absolute
values, floored, so that every step is a descent direction. ``s >= 0`` and
``rho >= 1e-6 * rho_start > 0`` are kept by projected Newton (an unknown on, or stepping
across, its bound is held there while the others take the Newton step); ``n_z > 0`` is
kept by the gradient chart. Pixels that the HK term
explains alone do end on the rho bound, so it has to be a bound the fit can reach and
converge on, not a barrier it approaches forever.

A pixel that has too few values, an unusable start, diverges, ends ill-conditioned,
stalls or hits the iteration cap gets its Lambertian start back and is flagged.
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Callable

import numpy as np

from appliance.hk_study.chart import gradients_from_normals, normals_from_gradients
from appliance.hk_study.energy import energy, energy_derivatives, lambertian_energy
from appliance.hk_study.model import UNKNOWN_COUNT
from appliance.hk_study.parameters import Fresnel, Model, SkinParameters, check_options

_P, _Q, _RHO, _S = range(UNKNOWN_COUNT)

_ARMIJO_SLOPE = 1e-4
# A decrement this small relative to the energy is below what float64 can still
# decrease: the pixel is as converged as it can get, whatever the tolerance.
_ROUNDOFF_DECREMENT = 64.0 * np.finfo(float).eps
_MAX_BACKTRACKS = 40
# Relative floor of the scaled Hessian's eigenvalues: where a direction is flat the
# step along it is bounded by the slope cap below instead of blowing up.
_EIGENVALUE_FLOOR = 1e-12
# Largest change of p or q in one step; far from the optimum the quadratic model says
# little, and a slope change of 0.5 is ~25° of tilt near the view axis.
_MAX_SLOPE_STEP = 0.5
# Lower bound of rho as a fraction of its start: keeps rho > 0 but reachable.
_RHO_FLOOR_FRACTION = 1e-6
_BOUNDED = np.array([_RHO, _S])


class FitStatus(enum.IntEnum):
    """Outcome of one pixel's fit; anything but CONVERGED falls back to Lambertian."""

    CONVERGED = 0
    TOO_FEW_VALUES = 1  # fewer valid, finite values than the 4 unknowns
    INVALID_START = 2  # Lambertian start not finite, rho <= 0 or tilt beyond the limit
    DIVERGED = 3  # left the finite numbers or tilted beyond the limit
    ILL_CONDITIONED = 4  # converged where the Hessian is singular, indefinite or near it
    ITERATION_CAP = 5
    STALLED = 6  # the line search found no decrease before convergence


_FITTING = -1  # status of a pixel still iterating


@dataclasses.dataclass(frozen=True)
class HKFit:
    """Result of :func:`fit_hk` for N pixels. Never NaN or inf.

    Attributes
    ----------
    normals : ndarray, (N, 3), float64
        Unit normals, ``n_z > 0`` where fitted; the Lambertian start where ``fallback``.
    rho : ndarray, (N,), float64
        Lambertian albedo, in the units of the intensities.
    strength : ndarray, (N,), float64
        sigma_q (Model 1; units of rho per mm) or L_i (Model 2; units of rho); 0 where
        ``fallback``.
    energy : ndarray, (N,), float64
        ``sum_k w_k (L_r,k - I_k)^2`` of the returned parameters over the valid values;
        for a fallback pixel its Lambertian energy.
    converged : ndarray, (N,), bool
        The Newton decrement fell below the tolerance.
    fallback : ndarray, (N,), bool
        The Lambertian start was returned instead of an HK fit.
    iterations : ndarray, (N,), int64
        Newton steps taken.
    status : ndarray, (N,), int8
        :class:`FitStatus` of each pixel.
    model, fresnel, params
        The model the fit used, for the record.
    """

    normals: np.ndarray
    rho: np.ndarray
    strength: np.ndarray
    energy: np.ndarray
    converged: np.ndarray
    fallback: np.ndarray
    iterations: np.ndarray
    status: np.ndarray
    model: Model
    fresnel: Fresnel
    params: SkinParameters


def fit_hk(
    intensities: np.ndarray,
    lights: np.ndarray,
    valid: np.ndarray,
    start_normals: np.ndarray,
    start_rho: np.ndarray,
    *,
    params: SkinParameters,
    model: Model,
    fresnel: Fresnel = "report",
    initial_strength: float | np.ndarray | None = None,
    max_iterations: int = 50,
    tolerance: float = 1e-16,
    max_condition: float = 1e10,
    max_tilt_rad: float = np.radians(88.0),
    on_iteration: Callable[[int, np.ndarray], None] | None = None,
) -> HKFit:
    """Fit the HK model to every pixel, starting from its Lambertian solution.

    Parameters
    ----------
    intensities : ndarray, (N, K), float
        Ambient-subtracted values divided by LED intensity; non-finite values are
        treated as invalid.
    lights : ndarray, (K, 3) or (N, K, 3), float
        Unit vectors from the surface toward the LEDs (distant, or per pixel).
    valid : ndarray, (N, K), bool
        Values to fit (specular, shadowed and saturated ones excluded).
    start_normals : ndarray, (N, 3), float
        Lambertian unit normals.
    start_rho : ndarray, (N,), float
        Lambertian albedo.
    params : SkinParameters
        Parameter set, e.g. ``PARAMETER_SET_A``.
    model : {1, 2}
        1: fit sigma_q freely; 2: fit L_i with Fresnel transmission.
    fresnel : {"report", "physical"}
        Form of T12·T21 in Model 2.
    initial_strength : float or ndarray (N,), optional
        Starting sigma_q or L_i; must be > 0 so the fit starts off the bound.
        Default ``0.01 * start_rho``, negligible against the Lambertian term.
    max_iterations : int
        Newton steps per pixel at most; a pixel not converged by then falls back.
    tolerance : float
        Converged when the Newton decrement ``-g . d`` is at most ``tolerance`` times
        the pixel's signal energy ``sum_k w_k I_k^2`` (parameters then have about
        ``sqrt(tolerance)`` relative error), or too small against the energy for
        float64 to decrease it further.
    max_condition : float
        Largest acceptable condition number of the Jacobi-scaled Hessian at the
        solution; beyond it the pixel counts as ill-conditioned and falls back.
    max_tilt_rad : float
        Largest angle between normal and view axis, radians; beyond it the fit has
        diverged (and a start beyond it is not fitted).
    on_iteration : callable, optional
        Called after every Newton iteration as ``on_iteration(iteration, energy)``
        with the current ``(N,)`` energies of all pixels (fitted or not).

    Returns
    -------
    HKFit
    """
    check_options(model, fresnel)
    intensities = np.asarray(intensities, dtype=np.float64)
    lights = np.asarray(lights, dtype=np.float64)
    start_normals = np.asarray(start_normals, dtype=np.float64)
    start_rho = np.asarray(start_rho, dtype=np.float64)
    pixel_count = intensities.shape[0]
    _check_shapes(intensities, lights, valid, start_normals, start_rho)
    usable = np.asarray(valid, dtype=bool) & np.isfinite(intensities)
    measured = np.where(usable, intensities, 0.0)
    fallback_normals, fallback_rho = _sanitised_start(start_normals, start_rho)
    fallback_energy = lambertian_energy(fallback_normals, fallback_rho, measured, lights, usable)
    model_options = {"params": params, "model": model, "fresnel": fresnel}

    unknowns, status = _starting_point(start_normals, start_rho, usable, initial_strength, max_tilt_rad)
    lower_bounds = np.stack([_RHO_FLOOR_FRACTION * unknowns[:, _RHO], np.zeros(pixel_count)], axis=1)
    signal = np.sum(measured * measured, axis=1)
    current_energy = fallback_energy.copy()
    iterations = np.zeros(pixel_count, dtype=np.int64)

    active = np.flatnonzero(status == _FITTING)
    current_energy[active] = energy(
        unknowns[active], measured[active], _rows(lights, active), usable[active], **model_options
    )
    for iteration in range(max_iterations + 1):
        if active.size == 0:
            break
        pixel_lights = _rows(lights, active)
        value, gradient, hessian = energy_derivatives(
            unknowns[active], measured[active], pixel_lights, usable[active], **model_options
        )
        direction, decrement, held = _projected_newton_direction(
            unknowns[active], lower_bounds[active], gradient, hessian
        )
        done = (decrement <= tolerance * signal[active]) | (decrement <= _ROUNDOFF_DECREMENT * value)
        well_posed = _scaled_condition(hessian[done], held[done]) <= max_condition
        status[active[done][well_posed]] = FitStatus.CONVERGED
        status[active[done][~well_posed]] = FitStatus.ILL_CONDITIONED
        if iteration == max_iterations:
            status[active[~done]] = FitStatus.ITERATION_CAP
            break
        stepping = ~done
        active, value, gradient, direction = active[stepping], value[stepping], gradient[stepping], direction[stepping]
        new_unknowns, new_energy, accepted = _line_search(
            unknowns[active], lower_bounds[active], value, gradient, direction,
            measured[active], _rows(lights, active), usable[active], model_options,
        )
        status[active[~accepted]] = FitStatus.STALLED
        active, new_unknowns, new_energy = active[accepted], new_unknowns[accepted], new_energy[accepted]
        unknowns[active] = new_unknowns
        current_energy[active] = new_energy
        iterations[active] += 1
        tilt_ok = 1.0 / np.sqrt(1.0 + new_unknowns[:, _P] ** 2 + new_unknowns[:, _Q] ** 2) >= np.cos(max_tilt_rad)
        diverged = ~(np.all(np.isfinite(new_unknowns), axis=1) & np.isfinite(new_energy) & tilt_ok)
        status[active[diverged]] = FitStatus.DIVERGED
        active = active[~diverged]
        if on_iteration is not None:
            on_iteration(iteration + 1, current_energy.copy())

    fitted = status == FitStatus.CONVERGED
    return HKFit(
        normals=np.where(fitted[:, None], normals_from_gradients(unknowns[:, _P], unknowns[:, _Q]), fallback_normals),
        rho=np.where(fitted, unknowns[:, _RHO], fallback_rho),
        strength=np.where(fitted, unknowns[:, _S], 0.0),
        energy=np.where(fitted, current_energy, fallback_energy),
        converged=(status == FitStatus.CONVERGED) | (status == FitStatus.ILL_CONDITIONED),
        fallback=~fitted,
        iterations=iterations,
        status=status,
        model=model,
        fresnel=fresnel,
        params=params,
    )


def _starting_point(start_normals, start_rho, usable, initial_strength, max_tilt_rad) -> tuple[np.ndarray, np.ndarray]:
    """Unknowns ``(N, 4)`` at the Lambertian start, and the status ``(N,)`` int8: still
    fitting, or why a pixel cannot be fitted (its unknowns are then 0)."""
    pixel_count = len(start_rho)
    status = np.full(pixel_count, _FITTING, dtype=np.int8)
    status[usable.sum(axis=1) < UNKNOWN_COUNT] = FitStatus.TOO_FEW_VALUES
    with np.errstate(invalid="ignore", divide="ignore"):
        unit_normals = start_normals / np.linalg.norm(start_normals, axis=1, keepdims=True)
        start_ok = np.all(np.isfinite(unit_normals), axis=1) & np.isfinite(start_rho) & (start_rho > 0)
        start_ok &= unit_normals[:, 2] >= np.cos(max_tilt_rad)
        status[(status == _FITTING) & ~start_ok] = FitStatus.INVALID_START
        unknowns = np.zeros((pixel_count, UNKNOWN_COUNT))
        unknowns[:, _P], unknowns[:, _Q] = gradients_from_normals(unit_normals)
    unknowns[:, _RHO] = start_rho
    strength = 0.01 * start_rho if initial_strength is None else initial_strength
    unknowns[:, _S] = np.broadcast_to(np.asarray(strength, dtype=np.float64), (pixel_count,))
    unknowns[status != _FITTING] = 0.0  # keep garbage starts out of the arithmetic
    return unknowns, status


def _check_shapes(intensities, lights, valid, start_normals, start_rho) -> None:
    if intensities.ndim != 2:
        raise ValueError(f"intensities must be (N, K), got shape {intensities.shape}")
    pixel_count, light_count = intensities.shape
    expected_lights = {(light_count, 3), (pixel_count, light_count, 3)}
    if lights.shape not in expected_lights:
        raise ValueError(
            f"lights must be (K, 3) or (N, K, 3) for N, K = {pixel_count}, {light_count}, got {lights.shape}"
        )
    if np.shape(valid) != intensities.shape:
        raise ValueError(f"valid must have the shape of intensities {intensities.shape}, got {np.shape(valid)}")
    if start_normals.shape != (pixel_count, 3) or start_rho.shape != (pixel_count,):
        raise ValueError(f"start normals must be ({pixel_count}, 3) and start rho ({pixel_count},), "
                         f"got {start_normals.shape} and {start_rho.shape}")


def _rows(lights: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """The lights of some pixels: all of them for distant lights, their rows for near ones."""
    return lights if lights.ndim == 2 else lights[pixels]


def _sanitised_start(normals: np.ndarray, rho: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The Lambertian start with non-finite entries replaced: normal (0, 0, 1), rho 0."""
    finite_normals = np.all(np.isfinite(normals), axis=1, keepdims=True)
    return (
        np.where(finite_normals, normals, np.array([0.0, 0.0, 1.0])),
        np.where(np.isfinite(rho), rho, 0.0),
    )


def _projected_newton_direction(
    unknowns: np.ndarray, lower_bounds: np.ndarray, gradient: np.ndarray, hessian: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Newton direction with rho and s held where their bound is, or is about to be, active.

    Projected Newton (Bertsekas): an unknown on its bound whose gradient pushes it
    outward is held there and the Newton system is solved in the others. An unknown
    that the Newton step would carry across its bound is sent to the bound, and the
    others solved with it held; otherwise the projection would cut the step short and
    bend it, and the fit would creep towards the bound instead of landing on it.

    Parameters
    ----------
    unknowns : ndarray, (M, 4)
    lower_bounds : ndarray, (M, 2)
        Lower bounds of rho and s.
    gradient : ndarray, (M, 4)
    hessian : ndarray, (M, 4, 4)

    Returns
    -------
    direction : ndarray, (M, 4)
    decrement : ndarray, (M,)
        ``-g . direction >= 0``.
    held : ndarray, (M, 2), bool
        rho and s held on their bounds for this direction.
    """
    room = unknowns[:, _BOUNDED] - lower_bounds
    pushed_out = gradient[:, _BOUNDED] > 0.0
    held = pushed_out & (room <= 0.0)
    direction = _newton_direction(*_reduced(gradient, hessian, held))
    crossing = pushed_out & ~held & (room + direction[:, _BOUNDED] < 0.0)
    again = np.flatnonzero(crossing.any(axis=1))
    if again.size:
        held[again] |= crossing[again]
        retried = _newton_direction(*_reduced(gradient[again], hessian[again], held[again]))
        retried[:, _BOUNDED] = np.where(crossing[again], -room[again], retried[:, _BOUNDED])
        direction[again] = retried
    return direction, -np.sum(gradient * direction, axis=1), held


def _reduced(gradient: np.ndarray, hessian: np.ndarray, held: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Copies of gradient and Hessian with the held rho, s (``held`` (M, 2)) decoupled."""
    gradient, hessian = gradient.copy(), hessian.copy()
    for column, unknown in enumerate(_BOUNDED):
        rows = held[:, column]
        gradient[rows, unknown] = 0.0
        hessian[rows, unknown, :] = 0.0
        hessian[rows, :, unknown] = 0.0
        hessian[rows, unknown, unknown] = 1.0  # decoupled, and harmless to the scaling
    return gradient, hessian


def _jacobi_scaled(hessian: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``D^-1/2 H D^-1/2`` with D the diagonal of H, and ``D^1/2`` as (M, 4).

    The scaling makes the eigenvalue floor and the condition number independent of the
    units of rho and s (s is hundreds of times larger than rho on skin).
    """
    diagonal = np.abs(np.diagonal(hessian, axis1=1, axis2=2))
    scale = np.sqrt(np.maximum(diagonal, 1e-30 * diagonal.max(axis=1, keepdims=True) + np.finfo(float).tiny))
    return hessian / (scale[:, :, None] * scale[:, None, :]), scale


def _newton_direction(gradient: np.ndarray, hessian: np.ndarray) -> np.ndarray:
    """Newton direction ``-(H_mod)^-1 g`` from a positive-definite modification of H.

    Parameters
    ----------
    gradient : ndarray, (M, 4)
    hessian : ndarray, (M, 4, 4)

    Returns
    -------
    ndarray, (M, 4)
        A descent direction wherever the gradient is not 0. Where the scaled Hessian
        is safely positive definite this is the exact Newton step (by Cholesky); where
        not, its eigenvalues are replaced by their magnitudes, floored.
    """
    scaled, scale = _jacobi_scaled(hessian)
    scaled_gradient = gradient / scale
    scaled_direction, definite = _cholesky_solve(scaled, -scaled_gradient)
    indefinite = np.flatnonzero(~definite)
    if indefinite.size:
        eigenvalues, eigenvectors = np.linalg.eigh(scaled[indefinite])
        magnitude = np.abs(eigenvalues)
        floor = _EIGENVALUE_FLOOR * np.maximum(magnitude.max(axis=1, keepdims=True), np.finfo(float).tiny)
        coefficients = np.einsum("mji,mj->mi", eigenvectors, scaled_gradient[indefinite]) / np.maximum(magnitude, floor)
        scaled_direction[indefinite] = -np.einsum("mij,mj->mi", eigenvectors, coefficients)
    return scaled_direction / scale


def _cholesky_solve(matrices: np.ndarray, right_sides: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Solve ``A x = b`` for a batch of small symmetric matrices by Cholesky.

    ``np.linalg.cholesky`` fails the whole batch if one matrix is not positive
    definite; this loops over the 4 columns instead, vectorised over the batch, and
    flags each matrix whose pivots drop below the eigenvalue floor.

    Parameters
    ----------
    matrices : ndarray, (M, 4, 4)
        Jacobi-scaled (unit diagonal), so the floor is relative.
    right_sides : ndarray, (M, 4)

    Returns
    -------
    solution : ndarray, (M, 4)
        Meaningful where ``definite``.
    definite : ndarray, (M,), bool
    """
    size = matrices.shape[1]
    factor = np.zeros_like(matrices)
    definite = np.ones(len(matrices), dtype=bool)
    for j in range(size):
        pivot = matrices[:, j, j] - np.sum(factor[:, j, :j] ** 2, axis=1)
        definite &= pivot > _EIGENVALUE_FLOOR
        factor[:, j, j] = np.sqrt(np.where(definite, pivot, 1.0))
        for i in range(j + 1, size):
            dot = np.sum(factor[:, i, :j] * factor[:, j, :j], axis=1)
            factor[:, i, j] = (matrices[:, i, j] - dot) / factor[:, j, j]
    forward = np.zeros_like(right_sides)
    for i in range(size):
        forward[:, i] = (right_sides[:, i] - np.sum(factor[:, i, :i] * forward[:, :i], axis=1)) / factor[:, i, i]
    solution = np.zeros_like(right_sides)
    for i in reversed(range(size)):
        solution[:, i] = (forward[:, i] - np.sum(factor[:, i + 1:, i] * solution[:, i + 1:], axis=1)) / factor[:, i, i]
    return solution, definite


def _scaled_condition(hessian: np.ndarray, held: np.ndarray) -> np.ndarray:
    """Condition number (M,) of the Jacobi-scaled Hessian of the unknowns not held;
    inf where it is not positive definite."""
    eigenvalues = np.linalg.eigvalsh(_jacobi_scaled(_reduced(np.zeros(hessian.shape[:2]), hessian, held)[1])[0])
    with np.errstate(divide="ignore", invalid="ignore"):  # no positive eigenvalue: inf below
        return np.where(eigenvalues[:, 0] > 0.0, eigenvalues[:, -1] / eigenvalues[:, 0], np.inf)


def _line_search(unknowns, lower_bounds, start_energy, gradient, direction, measured, lights, usable, model_options):
    """Backtracking (Armijo) along the step projected onto the bounds, batched over pixels.

    Returns
    -------
    unknowns : ndarray, (M, 4)
        Accepted points (the start where nothing was accepted).
    energy : ndarray, (M,)
    accepted : ndarray, (M,), bool
        A point with no more energy than the start and sufficient decrease was found.
    """
    slope_change = np.maximum(np.abs(direction[:, _P]), np.abs(direction[:, _Q]))
    step = np.minimum(1.0, _MAX_SLOPE_STEP / np.maximum(slope_change, np.finfo(float).tiny))

    result, result_energy = unknowns.copy(), start_energy.copy()
    accepted = np.zeros(len(unknowns), dtype=bool)
    pending = np.arange(len(unknowns))
    for _ in range(_MAX_BACKTRACKS):
        if pending.size == 0:
            break
        trial = unknowns[pending] + step[pending, None] * direction[pending]
        trial[:, _BOUNDED] = np.maximum(trial[:, _BOUNDED], lower_bounds[pending])
        trial_energy = energy(trial, measured[pending], _rows(lights, pending), usable[pending], **model_options)
        predicted = np.sum(gradient[pending] * (trial - unknowns[pending]), axis=1)
        # the projection can bend the step away from the descent direction, so also ask
        # for no increase at all: a step never raises the energy
        ok = np.isfinite(trial_energy) & (trial_energy <= start_energy[pending] + _ARMIJO_SLOPE * predicted)
        ok &= trial_energy <= start_energy[pending]
        result[pending[ok]], result_energy[pending[ok]] = trial[ok], trial_energy[ok]
        accepted[pending[ok]] = True
        pending = pending[~ok]
        step[pending] *= 0.5
    return result, result_energy, accepted
