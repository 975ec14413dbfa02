"""Which LEDs of the ring a capture uses, checked before any LED is lit.

The ring's LED count comes from the rig configuration, not from the controller: a
controller may drive more channels than the ring has LEDs (``open`` refuses one with
fewer), and a channel without an LED would only give a dark, rejected frame.
"""

from __future__ import annotations

from collections.abc import Sequence

from appliance.config import LedRingConfig
from appliance.errors import BadInput

# Photometric stereo needs three lights to determine a normal.
MIN_LEDS = 3


def select_leds(requested: Sequence[int] | None, ring: LedRingConfig) -> list[int]:
    """The LED numbers (1-based) to capture with: ``requested``, or every LED of the ring.

    Raises ``BadInput`` for an LED the ring does not have, a repeated LED, or fewer than
    three LEDs.
    """
    if requested is None:
        return list(range(1, ring.count + 1))
    wrong = [n for n in requested if not 1 <= n <= ring.count]
    if wrong:
        raise BadInput(f"LED {wrong[0]} does not exist; the ring has LEDs 1 to {ring.count}")
    if len(set(requested)) != len(requested):
        raise BadInput("each LED may appear once in a capture")
    if len(requested) < MIN_LEDS:
        raise BadInput(f"a capture needs at least {MIN_LEDS} distinct LEDs")
    return list(requested)
