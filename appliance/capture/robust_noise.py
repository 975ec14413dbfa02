"""Noise estimates that a few bright or moving pixels do not inflate."""

from __future__ import annotations

import numpy as np

# Median absolute deviation to standard deviation for Gaussian noise.
MAD_TO_SIGMA = 1.4826


def robust_sigma(values: np.ndarray) -> float:
    """The standard deviation of ``values``' Gaussian noise, from their median absolute deviation."""
    return MAD_TO_SIGMA * float(np.median(np.abs(values - np.median(values))))
