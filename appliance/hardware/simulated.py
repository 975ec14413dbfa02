"""The simulated rig: an LED controller and a camera that share one rendered world.

The world renders the fingertip under whichever LEDs the controller has switched on, so
the capture path above cannot tell it from real hardware. Ground truth is available to
whoever writes the capture folder through ``Camera.ground_truth``.
"""

from __future__ import annotations

import collections
import concurrent.futures
import dataclasses
import threading
import time
from typing import Any

import numpy as np

from appliance.config import AppConfig, SceneConfig
from appliance.errors import BadInput, CameraTimeout
from appliance.hardware.interfaces import Camera, Frame, LedController, monotonic_s
from appliance.simulation.finger import FingerSurface, TruthPrint, finger_pattern, make_finger, truth_print
from appliance.simulation.motion import PoseOffset, apply_pose, image_shift_px, pose_at, posed_truth
from appliance.simulation.render import Led, ambient_radiance, camera_resolved, expose, light_transport


def rig_leds(config: AppConfig) -> list[Led]:
    """The simulated rig's LEDs as built, LED 1 first: the configured ring, each LED moved
    and dimmed by the simulator's as-built errors (none by default), drawn from their seed.

    These are what the simulated world renders and the simulated calibration measures; the
    pipeline starts from the design (``reconstruction.inputs.rig_lights``) until calibrated.
    """
    ring, scene = config.rig.leds, config.simulator
    near = config.rig.light_model == "near"
    errors = np.random.default_rng(scene.led_error_seed).standard_normal((ring.count, 4))
    offsets_mm = scene.led_position_error_mm * errors[:, :3]
    gains = np.clip(1.0 + scene.led_intensity_error * errors[:, 3], 0.1, None)
    return [
        Led(position_mm=tuple(np.add(p, offset).tolist()), intensity=ring.intensity * float(gain),
            anisotropy=ring.anisotropy, near=near)
        for p, offset, gain in zip(ring.positions_mm(), offsets_mm, gains)
    ]


