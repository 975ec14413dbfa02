"""Configuration: typed, validated at start-up, found where the design says.

Search order: ``--config PATH``, else ``$APPLIANCE_CONFIG``, else ``./config.yaml``, else
``/etc/appliance/config.yaml``, else the default that ships inside the package. Any key
can be overridden from the environment as ``APPLIANCE_<SECTION>__<KEY>`` (for example
``APPLIANCE_API__PORT=9000``); the environment wins over the file.
"""

from __future__ import annotations

import json
import math
import os
import reprlib
import types
import typing
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import yaml
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, field_validator, model_validator

from firmware_protocol.constants import HEARTBEAT_PERIOD_MS, HOST_ACK_TIMEOUT_MS, HOST_RETRIES, WATCHDOG_TIMEOUT_MS

from appliance.errors import ConfigError
from appliance.validation import NO_CONTROL_CHARACTERS, PITCH_RANGE_MM, error_location, read_limited

SYSTEM_CONFIG = Path("/etc/appliance/config.yaml")


def _annotation_parts(annotation: Any) -> list[Any]:
    """The types an annotation admits, through ``Annotated``, ``Union`` and ``Optional``."""
    arguments = typing.get_args(annotation)
    if not arguments:
        return [annotation]
    if typing.get_origin(annotation) is Literal:
        return [type(argument) for argument in arguments]
    return [part for argument in arguments for part in _annotation_parts(argument)]


def _non_empty_path(value: Any) -> Any:
    # Path("") is the working directory: an empty value would put the store, or look for
    # the keys, wherever the daemon happened to be started.
    if isinstance(value, str) and not value.strip():
        raise ValueError("must not be empty: give a path")
    return value


# A file or folder the configuration names.
ConfigPath = Annotated[Path, BeforeValidator(_non_empty_path)]


