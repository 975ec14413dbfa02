"""The skin's specular lobe: measured in one capture and taken out of its values.

The robust solve drops the values whose half vector lies within the specular cone of the
pixel's normal (``RejectionSettings.specular_cone_deg``, 20°). An oil film's lobe reaches
past any cone that leaves a pixel enough LEDs: just outside it the values are a few per
cent too bright, within the consistency rule's reach, and they tilt every normal towards
their LEDs (``bench.reconstruct``'s oily finger at 1.3 MP: 1.12° mean error against 0.80°
on matte skin; 0.80° with the lobe taken out).

The values inside the cone, which the solve did not use, measure that lobe against the
solve's own prediction: their excess over it, in bins of the half vector's angle to the
normal, is fitted by ``strength * cos(angle) ** exponent`` in the solve's units (values
over each light's irradiance factor, those of ``rho * n . l``), one lobe for the capture.
Taken out of every value, it leaves values that a Lambertian solve fits. Values outside the
cone are not fitted: the solve used them, so its prediction follows part of their excess.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from appliance.pipeline.lambertian import PixelSolution, half_vectors, predicted_values

# Bins of the half vector's angle to the normal, degrees: each needs this many values and a
# positive median excess, and the fit this many bins, for a lobe to be told from noise.
ANGLE_BIN_DEG = 1.0
MIN_VALUES_PER_BIN = 200
MIN_BINS = 8
# A lobe whose peak is under this share of the skin's median albedo changes no normal
# measurably (on matte skin the bins' medians are noise, a ten-thousandth of the albedo
# where they are positive at all): none is taken out.
MIN_PEAK_OVER_ALBEDO = 0.01
# Exponents a skin's lobe can have: a broader excess (half its peak 30° or more from the
# mirror direction) is a shading error the solve's model does not have, such as light
# between the ridges or a light's calibration, not a highlight, and taken out of every
# value it would bend them all; sharper than this the bins of a degree cannot tell.
EXPONENT_RANGE = (5.0, 2000.0)


@dataclasses.dataclass(frozen=True)
class SpecularLobe:
    """``strength * cos(angle) ** exponent``: a value's excess over its Lambertian
    prediction at an angle between the pixel's normal and the light's half vector, in the
    solve's units; ``peak_over_albedo`` is ``strength`` over the skin's median albedo."""

    strength: float
    exponent: float
    peak_over_albedo: float


def half_vector_cosines(normals: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Cosine ``(K, N)`` between each unit normal ``(N, 3)`` and each light's half vector
    (light and view, the camera looking along +z) for directions ``(K, 3)`` (shared) or
    ``(3, K, N)`` (per pixel), in the directions' dtype."""
    if directions.ndim == 2:
        return half_vectors(directions) @ normals.T.astype(directions.dtype)
    view = np.zeros(3, dtype=directions.dtype)
    view[2] = 1
    half = directions + view[:, None, None]
    half /= np.sqrt(np.einsum("jkn,jkn->kn", half, half))
    return np.einsum("jkn,nj->kn", half, normals.astype(directions.dtype))