class SimulatedWorld:
    """The finger, the LED ring and the LEDs' current levels; renders frames on demand.

    Thread-safe: the controller and the camera may be driven from different threads.
    """

    def __init__(
        self,
        *,
        shape: tuple[int, int],
        pixel_pitch_mm: float,
        bit_depth: int,
        leds: list[Led],
        scene: SceneConfig,
    ) -> None:
        self.shape = shape
        self.pixel_pitch_mm = pixel_pitch_mm
        self.bit_depth = bit_depth
        self.leds = leds
        self.scene = scene
        self.levels = np.zeros(len(leds))
        self.driven = False  # set by the simulated controller that switches these LEDs
        self._lock = threading.Lock()
        self._rng = np.random.default_rng(scene.seed + 1)
        self._tremor_rng = np.random.default_rng([scene.seed, 7])  # apart: noise stays as it was
        self._surface: FingerSurface | None = None
        # Growing the finger's ridge pattern takes about a second: start at once, in the
        # background, so that the first frame of the first capture does not wait for it all.
        self._pattern = concurrent.futures.Future()
        threading.Thread(target=self._grow_pattern, name="ridge-pattern").start()
        self._transport: dict[int, np.ndarray] = {}
        self._ambient: np.ndarray | None = None
        self._composed: tuple[bytes, np.ndarray] | None = None  # LED levels and their light
        self._motion_origin_s: float | None = None  # the script's clock starts at the first frame
        # The sideways offsets (mm) of the run of lit frames rendered last, at most one a
        # LED: a capture's LED frames, after its ambient frame (``ground_truth``); a preview
        # renders lit frames without end.
        self._lit_offsets_mm: collections.deque[tuple[float, float]] = collections.deque(maxlen=len(leds))
        self._last_lit = False

    @classmethod
    def from_config(cls, config: AppConfig) -> "SimulatedWorld":
        camera = config.camera
        return cls(
            shape=(camera.height, camera.width),
            pixel_pitch_mm=config.rig.pixel_pitch_mm,
            bit_depth=camera.bit_depth,
            leds=rig_leds(config),
            scene=config.simulator,
        )

    def _grow_pattern(self) -> None:
        try:
            self._pattern.set_result(finger_pattern(self.scene))
        except BaseException as exc:  # handed to whoever asks for the surface
            self._pattern.set_exception(exc)

    @property
    def surface(self) -> FingerSurface:
        if self._surface is None:
            self._surface = make_finger(self.shape, self.pixel_pitch_mm, self.scene, pattern=self._pattern.result())
        return self._surface

    def set_led(self, led: int, level: float) -> None:
        if not 1 <= led <= len(self.leds):
            raise BadInput(f"LED {led} does not exist; the ring has LEDs 1 to {len(self.leds)}")
        with self._lock:
            self.levels[led - 1] = level

    def all_off(self) -> None:
        with self._lock:
            self.levels[:] = 0.0

    def apply_change(self, led: int | None, level: float) -> None:
        """Mirror a real controller's acknowledged change (``None``: all off)."""
        if led is None:
            self.all_off()
        else:
            self.set_led(led, level)

    def prepare(self, stop: threading.Event | None = None) -> None:
        """Render every LED's light transport now, one at a time under the lock, until
        ``stop`` is set: at 1.3 MP the first capture otherwise spent 6 s on them (19 s on a
        loaded machine)."""
        for index in range(len(self.leds)):
            if stop is not None and stop.is_set():
                return
            with self._lock:
                self._led_transport(index)

    def _led_transport(self, index: int) -> np.ndarray:
        # The scene is static, so each LED's noiseless light transport is rendered once.
        if index not in self._transport:
            self._transport[index] = light_transport(self.surface, self.leds[index], self.scene)
        return self._transport[index]

    def render(self, exposure_scale: float = 1.0) -> np.ndarray:
        """Raw frame ``(H, W)`` under the current LED levels, with fresh sensor noise.

        ``exposure_scale`` is the exposure relative to the one ``exposure_gain`` was set for:
        all light, ambient included, scales with it.
        """
        with self._lock:
            pose, lit = self._pose_now(), bool(self.levels.any())
            if lit:
                if not self._last_lit:
                    self._lit_offsets_mm.clear()
                self._lit_offsets_mm.append((pose.x_mm, pose.y_mm))
            self._last_lit = lit
            motion = self.scene.motion
            light = apply_pose(self._noiseless_light(), pose, pixel_pitch_mm=self.pixel_pitch_mm,
                               magnification_per_mm=motion.magnification_per_mm if motion else 0.0,
                               defocus_px_per_mm=motion.defocus_px_per_mm if motion else 0.0)
            return expose(light * exposure_scale, bit_depth=self.bit_depth, scene=self.scene, rng=self._rng)

    def _noiseless_light(self) -> np.ndarray:
        """Ambient plus every lit LED at its level, ``(H, W)`` float32 (not to be written to).

        The last sum is kept: the preview renders frame after frame under the same levels,
        and summing the LEDs was half of each frame's cost."""
        key = self.levels.tobytes()
        if self._composed is None or self._composed[0] != key:
            if self._ambient is None:
                self._ambient = ambient_radiance(self.surface, self.scene)
            light = self._ambient.copy()
            for index in np.flatnonzero(self.levels):
                light += self.scene.exposure_gain * self.levels[index] * self._led_transport(int(index))
            self._composed = (key, light)
        return self._composed[1]

    def _pose_now(self) -> PoseOffset:
        """Where the finger is for this frame: where the script has it now (at rest without
        one), moved by the tremor's own offset for the frame."""
        motion, tremor = self.scene.motion, self.scene.tremor_mm
        pose = PoseOffset()
        if motion is not None:
            now = time.monotonic()
            if self._motion_origin_s is None:
                self._motion_origin_s = now
            pose = pose_at(motion, now - self._motion_origin_s)
        if tremor > 0:
            shake_x, shake_y = self._tremor_rng.normal(0.0, tremor, 2)
            pose = dataclasses.replace(pose, x_mm=pose.x_mm + shake_x, y_mm=pose.y_mm + shake_y)
        return pose

    def render_sequence(self) -> tuple[np.ndarray, np.ndarray]:
        """Ambient frame ``(H, W)`` and one frame per LED ``(K, H, W)`` at full level,
        as a capture takes them; the LEDs are left off."""
        self.all_off()
        ambient = self.render()
        frames = []
        for led in range(1, len(self.leds) + 1):
            self.all_off()
            self.set_led(led, 1.0)
            frames.append(self.render())
        self.all_off()
        return ambient, np.stack(frames)

    def truth_print(self) -> TruthPrint:
        """The finger's rolled print at 500 ppi: what a contact scanner would give."""
        return truth_print(self.scene, self.surface.pattern)

    def capture_shifts_px(self) -> np.ndarray:
        """``(n, 2)``: how far the finger lay from rest in the image (column, row pixels) in
        each frame of the last run of lit frames, at most the last one a LED (a capture's
        LED frames); none before any."""
        with self._lock:
            offsets_mm = np.array(self._lit_offsets_mm, dtype=float).reshape(-1, 2)
        return image_shift_px(offsets_mm, self.pixel_pitch_mm)

    def ground_truth(self) -> dict[str, np.ndarray]:
        """The finger as the camera can resolve it: depth (mm) and albedo at its pixels,
        normals at the camera's resolution (``camera_resolved``), NaN off ``mask``.

        Where the finger was when the last capture's LED frames were taken: at the mean
        of their sideways offsets (the tremor's, and the script's if it had not settled),
        which is the pose a reconstruction of them shows; at rest before any."""
        surface = self.surface
        shifts = self.capture_shifts_px()
        shift_px = tuple(float(value) for value in shifts.mean(axis=0)) if len(shifts) else (0.0, 0.0)
        normals = camera_resolved(surface.normals, surface.albedo, surface.mask, self.scene.camera_blur_px)
        return posed_truth(normals, surface.height_mm, surface.albedo, surface.mask, shift_px=shift_px)