class Section(BaseModel):
    """A configuration section: unknown keys are typos, so they are rejected, and so are
    values YAML reads loosely (``inf`` and ``nan`` for numbers, ``true`` for a port)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    @model_validator(mode="before")
    @classmethod
    def _no_boolean_for_other_types(cls, data: Any) -> Any:
        if isinstance(data, dict):
            for key, value in data.items():
                items = value if isinstance(value, list) else [value]  # a list's items too: [true, 1.5]
                if any(isinstance(item, bool) for item in items) and key in cls.model_fields:
                    admitted = _annotation_parts(cls.model_fields[key].annotation)
                    if bool not in admitted and Any not in admitted:
                        raise ValueError(f"{key} must not {'hold' if items is value else 'be'} true or false")
        return data


class ApiConfig(Section):
    host: str = Field("127.0.0.1", min_length=1, pattern=r"^\S+$", description="Address to bind; loopback by default. Any other needs API keys.")
    port: int = Field(8321, ge=1, le=65535, description="TCP port.")
    unix_socket: ConfigPath | None = Field(None, description="Serve on this unix socket instead of host and port.")
    queue_size: int = Field(4, ge=1, le=64, description="Captures that may wait behind the running one.")
    keys_file: ConfigPath = Field(
        Path("api-keys.json"), description="Hashed API keys (see `appliance keys`); absent or empty means no auth."
    )
    max_body_bytes: int = Field(
        64 * 1024 * 1024, ge=1024, description="Largest upload accepted (a calibration with gain maps, a reference print); other bodies 64 KiB."
    )
    session_hours: float = Field(
        12.0, gt=0, le=24 * 30, description="A browser login lasts this long (and ends with the daemon)."
    )
    max_event_clients: int = Field(
        256, ge=1, le=10_000, description="Clients of GET /v1/events at once; more are refused with 429."
    )
    download_slots: int = Field(
        4, ge=1, le=32, description="File downloads (a capture's zip, frames, artifacts, prints, WS-BD payloads) "
        "built and sent at once; each is held in memory whole. Others wait."
    )
    download_wait_s: float = Field(
        30.0, gt=0, le=600, description="A download waits this long for a slot, then gets 503 with Retry-After."
    )
    download_send_timeout_s: float = Field(
        30.0, gt=0, le=600, description="A download's whole answer must reach its client within this (plus 1 s per "
        "100 kB), or the connection is cut, freeing its slot."
    )


class StoreConfig(Section):
    path: ConfigPath = Field(Path("captures"), description="State directory holding every capture and the calibration.")
    keep_captures: int = Field(200, ge=1, description="Oldest captures beyond this count are deleted.")
    max_bytes: int = Field(
        2 * 1024**3, ge=1024**2, description="Oldest captures are deleted while the store is bigger than this."
    )
    max_age_hours: float = Field(
        24.0, gt=0, description="Captures older than this are deleted: biometric data is kept no longer than needed."
    )
    min_free_bytes: int = Field(
        64 * 1024**2, ge=0, description="A capture fails with storage_full rather than fill the disk below this."
    )
    encryption_key_file: ConfigPath | None = Field(
        None, description="32-byte AES-256-GCM key (raw or hex); when set, every stored file is encrypted."
    )


class DaemonConfig(Section):
    stop_timeout_s: float = Field(
        10.0, gt=0, le=300, description="On SIGTERM, longest wait for the running capture; keep below TimeoutStopSec."
    )
    hardware_stall_s: float = Field(
        60.0, gt=1, description="The hardware thread counts as stuck (no watchdog ping) after this long in one step."
    )
    retention_interval_s: float = Field(60.0, gt=0, description="How often retention runs while idle.")


class LedRingConfig(Section):
    """LED positions from the mechanical design: a ring about the optical axis."""

    count: int = Field(7, ge=3, le=32, description="Number of LEDs on the ring.")
    distance_mm: float = Field(35.0, gt=0, description="Distance of each LED from the origin, mm.")
    elevation_deg: float = Field(45.0, gt=5, lt=90, description="Elevation above the reference plane, degrees.")
    azimuth_offset_deg: float = Field(0.0, description="Azimuth of LED 1, degrees, counter-clockwise from +x.")
    intensity: float = Field(1.0, gt=0, description="Relative radiant intensity of every LED.")
    anisotropy: float = Field(0.0, ge=0, description="Emission exponent mu of cos^mu about the LED's axis.")

    def positions_mm(self) -> list[tuple[float, float, float]]:
        """LED positions ``(x, y, z)`` in mm in the camera frame, LED 1 first."""
        elevation = math.radians(self.elevation_deg)
        positions = []
        for k in range(self.count):
            azimuth = math.radians(self.azimuth_offset_deg) + 2 * math.pi * k / self.count
            radial = self.distance_mm * math.cos(elevation)
            positions.append(
                (radial * math.cos(azimuth), radial * math.sin(azimuth), self.distance_mm * math.sin(elevation))
            )
        return positions


class RigConfig(Section):
    pixel_pitch_mm: float = Field(0.04, ge=PITCH_RANGE_MM[0], le=PITCH_RANGE_MM[1],
                                  description="Pixel size on the reference plane z = 0, mm.")
    light_model: Literal["near", "distant"] = Field(
        "near", description="How captures describe the LEDs: positions (near) or directions (distant)."
    )
    leds: LedRingConfig = LedRingConfig()


class FingerKeyframe(Section):
    """Where the simulated finger is ``at_s`` seconds after the first rendered frame (offsets
    from its rest pose, mm: x right, y up, z toward the camera)."""

    at_s: float = Field(ge=0)
    x_mm: float = 0.0
    y_mm: float = 0.0
    z_mm: float = 0.0


class FingerMotionConfig(Section):
    """A time-scripted finger: linear between keyframes, the last pose held after the last one."""

    keyframes: list[FingerKeyframe] = Field(min_length=1, description="Poses in order of time.")
    magnification_per_mm: float = Field(
        0.03, ge=0, lt=0.2, description="Relative growth of the image per mm toward the camera.")
    defocus_px_per_mm: float = Field(
        1.2, ge=0, description="Blur (Gaussian sigma, pixels) per mm away from the focal plane.")

    @field_validator("keyframes")
    @classmethod
    def _in_time_order(cls, keyframes: list[FingerKeyframe]) -> list[FingerKeyframe]:
        times = [k.at_s for k in keyframes]
        if times != sorted(times):
            raise ValueError(f"keyframes must be in time order, got at_s {times}")
        return keyframes


class SceneConfig(Section):
    """The simulated finger and sensor. Defaults are meant to be as hard as real skin."""

    seed: int = Field(1, description="Seed for the scene's random texture and for sensor noise.")
    finger_id: int = Field(1, ge=0, description="The finger's identity: seeds its ridge pattern (class, singular "
                           "points, minutiae). The same id gives the same finger in every pose and camera.")
    pattern_class: Literal["auto", "arch", "tented_arch", "left_loop", "right_loop", "whorl"] = Field(
        "auto", description="Ridge pattern class; auto draws it from finger_id at about the population's frequencies.")
    finger_width_mm: float = Field(15.0, gt=1, description="Width of the finger across the image.")
    finger_height_mm: float = Field(6.0, gt=0, description="Height of the finger's cross-section above its rim.")
    distal_phalanx_length_mm: float = Field(
        16.0, gt=2, le=26, description="Length of the rolled truth print from the tip's edge, along the pad.")
    apex_height_mm: float = Field(2.0, description="Pose: height of the finger's highest point above z = 0 (at rest).")
    tip_offset_mm: float = Field(4.0, description="Pose: distance of the fingertip from the top image edge.")
    centre_x_mm: float = Field(0.0, description="Pose: position of the finger's axis across the frame, mm from centre.")
    roll_deg: float = Field(0.0, ge=-45, le=45, description="Pose: roll about the finger's axis; + turns the pad to +x.")
    pitch_deg: float = Field(0.0, ge=-20, le=20, description="Pose: pitch; + lifts the tip towards the camera.")
    ridge_period_range_mm: tuple[float, float] = Field(
        (0.40, 0.55), description="Ridge spacing along the skin varies smoothly between these over the finger.")
    ridge_amplitude_mm: float = Field(0.02, ge=0, description="Half the ridge peak-to-valley height.")
    albedo: float = Field(0.55, gt=0, le=1, description="Mean diffuse albedo of the skin.")
    albedo_variation: float = Field(0.2, ge=0, lt=1, description="Relative amplitude of albedo mottling.")
    background_albedo: float = Field(0.15, ge=0, le=1, description="Albedo of the plane behind the finger.")
    background_depth_mm: float = Field(-25.0, description="Height of the background plane.")
    reflectance: Literal["lambertian", "lambertian+specular", "hk", "hk+specular"] = Field(
        "lambertian+specular",
        description="Skin model: Lambertian, or Hanrahan-Krueger (Lambertian plus epidermal single "
        "scattering, the report's Model 1), each optionally with the oily specular lobe.",
    )
    hk_parameter_set: Literal["A", "B"] = Field("A", description="HK skin parameter set (DESIGN.md section 3).")
    hk_sigma_q: float = Field(
        50.0, ge=0, description="HK single-scattering strength sigma_q, albedo units per mm (reflectance hk)."
    )
    specular_strength: float = Field(0.35, ge=0, description="Peak specular over diffuse for white skin.")
    specular_variation: float = Field(
        0.3, ge=0, le=1, description="Relative amplitude of the oil film's patches (about 2 mm across): the specular "
        "lobe's strength varies by this over the skin.")
    specular_shininess: float = Field(40.0, gt=1, description="Blinn-Phong exponent of the skin's oily lobe.")
    cast_shadows: bool = True
    subsurface_blur_mm: float = Field(
        0.02, ge=0, description="Spread of diffuse light by subsurface scattering, along the skin (Gaussian sigma).")
    camera_blur_px: float = Field(
        0.5, ge=0, le=5, description="The camera's own blur, lens and pixel area together (Gaussian sigma, pixels).")
    exposure_gain: float = Field(0.8, gt=0, description="Full-scale fraction for a white surface facing an LED.")
    ambient_level: float = Field(0.03, ge=0, lt=1, description="Room light, as a fraction of full scale.")
    full_well_electrons: float = Field(12000.0, gt=0, description="Electrons at full scale (shot noise).")
    read_noise_electrons: float = Field(6.0, ge=0, description="Read noise per pixel in electrons.")
    motion: FingerMotionConfig | None = Field(
        None, description="A scripted finger that moves (enters, drifts, settles); null keeps it at rest.")
    tremor_mm: float = Field(
        0.01, ge=0, le=1, description="The finger's tremor: standard deviation of its sideways offset from rest "
        "along each image axis, drawn afresh for every frame (a finger held in the air shakes by about 0.01-0.05); "
        "0 holds it still.")
    # 0 is the rig exactly as designed, which is what an uncalibrated pipeline assumes; the
    # benches build it with errors and calibrate it, as a real rig must be.
    led_position_error_mm: float = Field(
        0.0, ge=0, le=5, description="As built: each LED lies off its designed place by this much, RMS per axis, mm.")
    led_intensity_error: float = Field(
        0.0, ge=0, le=0.3, description="As built: each LED's intensity differs from the design by this share, RMS.")
    led_error_seed: int = Field(0, ge=0, description="Seed of the as-built LED errors: one seed, one rig.")

    @field_validator("ridge_period_range_mm")
    @classmethod
    def _period_range(cls, value: tuple[float, float]) -> tuple[float, float]:
        low, high = value
        if not 0.1 < low <= high < 2.0:
            raise ValueError("needs 0.1 < low <= high < 2 (mm)")
        return value


class SimulatedLedsConfig(Section):
    backend: Literal["simulated"] = "simulated"
    latency_ms: float = Field(0.2, ge=0, description="Time from command to acknowledgement.")


class SimulatedCameraConfig(Section):
    backend: Literal["simulated"] = "simulated"
    width: int = Field(640, ge=64, le=8192)
    height: int = Field(480, ge=64, le=8192)
    bit_depth: Literal[8, 10, 12, 16] = 10
    frame_rate_hz: float = Field(0.0, ge=0, description="Simulated frame rate; 0 renders on demand.")
    exposure_us: float = Field(
        4000.0, gt=0, le=10_000_000, description="Exposure time, µs, ending at each frame's readout."
    )
    exposure_control: bool = Field(True, description="Whether the exposure can be changed (a sensor without it: false).")


class LedLinkTimingConfig(Section):
    """Timing of the protocol link shared by the serial and HID controllers."""

    ack_timeout_ms: float = Field(
        float(HOST_ACK_TIMEOUT_MS), gt=0, le=10_000, description="Wait for each acknowledgement before re-sending, ms.")
    retries: int = Field(
        HOST_RETRIES, ge=0, le=20, description="Re-sends of an unacknowledged command (same seq) before a timeout.")
    # Room for one re-send of a lost heartbeat, at the default ack timeout, before the LEDs go off.
    heartbeat_ms: float = Field(float(HEARTBEAT_PERIOD_MS), gt=0, le=WATCHDOG_TIMEOUT_MS - HOST_ACK_TIMEOUT_MS,
                                description=("Longest silence before a heartbeat, ms; must stay below the firmware's "
                                             f"{WATCHDOG_TIMEOUT_MS} ms LED-off deadline."))
    reconnect_initial_ms: float = Field(100.0, gt=0, description="First wait before reconnecting after a loss, ms.")
    reconnect_max_ms: float = Field(2000.0, gt=0, description="Longest wait between reconnection attempts, ms.")

    @model_validator(mode="after")
    def _backoff_ordered(self):
        if self.reconnect_max_ms < self.reconnect_initial_ms:
            raise ValueError("reconnect_max_ms must be at least reconnect_initial_ms")
        return self


class SerialLedsConfig(LedLinkTimingConfig):
    backend: Literal["serial"] = "serial"
    port: str = Field(min_length=1, description="Serial device, preferably its stable /dev/serial/by-id/... link.")
    baud: int = Field(115200, gt=0, description="Baud rate, bit/s (ignored by USB CDC-ACM devices).")


class HidLedsConfig(LedLinkTimingConfig):
    backend: Literal["hid"] = "hid"
    vid: int = Field(ge=0, le=0xFFFF, description="USB vendor id (YAML accepts 0x1209).")
    pid: int = Field(ge=0, le=0xFFFF, description="USB product id.")
    serial: str | None = Field(None, min_length=1,
                               description="USB serial number string; needed only with several controllers.")
    report_id: int = Field(0, ge=0, le=255, description="HID report id; 0 for unnumbered reports.")
    report_size: int = Field(64, ge=8, le=1024, description="Data bytes per HID report, report id excluded.")


# Pixel formats a measurement may use: uncompressed mono, or YUYV whose Y channel is kept.
MEASUREMENT_FOURCCS = ("GREY", "Y16", "YUYV")
# Bit depths each format can carry (Y16 is a 16-bit container for 10, 12 or 16-bit sensors).
FOURCC_BIT_DEPTHS = {"GREY": (8,), "YUYV": (8,), "Y16": (10, 12, 16)}
# OpenCV's V4L2 backend accepts 1 to 10 buffers.
V4L2_MAX_BUFFERS = 10


class V4l2CameraConfig(Section):
    """A UVC or MIPI camera through OpenCV's V4L2 backend, every control fixed."""

    backend: Literal["v4l2"]
    device: str = Field(
        min_length=1, description="Device node, preferably a stable /dev/v4l/by-id/... link; a bare number is /dev/videoN."
    )
    width: int = Field(ge=16, le=8192, description="Frame width, pixels.")
    height: int = Field(ge=16, le=8192, description="Frame height, pixels.")
    fourcc: Literal["GREY", "Y16", "YUYV"] = Field(
        "GREY", description="Pixel format; MJPEG is lossy and refused for measurements."
    )
    bit_depth: Literal[8, 10, 12, 16] = Field(
        8, description="Significant bits per pixel: 8 for GREY and YUYV; 10, 12 or 16 for Y16."
    )
    frame_rate_hz: float = Field(30.0, gt=0, le=1000, description="Sensor frame rate, frames per second.")
    exposure_us: float = Field(ge=100, le=10_000_000, description="Manual exposure time, µs (set in 100 µs units).")
    gain: float | None = Field(
        description="Fixed sensor gain in the driver's raw units; null only for a sensor without a gain control."
    )
    white_balance_k: float | None = Field(
        None, ge=1000, le=15000, description="Fixed white balance, kelvin; leave null for a mono sensor."
    )
    buffer_count: int = Field(
        2, ge=1, le=V4L2_MAX_BUFFERS, description="Driver buffers; few, so that few stale frames queue up."
    )
    stale_frame_count: int = Field(
        3, ge=0, description="Frames dropped after the not-before instant when the driver gives no timestamps."
    )
    select_timeout_s: int = Field(
        1, ge=1, le=10, description="OpenCV's wait for one V4L2 frame (whole seconds, read once per process)."
    )
    timestamp_latency_us: float = Field(
        0.0, ge=0, description="End of exposure to the driver's buffer timestamp, µs (0 for start-of-frame stamps)."
    )

    @field_validator("fourcc", mode="before")
    @classmethod
    def _refuse_compressed(cls, value: Any) -> Any:
        if isinstance(value, str):
            value = value.strip().upper()
            if value in ("MJPG", "MJPEG", "JPEG", "H264", "HEVC"):
                raise ValueError(
                    f"{value} is lossy compression and cannot be used for measurements; "
                    f"choose one of {', '.join(MEASUREMENT_FOURCCS)}"
                )
        return value

    @model_validator(mode="after")
    def _check_consistency(self) -> "V4l2CameraConfig":
        allowed_depths = FOURCC_BIT_DEPTHS[self.fourcc]
        if self.bit_depth not in allowed_depths:
            raise ValueError(
                f"bit_depth {self.bit_depth} does not fit fourcc {self.fourcc} (allowed: {allowed_depths})"
            )
        if self.fourcc == "YUYV" and self.width % 2:
            raise ValueError(f"YUYV packs pixels in pairs: width {self.width} must be even")
        # Without timestamps, every queued buffer and the frame being exposed may predate the LED.
        if self.stale_frame_count < self.buffer_count + 1:
            raise ValueError(
                f"stale_frame_count {self.stale_frame_count} must be at least buffer_count + 1 = "
                f"{self.buffer_count + 1}: without timestamps that many frames may predate the LED switch"
            )
        return self


