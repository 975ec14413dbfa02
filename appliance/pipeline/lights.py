"""Light sources as the pipeline sees them: distant directions or near positions.

A ``LightSet`` holds K lights. Distant lights have one unit direction each; near lights
have a position (mm, camera frame), from which every surface point gets its own direction,
inverse-square falloff and emission lobe. Both kinds may be mixed in one set.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from appliance.errors import BadInput


@dataclasses.dataclass(frozen=True)
class LightSet:
    """K lights.

    Attributes
    ----------
    vectors : (K, 3) float64
        Unit direction toward a distant light, or the position (mm) of a near one.
    near : (K,) bool
        True where ``vectors`` is a position.
    intensities : (K,) float64
        Relative radiant intensity (image values are divided by it).
    anisotropy : (K,) float64
        Emission exponent mu of ``cos^mu`` about the near LED's axis (toward the origin).
    """

    vectors: np.ndarray
    near: np.ndarray
    intensities: np.ndarray
    anisotropy: np.ndarray

    @classmethod
    def distant(cls, directions: np.ndarray, intensities: np.ndarray | None = None) -> "LightSet":
        directions = np.asarray(directions, dtype=float)
        norms = np.linalg.norm(directions, axis=1)
        if np.any(norms < 1e-9):
            raise BadInput(f"light direction {int(np.argmin(norms)) + 1} has zero length")
        count = len(directions)
        return cls(
            vectors=directions / norms[:, None],
            near=np.zeros(count, dtype=bool),
            intensities=np.ones(count) if intensities is None else np.asarray(intensities, dtype=float),
            anisotropy=np.zeros(count),
        )

    def __len__(self) -> int:
        return len(self.vectors)

    @property
    def any_near(self) -> bool:
        return bool(self.near.any())

    def subset(self, indices: np.ndarray | list[int]) -> "LightSet":
        indices = np.asarray(indices)
        return LightSet(self.vectors[indices], self.near[indices], self.intensities[indices], self.anisotropy[indices])

    def nominal_directions(self) -> np.ndarray:
        """Unit directions ``(K, 3)`` as seen from the origin."""
        return self.vectors / np.linalg.norm(self.vectors, axis=1, keepdims=True)

    def at_points(self, points_mm: np.ndarray, *, dtype: type = np.float64) -> tuple[np.ndarray, np.ndarray]:
        """Per-point light vectors and irradiance factors.

        Parameters
        ----------
        points_mm : (N, 3) float
            Surface points in the camera frame, mm.
        dtype : numpy float type
            Of the results (the pipeline uses float32: half the memory traffic).

        Returns
        -------
        directions : (3, K, N) ``dtype``
            Unit vectors from each point toward each light, component-major (x, y, z
            planes of K x N) so that the per-pixel solvers stream over contiguous rows.
        irradiance : (K, N) ``dtype``
            Intensity times, for near lights, the falloff ``(|P| / |P - X|)^2`` (normalised
            so a point at the origin gets 1) and the emission lobe ``(a . -l)^mu``.
        """
        count, pixels = len(self), len(points_mm)
        directions = np.empty((3, count, pixels), dtype=dtype)
        irradiance = np.empty((count, pixels), dtype=dtype)
        x, y, z = (np.ascontiguousarray(points_mm[:, i], dtype=dtype) for i in range(3))
        for k in range(count):  # K is small (LEDs); the work inside is vectorised over points
            if not self.near[k]:
                directions[:, k] = self.vectors[k][:, None]
                irradiance[k] = self.intensities[k]
                continue
            position = self.vectors[k]
            dx, dy, dz = position[0] - x, position[1] - y, position[2] - z
            distance_sq = dx * dx + dy * dy + dz * dz
            inverse = 1.0 / np.sqrt(distance_sq)
            directions[0, k], directions[1, k], directions[2, k] = dx * inverse, dy * inverse, dz * inverse
            reach = np.linalg.norm(position)
            falloff = reach**2 / distance_sq
            if self.anisotropy[k]:
                axis = position / reach
                cosine = directions[0, k] * axis[0] + directions[1, k] * axis[1] + directions[2, k] * axis[2]
                falloff *= np.clip(cosine, 0.0, None) ** self.anisotropy[k]
            irradiance[k] = self.intensities[k] * falloff
        return directions, irradiance


def check_not_degenerate(lights: LightSet) -> None:
    """Raise ``BadInput`` when the lights cannot determine a normal.

    Fewer than three lights, or directions that span less than 3D (all in one plane with
    the view axis, or all parallel) leave the normal undetermined.
    """
    if len(lights) < 3:
        raise BadInput(f"photometric stereo needs at least 3 lights, got {len(lights)}")
    singular = np.linalg.svd(lights.nominal_directions(), compute_uv=False)
    if singular[-1] < 1e-3 * singular[0]:
        raise BadInput(
            "the light directions are degenerate (coplanar); they cannot determine a normal: "
            f"singular values {np.round(singular, 4).tolist()}"
        )
