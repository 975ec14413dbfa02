"""Flat-field correction: ambient removed, each LED's frame divided by its gain map."""

from __future__ import annotations

import numpy as np

from appliance.errors import BadInput


def flat_field(frames: np.ndarray, gains: np.ndarray | None, *, ambient: np.ndarray | None = None,
               out: np.ndarray | None = None) -> np.ndarray:
    """Frames with ambient removed and each divided by its LED's gain map.

    Parameters
    ----------
    frames : (K, H, W) raw values
    gains : (K, H, W) positive float, or None for ambient removal alone
    ambient : (H, W), optional
        Subtracted before dividing: room light did not come from the LED, so its share of
        the gain (the LED's lobe) does not apply to it.
    out : (K, H, W) float32, optional
        Where to write the result (returned).

    Returns
    -------
    (K, H, W) float32 in the frames' units. Saturation must be judged on the raw frames,
    before this, since dividing moves values off the sensor's full scale.
    """
    if gains is not None and gains.shape != frames.shape:
        raise BadInput(f"gain maps are {gains.shape}, frames {frames.shape}")
    # One float32 stack, written in place: no float copy of the raw frames besides it.
    signal = np.subtract(frames, 0.0 if ambient is None else ambient, dtype=np.float32, out=out)
    if gains is not None:
        signal /= gains
    return signal