class ImageSequenceCameraConfig(Section):
    """Replays recorded frames: a numbered image pattern or a losslessly encoded video file."""

    backend: Literal["image_sequence"]
    source: str = Field(
        min_length=1, description="Image pattern such as recording/frame%03d.png (CAP_IMAGES), or a video file (e.g. FFV1 .mkv)."
    )
    width: int = Field(ge=1, le=8192, description="Frame width, pixels.")
    height: int = Field(ge=1, le=8192, description="Frame height, pixels.")
    bit_depth: Literal[8, 10, 12, 16] = Field(8, description="Significant bits per pixel of the recording.")
    stale_frame_count: int = Field(
        0, ge=0, description="Recorded frames skipped before each delivered one (0 replays every frame in order)."
    )


LedsConfig = Annotated[Union[SimulatedLedsConfig, SerialLedsConfig, HidLedsConfig], Field(discriminator="backend")]
CameraConfig = Annotated[
    Union[SimulatedCameraConfig, V4l2CameraConfig, ImageSequenceCameraConfig], Field(discriminator="backend")
]


class CaptureChecksConfig(Section):
    """Limits of the checks that reject a capture as unusable, each with its own reason."""

    finger_min_contrast: float = Field(
        2.0, gt=1, description="The finger must return this many times more LED light than the background."
    )
    finger_min_area_fraction: float = Field(
        0.08, gt=0, lt=1, description="Smallest finger area, fraction of the image."
    )
    finger_max_offset_fraction: float = Field(
        0.5, gt=0, le=1, description="Largest offset of the finger's centroid from the centre, fraction of half-size."
    )
    saturation_level_fraction: float = Field(
        0.98, gt=0, le=1, description="A pixel at or above this fraction of full scale is saturated."
    )
    finger_max_saturated_fraction: float = Field(
        0.05, ge=0, lt=1, description="Largest fraction of finger pixels at saturation in any one LED frame."
    )
    finger_min_signal_fraction: float = Field(
        0.05, gt=0, lt=1, description="Smallest median LED light on the finger, fraction of full scale."
    )
    led_direction_tolerance_deg: float = Field(
        25.0, gt=0, le=180,
        description="Largest angle between a frame's brightness shift and its LED's azimuth; keep it below half "
        "the LED spacing so that a frame one LED out of step is caught.",
    )
    led_min_shift_px: float = Field(
        0.5, ge=0, description="Brightness shifts smaller than this say nothing about the LED's side, pixels."
    )
    room_light_max_change: float = Field(
        0.2, gt=0, description="Largest relative change of the mean ambient level from before to after the LED frames."
    )
    room_light_floor_fraction: float = Field(
        0.003, ge=0, description="Ambient level changes below this fraction of full scale are ignored."
    )
    motion_max_fraction: float = Field(
        0.005, gt=0, lt=1, description="Largest fraction of the image that may differ between the two ambient frames."
    )
    motion_noise_sigmas: float = Field(6.0, gt=0, description="A pixel differs if by this many noise sigmas.")


