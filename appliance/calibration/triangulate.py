"""LED positions from the highlight rays of a chrome sphere at two or more known heights.

Every placement gives, per LED, a ray from the highlight's 3D point along the reflected
view direction; the rays of one LED meet (up to noise) at the LED. Its position is the
least-squares closest point to those rays.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from appliance.calibration.sphere import HighlightObservation
from appliance.errors import BadInput

# Rays closer to parallel than this (sine of the angle between them) cannot fix a point.
MIN_RAY_SPREAD = 1e-3


def closest_point_to_rays(origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The point ``(3,)`` nearest to N lines in the least-squares sense, and its distances ``(N,)``.

    Minimises ``sum_i |(I - d_i d_i^T)(P - o_i)|^2``, whose normal equations are
    ``sum_i (I - d_i d_i^T) P = sum_i (I - d_i d_i^T) o_i``.

    Parameters
    ----------
    origins : (N, 3) float, mm
    directions : (N, 3) float, unit vectors

    Raises
    ------
    ValueError
        When the rays are (nearly) parallel.
    """
    projectors = np.eye(3)[None] - directions[:, :, None] * directions[:, None, :]
    normal_matrix = projectors.sum(axis=0)
    singular = np.linalg.svd(normal_matrix, compute_uv=False)
    if singular[-1] < MIN_RAY_SPREAD**2 * len(origins):
        raise ValueError("the rays are parallel; they do not fix a point")
    point = np.linalg.solve(normal_matrix, np.einsum("nij,nj->i", projectors, origins))
    distances = np.linalg.norm(np.einsum("nij,nj->ni", projectors, point - origins), axis=1)
    return point, distances


@dataclasses.dataclass(frozen=True)
class TriangulatedLed:
    """One LED's triangulated position.

    Attributes
    ----------
    position_mm : (3,) float64
        Camera frame, mm.
    rms_mm : float
        RMS distance of the LED's rays from the position: how well they meet.
    spread_deg : float
        Largest angle between two of its rays. Rays that meet well can still fix the
        position poorly along their common direction when this is small (placements too
        close together, or lined up toward the LED): the error along the rays is about
        the direction error over the spread's sine.
    """

    position_mm: np.ndarray
    rms_mm: float
    spread_deg: float


def led_positions(placements: list[list[HighlightObservation]]) -> dict[int, TriangulatedLed]:
    """Each LED's position from its highlight rays over several sphere placements.

    Parameters
    ----------
    placements : list (one per placement) of ``observe_highlights`` results
        Every observation needs its ``point_mm`` (pixel pitch and centre height known).

    Returns
    -------
    dict
        LED number -> TriangulatedLed.

    Raises
    ------
    BadInput
        With fewer than two placements, without 3D points, or when one LED's rays are
        parallel (the placements are too close together).
    """
    if len(placements) < 2:
        raise BadInput(f"LED positions need the sphere at 2 or more places, got {len(placements)}")
    rays: dict[int, list[HighlightObservation]] = {}
    for observations in placements:
        for observation in observations:
            if observation.point_mm is None:
                raise BadInput(
                    f"LED {observation.led}: the highlight has no 3D point (pitch or sphere height unknown)"
                )
            rays.setdefault(observation.led, []).append(observation)
    positions = {}
    for led, observed in sorted(rays.items()):
        if len(observed) < 2:
            raise BadInput(f"LED {led} was seen in only one sphere placement; it needs 2 or more")
        origins = np.array([o.point_mm for o in observed])
        directions = np.array([o.direction for o in observed])
        try:
            position, distances = closest_point_to_rays(origins, directions)
        except ValueError:
            raise BadInput(
                f"LED {led}: its highlight rays are parallel; move the sphere farther between placements"
            ) from None
        cosines = np.clip(directions @ directions.T, -1.0, 1.0)
        positions[led] = TriangulatedLed(
            position_mm=position,
            rms_mm=float(np.sqrt(np.mean(distances**2))),
            spread_deg=float(np.degrees(np.arccos(cosines.min()))),
        )
    return positions
