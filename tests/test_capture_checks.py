"""The checks that reject a capture with a named reason, on small synthetic renders.

The render is deliberately simple and fast: an ellipsoidal fingertip, Lambertian, under
a ring of distant LEDs at 45° elevation, in front of a dark far background, with sensor
noise. Each test breaks one thing and expects its own reason.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from appliance.capture.finger_checks import check_finger, otsu_threshold
from appliance.capture.led_direction_check import check_lit_by_expected_led
from appliance.capture.scene_change_check import check_scene_unchanged
from appliance.config import CaptureChecksConfig
from appliance.errors import (
    CaptureRejected,
    FingerMoved,
    FingerNotDetected,
    FingerOffCentre,
    FingerSaturated,
    FingerTooDark,
    FingerTooSmall,
    FrameFromWrongLed,
    RoomLightChanged,
)

HEIGHT, WIDTH = 96, 128
BIT_DEPTH = 10
FULL_SCALE = 2**BIT_DEPTH - 1
LED_COUNT = 7
CHECKS = CaptureChecksConfig()


def ring_positions_mm(count: int = LED_COUNT) -> list[tuple[float, float, float]]:
    return [
        (25 * math.cos(2 * math.pi * k / count), 25 * math.sin(2 * math.pi * k / count), 25.0) for k in range(count)
    ]


def render(
    *,
    centre_rc: tuple[float, float] = (HEIGHT / 2, WIDTH / 2),
    semi_axes_px: tuple[float, float] = (40.0, 28.0),
    gain: float = 0.6,
    ambient_level: float = 0.05,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``ambient`` and ``(K, H, W)`` LED frames of an ellipsoid, plus its true mask."""
    rng = np.random.default_rng(seed)
    rows, cols = np.mgrid[0:HEIGHT, 0:WIDTH].astype(float)
    x = (cols - centre_rc[1]) / semi_axes_px[1]
    y = -(rows - centre_rc[0]) / semi_axes_px[0]
    inside = x**2 + y**2 < 1
    z = np.sqrt(np.clip(1 - x**2 - y**2, 1e-6, None))
    normals = np.stack([x / semi_axes_px[1], y / semi_axes_px[0], z / semi_axes_px[1]], axis=-1)
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    albedo = np.where(inside, 0.55, 0.15)
    reach = np.where(inside, 1.0, 0.15)  # the background is far away: little LED light reaches it

    def expose(radiance: np.ndarray) -> np.ndarray:
        noisy = radiance * FULL_SCALE + rng.normal(0, 1.5, radiance.shape)
        return np.clip(np.round(noisy), 0, FULL_SCALE).astype(np.uint16)

    ambient_radiance = ambient_level * albedo
    frames = []
    for position in ring_positions_mm():
        light = np.asarray(position) / np.linalg.norm(position)
        shading = np.where(inside, np.clip(normals @ light, 0, None), light[2])
        frames.append(expose(ambient_radiance + gain * reach * albedo * shading))
    return expose(ambient_radiance), np.stack(frames), inside


@pytest.fixture(scope="module")
def good():
    return render()


def test_a_good_capture_passes_every_check(good):
    ambient, frames, truth = good
    region = check_finger(ambient, frames, bit_depth=BIT_DEPTH, checks=CHECKS)
    assert (region.mask & truth).sum() / (region.mask | truth).sum() > 0.9
    results = check_lit_by_expected_led(
        ambient, frames, region.mask, leds=range(1, LED_COUNT + 1), led_positions_mm=ring_positions_mm(), checks=CHECKS
    )
    assert max(result.error_deg for result in results) < 15
    after, _, _ = render(seed=1)
    check_scene_unchanged(ambient, after, bit_depth=BIT_DEPTH, checks=CHECKS)