class CaptureConfig(Section):
    settle_ms: float = Field(2.0, ge=0, description="Wait after the LED's acknowledgement before exposing.")
    grab_timeout_s: float = Field(
        2.0, gt=0, description="Longest wait for one frame beyond its exposure time (a long exposure is waited for)."
    )
    queue_timeout_s: float = Field(
        60.0, gt=0, le=3600, description="Longest wait of a queued capture; then it fails, with the rig's "
        "fault if it has one (else queue_timeout).",
    )
    led_level: float = Field(1.0, gt=0, le=1, description="Drive level of each LED.")
    lit_min_gain: float = Field(
        1.5, gt=1, description="A lit frame's finger region must be this many times brighter than ambient."
    )
    checks: CaptureChecksConfig = CaptureChecksConfig()


class PipelineConfig(Section):
    shadow_fraction: float = Field(
        0.06, ge=0, lt=1, description="Values below this fraction of the pixel's brightest are shadow."
    )
    saturation_fraction: float = Field(0.98, gt=0, le=1, description="Values at or above this of full scale clip.")
    specular_rejection: bool = Field(
        True, description="Rank, specular-cone and outlier rejection of highlights and cast shadows."
    )
    specular_cone_deg: float = Field(
        20.0, ge=0, le=40, description="Drop a light whose half vector is within this angle of the normal."
    )
    near_light_iterations: int = Field(3, ge=1, le=10, description="Alternations of near-light solve and depth.")
    nominal_height_mm: float = Field(0.0, description="Median height of the finger above z = 0, mm.")
    depth_anchor: Literal["residual", "nominal"] = Field(
        "residual",
        description="Near lights: fix depth's constant by the photometric residual, or at the nominal height.",
    )
    integration: Literal["dct-pcg", "preview", "multigrid", "direct"] = Field(
        "dct-pcg", description="Normal integration solver; preview is fastest and micrometres off."
    )
    threads: int = Field(
        0, ge=0, le=64,
        description="Threads the reconstruction runs its blocks of pixels and rows on; 0: one per core it may use.",
    )
    specular_lobe: bool = Field(
        True, description="Measure the skin's specular lobe in the values inside the specular cone, take it out of "
        "every value and solve again (with specular_rejection).",
    )
    register_frames: bool = Field(
        True, description="Find the finger's moves between the LED frames (a tremor) and read each frame where "
        "it shows the finger at its mean pose.",
    )
    max_leds: int = Field(
        64, ge=3, le=1024,
        description="Most LED images a capture or DiLiGenT folder may have; more are refused before any is read.",
    )


