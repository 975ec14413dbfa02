"""Synthetic pixels for the HK tests: LED rings, random normals, a Lambertian start."""

from __future__ import annotations

import numpy as np


def led_ring(count: int) -> np.ndarray:
    """Distant lights on a ring, alternating 35° and 55° from the view axis, (K, 3)."""
    azimuth = np.linspace(0.0, 2.0 * np.pi, count, endpoint=False)
    polar = np.radians(np.where(np.arange(count) % 2, 35.0, 55.0))
    return np.stack([np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth), np.cos(polar)], axis=-1)


def random_normals(rng: np.random.Generator, count: int, max_tilt_deg: float) -> np.ndarray:
    """Unit normals (N, 3) uniform in tilt up to ``max_tilt_deg`` and in azimuth."""
    tilt = np.radians(rng.uniform(0.0, max_tilt_deg, count))
    azimuth = rng.uniform(0.0, 2.0 * np.pi, count)
    return np.stack([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), np.cos(tilt)], axis=-1)


def lambertian_start(intensities: np.ndarray, lights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares Lambertian normals (N, 3) and albedo (N,) over all values."""
    scaled_normals = np.linalg.lstsq(lights, intensities.T, rcond=None)[0].T
    rho = np.linalg.norm(scaled_normals, axis=1)
    return scaled_normals / rho[:, None], rho


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # arctan2 of |a x b| and a . b stays accurate for tiny angles, unlike arccos
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.sum(a * b, axis=1)))