def test_every_rejection_is_a_capture_rejected_with_its_own_problem_type():
    reasons = [FingerNotDetected, FingerTooSmall, FingerOffCentre, FingerSaturated, FingerTooDark,
               FingerMoved, RoomLightChanged, FrameFromWrongLed]
    assert all(issubclass(reason, CaptureRejected) for reason in reasons)
    assert len({reason.problem_type for reason in reasons}) == len(reasons)


def test_no_finger():
    ambient, frames, _ = render(semi_axes_px=(0.1, 0.1))
    with pytest.raises(FingerNotDetected, match="no finger"):
        check_finger(ambient, frames, bit_depth=BIT_DEPTH, checks=CHECKS)


def test_finger_too_small():
    ambient, frames, _ = render(semi_axes_px=(12.0, 8.0))
    with pytest.raises(FingerTooSmall, match="covers"):
        check_finger(ambient, frames, bit_depth=BIT_DEPTH, checks=CHECKS)


def test_finger_off_centre():
    ambient, frames, _ = render(centre_rc=(HEIGHT / 2, WIDTH * 0.82), semi_axes_px=(40.0, 20.0))
    with pytest.raises(FingerOffCentre, match="centre it"):
        check_finger(ambient, frames, bit_depth=BIT_DEPTH, checks=CHECKS)


def test_finger_saturated():
    ambient, frames, _ = render(gain=2.5)
    with pytest.raises(FingerSaturated, match="saturated in LED frame"):
        check_finger(ambient, frames, bit_depth=BIT_DEPTH, checks=CHECKS)


def test_finger_too_dark():
    ambient, frames, _ = render(gain=0.08, ambient_level=0.0)
    with pytest.raises(FingerTooDark, match="lengthen the exposure"):
        check_finger(ambient, frames, bit_depth=BIT_DEPTH, checks=CHECKS)


@pytest.mark.parametrize("lag", [1, -1, 3], ids=["one-late", "one-early", "three-off"])
def test_frames_out_of_step_with_the_leds_are_caught(good, lag):
    ambient, frames, truth = good
    with pytest.raises(FrameFromWrongLed, match="out of step"):
        check_lit_by_expected_led(
            ambient, np.roll(frames, lag, axis=0), truth, leds=range(1, LED_COUNT + 1),
            led_positions_mm=ring_positions_mm(), checks=CHECKS,
        )


def test_a_subset_of_leds_is_judged_against_its_own_leds(good):
    ambient, frames, truth = good
    subset = [1, 3, 5]
    check_lit_by_expected_led(
        ambient, frames[[led - 1 for led in subset]], truth, leds=subset,
        led_positions_mm=ring_positions_mm(), checks=CHECKS,
    )


def test_tiny_shifts_are_not_judged(good):
    ambient, _, truth = good
    flat = np.stack([ambient + 100] * LED_COUNT)  # a flat, evenly lit target: nothing to tell LEDs apart
    results = check_lit_by_expected_led(
        ambient, flat, truth, leds=range(1, LED_COUNT + 1), led_positions_mm=ring_positions_mm(), checks=CHECKS
    )
    assert all(math.hypot(*result.shift_px) < CHECKS.led_min_shift_px for result in results)


def test_room_light_change_is_rejected(good):
    ambient = good[0]
    brighter, _, _ = render(ambient_level=0.08, seed=2)
    with pytest.raises(RoomLightChanged, match="shade the window"):
        check_scene_unchanged(ambient, brighter, bit_depth=BIT_DEPTH, checks=CHECKS)


def test_finger_motion_is_rejected(good):
    ambient = good[0]
    moved, _, _ = render(centre_rc=(HEIGHT / 2, WIDTH / 2 + 3), seed=3)
    with pytest.raises(FingerMoved, match="hold the finger still"):
        check_scene_unchanged(ambient, moved, bit_depth=BIT_DEPTH, checks=CHECKS)


def test_otsu_splits_two_levels():
    values = np.concatenate([np.full(100, 10.0), np.full(50, 200.0)])
    assert 10 < otsu_threshold(values) < 200