class QualityConfig(Section):
    """What a print must reach for the verdict ``accept``; anything short of it is ``retry``."""

    min_nfiq2: int = Field(
        30, ge=0, le=100, description="Smallest NFIQ 2 score (0-100) accepted; 0 reports NFIQ 2 but never requires it."
    )
    min_usable_area_mm2: float = Field(
        50.0, ge=0, description="Smallest print area whose ridges run one way (orientation coherence), mm^2."
    )
    max_unsolved_fraction: float = Field(
        0.05, ge=0, le=1, description="Largest fraction of the finger left with fewer than three valid LEDs."
    )
    min_leds_per_pixel: int = Field(4, ge=3, le=32, description="A pixel solved from fewer LEDs has no redundancy.")
    max_few_leds_fraction: float = Field(
        0.25, ge=0, le=1, description="Largest fraction of the finger lit by fewer than min_leds_per_pixel LEDs."
    )
    max_motion_fraction: float = Field(
        0.002, ge=0, le=1,
        description="Largest image fraction changed between the ambient frames (capture.checks rejects far more).",
    )
    match_threshold: int = Field(
        40, ge=0, description="Bozorth3 score at or above which a verification says the fingers match."
    )


class InterchangeConfig(Section):
    """Identity written into ISO/IEC 19794-4 and ANSI/NIST-ITL records."""

    originating_agency: str = Field(
        "APPLIANCE", min_length=1, max_length=32, pattern=r"^[A-Za-z0-9._-]+$",
        description="ANSI/NIST-ITL ORI (1.008) and SRC (14.004).",
    )
    destination_agency: str = Field(
        "AFIS", min_length=1, max_length=32, pattern=r"^[A-Za-z0-9._-]+$", description="ANSI/NIST-ITL DAI (1.007)."
    )
    transaction_type: str = Field(
        "CAR", min_length=1, max_length=16, pattern=r"^[A-Za-z0-9]+$", description="ANSI/NIST-ITL TOT (1.004)."
    )
    # 12 bits: the 19794-2:2005 header keeps the other 4 of its 2 bytes for the equipment's
    # certification, and one ID serves both records (19794-4's field would take 16).
    capture_device_id: int = Field(0, ge=0, le=0x0FFF,
                                   description="Capture device ID in ISO/IEC 19794-4 and 19794-2 records, "
                                               "0-4095; 0 unreported.")
    # Written into ANSI/NIST-ITL fields, where a control character (its separators are
    # 0x1C-0x1F) would end the field early.
    device_make: str = Field("fingerprint-appliance", min_length=1, max_length=50, pattern=NO_CONTROL_CHARACTERS,
                             description="14.904 MMS make.")
    device_model: str = Field("contactless-ps", min_length=1, max_length=50, pattern=NO_CONTROL_CHARACTERS,
                              description="14.904 MMS model.")
    device_serial: str = Field("unknown", min_length=1, max_length=50, pattern=NO_CONTROL_CHARACTERS,
                               description="14.904 MMS serial number.")