class SimulatedLedController(LedController):
    name = "simulated"

    def __init__(self, world: SimulatedWorld, *, latency_ms: float = 0.0) -> None:
        self.world = world
        world.driven = True
        self.latency_s = latency_ms / 1000.0
        self.is_open = False

    @property
    def led_count(self) -> int:
        return len(self.world.leds)

    def open(self) -> None:
        self.world.all_off()
        self.is_open = True

    def close(self) -> None:
        self.world.all_off()
        self.is_open = False

    def _acknowledge(self) -> float:
        if self.latency_s:
            time.sleep(self.latency_s)
        return monotonic_s()

    def set_led(self, led: int, level: float) -> float:
        self.world.set_led(led, level)
        return self._acknowledge()

    def all_off(self) -> float:
        self.world.all_off()
        return self._acknowledge()

    def info(self) -> dict[str, Any]:
        return {"backend": self.name, "led_count": self.led_count, "firmware": "simulated"}

    def status(self) -> dict[str, Any]:
        return {"link": "up" if self.is_open else "closed", "lit": self.world.levels.tolist()}


class SimulatedCamera(Camera):
    """Renders the world; with a frame rate, a free-running global-shutter sensor.

    Frame k is read out at ``origin + k * period`` and was exposed during the
    ``exposure_us`` before that, so an LED switched while one frame is read out can still
    light the next one when acknowledgement plus settle time fit in ``period - exposure``.
    """

    name = "simulated"

    def __init__(
        self,
        world: SimulatedWorld,
        *,
        frame_rate_hz: float = 0.0,
        exposure_us: float = 4000.0,
        exposure_control: bool = True,
    ) -> None:
        self.world = world
        self.frame_period_s = 1.0 / frame_rate_hz if frame_rate_hz > 0 else 0.0
        # The scene's exposure_gain is the brightness at the configured exposure.
        self.nominal_exposure_s = exposure_us / 1e6
        self.exposure_s = self._fit_in_frame(self.nominal_exposure_s)
        self.exposure_control = exposure_control
        self._clock_origin_s = monotonic_s()
        self._sequence = 0
        self.is_open = False
        self._preparing: threading.Thread | None = None
        self._stop_preparing = threading.Event()

    @property
    def bit_depth(self) -> int:
        return self.world.bit_depth

    @property
    def shape(self) -> tuple[int, int]:
        return self.world.shape

    def open(self) -> None:
        self.is_open = True
        if self._preparing is None:  # the rig is up: its light is worked out while nobody waits yet
            self._stop_preparing.clear()
            self._preparing = threading.Thread(target=self.world.prepare, args=(self._stop_preparing,),
                                               name="simulated-light", daemon=True)
            self._preparing.start()

    def close(self) -> None:
        self.is_open = False
        if self._preparing is not None:
            # Stopped after the LED it renders: a render still running as the process exits
            # aborts it inside OpenCV ("terminate called", exit -6 for a SIGTERM'd daemon).
            self._stop_preparing.set()
            self._preparing.join()
            self._preparing = None

    def _fit_in_frame(self, exposure_s: float) -> float:
        return min(exposure_s, self.frame_period_s) if self.frame_period_s else exposure_s

    @property
    def supports_exposure(self) -> bool:
        return self.exposure_control

    @property
    def exposure_us(self) -> float:
        return self.exposure_s * 1e6

    def set_exposure_us(self, exposure_us: float) -> float:
        if not self.exposure_control:
            return super().set_exposure_us(exposure_us)
        if not exposure_us > 0:
            raise BadInput(f"exposure must be positive, got {exposure_us} us")
        self.exposure_s = self._fit_in_frame(exposure_us / 1e6)
        return self.exposure_s * 1e6

    def _next_exposure_start(self, not_before_s: float) -> float:
        earliest = max(not_before_s, monotonic_s())
        if not self.frame_period_s:
            return earliest
        # The first readout instant whose exposure window starts at or after ``earliest``.
        readouts = np.ceil((earliest + self.exposure_s - self._clock_origin_s) / self.frame_period_s)
        return self._clock_origin_s + readouts * self.frame_period_s - self.exposure_s

    def grab(self, *, not_before_s: float, timeout_s: float) -> Frame:
        deadline = monotonic_s() + timeout_s
        start = self._next_exposure_start(not_before_s)
        delivered = start + self.exposure_s
        if delivered > deadline:
            raise CameraTimeout(f"no frame within {timeout_s:.3f} s")
        wait = start - monotonic_s()
        if wait > 0:
            time.sleep(wait)
        pixels = self.world.render(self.exposure_s / self.nominal_exposure_s)
        wait = delivered - monotonic_s()
        if wait > 0:
            time.sleep(wait)
        self._sequence += 1
        return Frame(pixels=pixels, bit_depth=self.bit_depth, exposure_start_s=start, sequence=self._sequence)

    def ground_truth(self) -> dict[str, np.ndarray] | None:
        return self.world.ground_truth()