def excess_in_cone(values: np.ndarray, saturated: np.ndarray, dark_floor: np.ndarray, directions: np.ndarray,
                   irradiance: np.ndarray, solution: PixelSolution, *, cone_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """The angles (degrees) and excesses over the prediction, in the solve's units, of the
    values ``(K, N)`` that lie inside the specular cone of their solved pixel's normal, are
    not clipped and are above the noise floor (``dark_floor``, broadcastable to (K, N));
    ``directions`` and ``irradiance`` as the solve had them.

    Clipped values are left out, and near the mirror direction they are the brightest, so
    a capture that clips many highlights gets a weaker, broader lobe (a third of the
    values inside the cone clipped: 0.22 for a strength of 0.3, an exponent of 34 for 40),
    which takes out less than the highlights hold, never more. Counting them above the
    rest (a censored median) overshot on the benches' oily finger, whose diffuse light
    clips too (a peak of 1.1 of the albedo for 0.7, and 1.27° for 0.99°); leaving out the
    bins that hold any left no lobe there at all."""
    cosine = half_vector_cosines(solution.normals, directions)
    excess = (values - predicted_values(solution, directions, irradiance)) / irradiance
    usable = (cosine > np.cos(np.radians(cone_deg))) & ~saturated & (values > dark_floor) & solution.solved
    return np.degrees(np.arccos(np.minimum(cosine[usable], 1.0))), excess[usable]


def fit_lobe(angles_deg: np.ndarray, excess: np.ndarray, *, cone_deg: float, albedo: float) -> SpecularLobe | None:
    """The lobe through the median excess of each ``ANGLE_BIN_DEG`` bin of angle up to
    ``cone_deg`` (least squares of ``log excess`` on ``log cos angle``), or None where too
    few bins show one or it is too weak against the skin's median ``albedo`` to matter."""
    bins = np.minimum((angles_deg / ANGLE_BIN_DEG).astype(np.int64), int(np.ceil(cone_deg / ANGLE_BIN_DEG)))
    logs_cos, logs_excess = [], []
    for index in np.unique(bins):
        inside = bins == index
        if np.count_nonzero(inside) < MIN_VALUES_PER_BIN:
            continue
        median = float(np.median(excess[inside]))
        if median > 0:
            logs_cos.append(np.log(np.cos(np.radians(float(np.mean(angles_deg[inside]))))))
            logs_excess.append(np.log(median))
    if len(logs_cos) < MIN_BINS:
        return None
    exponent, log_strength = np.polyfit(logs_cos, logs_excess, 1)
    strength = float(np.exp(log_strength))
    peak = strength / albedo if albedo > 0 else 0.0
    if not EXPONENT_RANGE[0] <= exponent <= EXPONENT_RANGE[1] or peak < MIN_PEAK_OVER_ALBEDO:
        return None
    return SpecularLobe(strength, float(exponent), peak)


# The lobe is read from a table of this many steps of the cosine, from where it falls under
# a thousandth of its peak to 1: numpy's float32 power costs 60 ms for a 1.3 MP capture's
# 5.4 million values, the table's look-up a tenth of that; a step of the cosine moves a
# value's lobe by under 0.1 % of it (exponent 40: 40 x 2e-5).
LOBE_TABLE_STEPS = 8192
LOBE_FLOOR = 1e-3


# Pixels whose lobe is made at once: the cosines, their places in the table and the lobe
# of 16k pixels stay in cache; the output is the only array the size of the values.
LOBE_PIXELS = 16384


def without_lobe(values: np.ndarray, normals: np.ndarray, directions: np.ndarray, irradiance: np.ndarray,
                 lobe: SpecularLobe) -> np.ndarray:
    """``values`` ``(K, N)`` less ``irradiance`` (broadcastable to (K, N)) times the lobe at
    each value's angle to the unit ``normals`` ``(N, 3)``, never below zero, in the
    values' dtype; directions ``(K, 3)`` or ``(3, K, N)``."""
    lowest = LOBE_FLOOR ** (1.0 / lobe.exponent)
    table = lobe.strength * np.linspace(lowest, 1.0, LOBE_TABLE_STEPS + 1) ** lobe.exponent
    table[0] = 0.0  # below the floor: no lobe
    table = table.astype(values.dtype)
    scale = values.dtype.type(LOBE_TABLE_STEPS / (1.0 - lowest))
    out = np.empty_like(values)
    irradiance = np.broadcast_to(irradiance, values.shape)
    for start in range(0, values.shape[1], LOBE_PIXELS):
        pixels = slice(start, start + LOBE_PIXELS)
        lights = directions if directions.ndim == 2 else directions[:, :, pixels]
        cosine = half_vector_cosines(normals[pixels], lights.astype(values.dtype, copy=False))
        # The cosine's place in the table, rounded; below the floor, 0.
        cosine -= values.dtype.type(lowest)
        cosine *= scale
        np.clip(cosine, 0, LOBE_TABLE_STEPS, out=cosine)
        lobe_values = table[np.rint(cosine, out=cosine).astype(np.intp)]
        lobe_values *= irradiance[:, pixels]
        np.subtract(values[:, pixels], lobe_values, out=out[:, pixels])
    return np.maximum(out, 0, out=out)