class WsbdConfig(Section):
    """The WS-BD facade (NIST SP 500-288, OASIS WS-Biometric Devices 1.0) over the same service."""

    enabled: bool = Field(True, description="Serve the WS-BD operations under `prefix`.")
    prefix: str = Field("/wsbd", pattern=r"^(/[A-Za-z0-9._~-]+)+$", description="URL path of the WS-BD service.")
    namespace: Literal[
        "http://docs.oasis-open.org/bioserv/ns/wsbd-1.0",
        "urn:oid:2.16.840.1.101.3.9.3.1",
        "http://docs.oasis-open.org/biometrics/ns/ws-bd-1.0",
    ] = Field("http://docs.oasis-open.org/bioserv/ns/wsbd-1.0",
              description="XML namespace of the documents: OASIS 1.0, SP 500-288 v1, or the 2014 OASIS drafts.")
    inactivity_timeout_s: int = Field(600, ge=1, description="A session unused this long is dropped, seconds.")
    maximum_sessions: int = Field(16, ge=1, le=1024, description="Sessions registered at once.")
    auto_drop_lru_sessions: bool = Field(
        True, description="When full, registering drops the least recently used session (else it fails).")
    lock_stealing_prevention_s: float = Field(
        10.0, ge=0, description="The lock can be stolen only from a holder idle this long, seconds.")
    initialization_timeout_s: float = Field(
        10.0, gt=0, description="Longest wait of initialize for the rig to come up, seconds.")
    capture_timeout_s: float = Field(
        30.0, gt=0, description="Longest wait of capture for its frames (queue included), seconds; then sensorTimeout.")
    post_acquisition_processing_s: float = Field(
        2.0, ge=0, description="Advertised time from capture to a downloadable result, seconds.")
class PreviewConfig(Section):
    """The live preview the hardware thread grabs while no capture runs and a client watches."""

    frame_rate_hz: float = Field(15.0, gt=0, le=60, description="Preview frames per second at most.")
    width: int = Field(320, ge=64, le=1920, description="Width of the served (downscaled) preview, pixels.")
    jpeg_quality: int = Field(80, ge=10, le=100, description="JPEG quality of preview frames.")
    led_level: float = Field(
        0.25, gt=0, le=1, description="Every LED lights at this level for the preview: a usable picture, no glare."
    )
    idle_s: float = Field(2.0, gt=0, le=60, description="The preview stops this long after the last client asked.")
    max_stream_clients: int = Field(8, ge=1, le=100, description="MJPEG streams at once; more are refused (429).")
    send_timeout_s: float = Field(
        2.0, gt=0, le=60, description="An MJPEG client that takes longer than this to take one frame is dropped."
    )


class PlacementConfig(Section):
    """Guidance from each preview frame: where the finger is and what the person should do."""

    max_offset_mm: float = Field(
        2.0, gt=0, description="Largest offset of the fingertip's pad centre from the image centre, mm.")
    finger_width_mm: float = Field(
        13.0, gt=1, description="Apparent finger width at the working height, mm (wider: too close); "
        "the dim rims make it about 0.85 of the true width.")
    width_tolerance: float = Field(
        0.15, gt=0, lt=1, description="Relative deviation from finger_width_mm still counted as the right height.")
    min_sharpness: float = Field(
        0.02, ge=0, description="Least ridge contrast (band-passed, relative to brightness) of a focused finger.")
    max_speed_mm_s: float = Field(2.0, gt=0, description="A finger moving faster than this is told to hold still.")
    min_contrast: float = Field(2.0, gt=1, description="The finger must be this many times brighter than the rest.")
    min_coverage: float = Field(0.02, gt=0, lt=1, description="Less of the frame than this is no finger.")
    auto_capture_hold_s: float | None = Field(
        None, gt=0, description="Capture once placement has held ready this long; null: only on request.")


class AppConfig(BaseModel):
    """The whole configuration; see ``config.yaml`` for the documented defaults."""

    model_config = ConfigDict(extra="forbid", validate_default=True)

    api: ApiConfig = ApiConfig()
    store: StoreConfig = StoreConfig()
    daemon: DaemonConfig = DaemonConfig()
    rig: RigConfig = RigConfig()
    simulator: SceneConfig = SceneConfig()
    leds: LedsConfig = SimulatedLedsConfig()
    camera: CameraConfig = SimulatedCameraConfig()
    capture: CaptureConfig = CaptureConfig()
    pipeline: PipelineConfig = PipelineConfig()
    quality: QualityConfig = QualityConfig()
    interchange: InterchangeConfig = InterchangeConfig()
    wsbd: WsbdConfig = WsbdConfig()
    preview: PreviewConfig = PreviewConfig()
    placement: PlacementConfig = PlacementConfig()


def find_config(explicit: str | os.PathLike[str] | None = None) -> Path | None:
    """Path of the configuration file to load, or ``None`` for the packaged default."""
    if explicit is not None:
        return Path(explicit)
    from_env = os.environ.get("APPLIANCE_CONFIG")
    if from_env:
        return Path(from_env)
    for candidate in (Path("config.yaml"), SYSTEM_CONFIG):
        if candidate.is_file():
            return candidate
    return None


class _UniqueKeyLoader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):  # type: ignore[misc]
    """YAML's safe loader, except that a key given twice in one mapping is an error: the
    later value silently winning hides a typo or a bad merge. libyaml's parser where PyYAML
    has it: the pure-Python one took 0.1 s of every command's start on the packaged file."""


def _mapping_without_duplicates(loader: _UniqueKeyLoader, node: yaml.MappingNode) -> dict[Any, Any]:
    seen: set[Any] = set()
    for key_node, _ in node.value:
        if key_node.tag == MERGE_TAG:
            continue  # "<<: *defaults": the mapping's own keys override the merged ones, as YAML says
        key = loader.construct_object(key_node)
        try:
            duplicate = key in seen
        except TypeError:  # an unhashable key; the safe loader names it
            break
        if duplicate:
            raise yaml.constructor.ConstructorError(
                "while reading a mapping", node.start_mark, f"found the key {key!r} twice", key_node.start_mark)
        seen.add(key)
    loader.flatten_mapping(node)
    return loader.construct_mapping(node)


MERGE_TAG = "tag:yaml.org,2002:merge"


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping_without_duplicates)


def _read_yaml(text: str, source: str) -> dict[str, Any]:
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{source}: not valid YAML: {exc}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: the top level must be a mapping of sections, not {type(data).__name__}")
    for key in data:
        if not isinstance(key, str):
            raise ConfigError(f"{source}: section names are text, got {_shown(key)}")
    if _more_values_than(data, MAX_CONFIG_VALUES):
        raise ConfigError(f"{source}: the configuration expands to more than {MAX_CONFIG_VALUES} values "
                          "(YAML aliases repeating each other?)")
    return data


# The packaged file holds a few hundred values. YAML aliases share what they repeat, so a
# few lines can stand for billions of values that validation would then visit one by one.
MAX_CONFIG_VALUES = 100_000


def _more_values_than(data: Any, limit: int) -> bool:
    """Whether ``data`` (lists and mappings, shared parts counted each time they appear)
    holds more than ``limit`` values; it stops counting there."""
    waiting, counted = [data], 0
    while waiting:
        value = waiting.pop()
        counted += 1
        if counted > limit:
            return True
        if isinstance(value, dict):
            waiting.extend(value.values())
        elif isinstance(value, list):
            waiting.extend(value)
    return False


# A value in an error message is shown this short: it may be a whole section, or huge.
_SHORT = reprlib.Repr()
_SHORT.maxstring = _SHORT.maxother = 60
_SHORT.maxlist = _SHORT.maxdict = 6
_SHORT.maxlevel = 3


def _shown(value: Any) -> str:
    return _SHORT.repr(value)


ENVIRONMENT_PREFIX = "APPLIANCE_"
ENVIRONMENT_OTHERS = ("APPLIANCE_CONFIG",)  # read by find_config, not a key


def environment_overrides(environ: Mapping[str, str]) -> tuple[dict[str, Any], list[str], dict[tuple[str, ...], str]]:
    """The ``APPLIANCE_<SECTION>__<KEY>`` variables as nested configuration data, the
    names of those that name no key (a misspelt override must not silently not apply),
    and the variable that set each key path (``("api", "port")``: ``APPLIANCE_API__PORT``).

    Names are case-insensitive. A value is text for pydantic to convert, except where the
    key holds a section, a list or a mapping: there it is JSON
    (``APPLIANCE_SIMULATOR__RIDGE_PERIOD_RANGE_MM='[0.4, 0.5]'``).
    """
    overrides: dict[str, Any] = {}
    unknown = []
    set_by: dict[tuple[str, ...], str] = {}
    for name in sorted(environ):
        if not name.upper().startswith(ENVIRONMENT_PREFIX) or name.upper() in ENVIRONMENT_OTHERS:
            continue
        path = name[len(ENVIRONMENT_PREFIX):].lower().split("__")
        models: list[Any] = [AppConfig]
        for part in path:
            fields = [model.model_fields[part] for model in models if part in model.model_fields]
            if not fields:
                unknown.append(name)
                break
            models = [kind for field in fields for kind in _annotation_parts(field.annotation)
                      if isinstance(kind, type) and issubclass(kind, BaseModel)]
        else:
            target = overrides
            for part in path[:-1]:
                if not isinstance(target.get(part), dict):
                    target[part] = {}
                target = target[part]
            target[path[-1]] = _environment_value(name, environ[name], [field.annotation for field in fields])
            set_by[tuple(path)] = name
    return overrides, unknown, set_by


def _environment_value(name: str, text: str, annotations: list[Any]) -> Any:
    """An override's value: JSON where the key admits structured values, else the text."""
    kinds = [kind for annotation in annotations for kind in _union_members(annotation)]
    if not any(_is_structured(kind) for kind in kinds):
        return text
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        if all(_is_structured(kind) for kind in kinds):
            raise ConfigError(f"{name} must be JSON (its key holds a list, mapping or section), got {text!r}") from None
        return text


def _union_members(annotation: Any) -> list[Any]:
    """The alternatives of an annotation (through ``Annotated`` and unions), ``None`` left out."""
    origin = typing.get_origin(annotation)
    if origin is Annotated:
        return _union_members(typing.get_args(annotation)[0])
    if origin is Union or origin is types.UnionType:
        return [kind for argument in typing.get_args(annotation) for kind in _union_members(argument)]
    return [] if annotation is type(None) else [annotation]


def _is_structured(kind: Any) -> bool:
    kind = typing.get_origin(kind) or kind
    return isinstance(kind, type) and issubclass(kind, (BaseModel, list, tuple, dict, set, frozenset))


def deep_merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``override``'s values in place, mappings merged key by key."""
    merged = dict(base)
    for key, value in override.items():
        old = merged.get(key)
        merged[key] = deep_merge(old, value) if isinstance(old, dict) and isinstance(value, dict) else value
    return merged


def describe_problem(error: dict[str, Any]) -> str:
    """One of a ``ValidationError``'s errors as a line naming the key, its value and what
    is wrong with it."""
    key = ".".join(str(part) for part in error_location(error["loc"])) or "(top level)"
    if error["type"] == "extra_forbidden":
        return f"{key}: unknown key"
    if error["type"] == "union_tag_not_found":  # a section without its backend (or other tag)
        tag = str(error.get("ctx", {}).get("discriminator", "")).strip("'")
        return f"{key}.{tag}: missing; the {key} section names its {tag} when it sets anything else"
    value = error.get("input")
    return f"{key} = {_shown(value)}: {error['msg']}"


# A configuration is a few kilobytes; this bounds what a mistyped path (a device) may cost.
MAX_CONFIG_BYTES = 1024 * 1024


def load_config(explicit: str | os.PathLike[str] | None = None) -> tuple[AppConfig, str]:
    """Load and validate the configuration.

    Returns the configuration and a description of where it came from. Raises
    ``ConfigError`` naming each wrong key, its value and what is allowed.
    """
    path = find_config(explicit)
    if path is None:
        source = "packaged default config.yaml"
        text = resources.files("appliance").joinpath("config.yaml").read_text(encoding="utf-8")
    else:
        source = str(path)
        try:
            text = read_limited(path, limit=MAX_CONFIG_BYTES).decode("utf-8")
        except OSError as exc:
            raise ConfigError(f"cannot read configuration {path}: {exc.strerror}") from None
        except UnicodeDecodeError as exc:
            raise ConfigError(f"{path} is not a YAML text file (not UTF-8 at byte {exc.start})") from None
    overrides, unknown, set_by = environment_overrides(os.environ)
    if unknown:
        raise ConfigError(f"unknown configuration key in the environment: {', '.join(unknown)} "
                          f"(overrides are {ENVIRONMENT_PREFIX}<SECTION>__<KEY>, e.g. APPLIANCE_API__PORT)")
    # The environment overrides the file, as an operator expects of a systemd drop-in.
    data = deep_merge(_read_yaml(text, source), overrides)
    try:
        config = AppConfig(**data)
    except ValidationError as exc:
        problems = "\n  ".join(describe_problem(e) + _set_by_environment(e["loc"], set_by) for e in exc.errors())
        raise ConfigError(f"{source}: invalid configuration:\n  {problems}") from None
    return config, source


def _set_by_environment(location: tuple, set_by: dict[tuple[str, ...], str]) -> str:
    """`` (set by APPLIANCE_...)`` naming the variable that gave the value at ``location``
    (the longest variable path that begins it, a union's tag in the location skipped),
    else empty: then the value is the file's."""
    names = [str(part) for part in location]
    for variable_path, variable in sorted(set_by.items(), key=lambda item: -len(item[0])):
        remaining = iter(names)
        # ... or a section the variable made (its backend missing: ``camera`` for APPLIANCE_CAMERA__WIDTH).
        if names[:1] == list(variable_path[:1]) and (all(part in remaining for part in variable_path)
                                                     or list(variable_path[: len(names)]) == names):
            return f" (set by {variable})"
    return ""
