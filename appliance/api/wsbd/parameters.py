"""What the WS-BD sensor advertises (``info``) and accepts (``configure``).

Configuration belongs to the sensor, not to a session: whoever holds the lock sets it and
every later capture uses it. ``submodality`` (which finger) has no default, so a sensor
is not fully configured until a client says which finger it is about to capture.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

from appliance.api.schemas import EXPOSURE_OVERRIDE_US
from appliance.api.wsbd.documents import Parameter, Range
from appliance.api.wsbd.status import Status
from appliance.capture.led_selection import select_leds
from appliance.config import AppConfig
from appliance.errors import BadInput

MODALITY = "Finger"
# WS-BD finger submodalities and their ANSI/NIST-ITL finger positions.
FINGER_POSITIONS = {
    "RightThumb": 1, "RightIndexFinger": 2, "RightMiddleFinger": 3, "RightRingFinger": 4, "RightLittleFinger": 5,
    "LeftThumb": 6, "LeftIndexFinger": 7, "LeftMiddleFinger": 8, "LeftRingFinger": 9, "LeftLittleFinger": 10,
}


@dataclasses.dataclass(frozen=True)
class OutputFormat:
    code: int  # the digit in the WS-BD capture id (capture_ids)
    name: str
    content_type: str
    thumbnail: bool  # whether /download/{id}/{maxSize} can scale it
    description: str


OUTPUT_FORMATS = (
    OutputFormat(0, "printPng", "image/png", True, "500 ppi rolled-equivalent print, 8-bit grey PNG"),
    OutputFormat(1, "printWsq", "image/x-wsq", True, "500 ppi rolled-equivalent print, WSQ at 0.75 bpp"),
    OutputFormat(2, "depthMap", "image/png", True,
                 "16-bit PNG depth map: mm = depthOffsetMillimetres + value * depthScaleMillimetres"),
    OutputFormat(3, "rawFrames", "application/zip", False,
                 "the raw LED and ambient frames with capture.json, as the sensor took them"),
)


@dataclasses.dataclass(frozen=True)
class Configuration:
    """The sensor's configuration; None fields are not configured yet or left at default."""

    submodality: str | None = None
    leds: tuple[int, ...] | None = None  # None: every LED of the ring
    exposure_us: float | None = None  # None: the camera's configured exposure
    output_formats: tuple[str, ...] = ("printPng",)

    @property
    def complete(self) -> bool:
        return self.submodality is not None

    def as_dictionary(self, ring_count: int) -> dict[str, Any]:
        values: dict[str, Any] = {
            "modality": MODALITY,
            "leds": list(self.leds or range(1, ring_count + 1)),
            "outputFormat": list(self.output_formats),
        }
        if self.submodality is not None:
            values["submodality"] = self.submodality
        if self.exposure_us is not None:
            values["exposureMicroseconds"] = self.exposure_us
        return values


@dataclasses.dataclass(frozen=True)
class Rejection:
    status: Status
    bad_fields: list[str]
    message: str


class Sensor:
    """The rig as WS-BD describes it: its parameters, limits and output formats."""

    def __init__(self, config: AppConfig, *, supports_exposure: bool, formats: Sequence[OutputFormat]) -> None:
        self.config = config
        self.supports_exposure = supports_exposure
        self.formats = {f.name: f for f in formats}

    def format_by_code(self, code: int) -> OutputFormat | None:
        return next((f for f in self.formats.values() if f.code == code), None)

    # -- configure ---------------------------------------------------------------
    def configure(self, current: Configuration, proposed: dict[str, Any]) -> Configuration | Rejection:
        """``current`` with ``proposed`` applied, or why not (nothing is applied then).

        Unknown keys give noSuchParameter, values outside what info allows give badValue,
        an exposure on a camera without exposure control gives unsupported; badFields
        names the keys at fault.
        """
        unknown = [key for key in proposed if key not in CONFIGURABLE]
        if unknown:
            return Rejection(Status.NO_SUCH_PARAMETER, unknown, f"no such parameter: {', '.join(unknown)}")
        changes: dict[str, Any] = {}
        bad: dict[str, str] = {}
        for key, value in proposed.items():
            try:
                field, converted = getattr(self, f"_read_{key}")(value)
            except (BadInput, TypeError, ValueError) as exc:
                bad[key] = str(exc)
                continue
            if field is not None:
                changes[field] = converted
        if bad:
            return Rejection(Status.BAD_VALUE, list(bad), "; ".join(f"{k}: {why}" for k, why in bad.items()))
        if changes.get("exposure_us") is not None and not self.supports_exposure:
            return Rejection(Status.UNSUPPORTED, ["exposureMicroseconds"], "this camera has no exposure control")
        return dataclasses.replace(current, **changes)

    def _read_modality(self, value: Any) -> tuple[None, None]:
        if value != MODALITY:
            raise ValueError(f"this sensor's modality is {MODALITY}")
        return None, None

    def _read_submodality(self, value: Any) -> tuple[str, str]:
        if value not in FINGER_POSITIONS:
            raise ValueError(f"one of {', '.join(FINGER_POSITIONS)}")
        return "submodality", value

    def _read_leds(self, value: Any) -> tuple[str, tuple[int, ...] | None]:
        numbers = value if isinstance(value, list) else [value]
        if not all(isinstance(n, int) and not isinstance(n, bool) for n in numbers):
            raise ValueError("LED numbers are integers")
        return "leds", tuple(select_leds(numbers, self.config.rig.leds))

    def _read_exposureMicroseconds(self, value: Any) -> tuple[str, float | None]:  # noqa: N802 (the WS-BD key)
        if value is None:
            return "exposure_us", None
        low, high = EXPOSURE_OVERRIDE_US
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not low <= value <= high:
            raise ValueError(f"a number of microseconds from {low:g} to {high:g}")
        return "exposure_us", float(value)

    def _read_outputFormat(self, value: Any) -> tuple[str, tuple[str, ...]]:  # noqa: N802 (the WS-BD key)
        names = value if isinstance(value, list) else [value]
        if not names or len(set(names)) != len(names) or not all(n in self.formats for n in names):
            raise ValueError(f"one or more distinct of {', '.join(self.formats)}")
        return "output_formats", tuple(names)

    # -- info --------------------------------------------------------------------
    def info(self) -> dict[str, Any]:
        """Every standard key of the service information, then the configurable parameters."""
        wsbd = self.config.wsbd

        def fixed(name: str, kind: str, value: Any) -> Parameter:
            return Parameter(name, kind, value)

        def ms(seconds: float) -> int:
            return round(seconds * 1000)

        count = self.config.rig.leds.count
        parameters = [
            fixed("inactivityTimeout", "xs:nonNegativeInteger", wsbd.inactivity_timeout_s),
            fixed("maximumConcurrentSessions", "xs:positiveInteger", wsbd.maximum_sessions),
            fixed("autoDropLRUSessions", "xs:boolean", wsbd.auto_drop_lru_sessions),
            fixed("leastRecentlyUsedSessionsAutomaticallyDropped", "xs:boolean", wsbd.auto_drop_lru_sessions),
            fixed("initializationTimeout", "xs:nonNegativeInteger", ms(wsbd.initialization_timeout_s)),
            fixed("getConfigurationTimeout", "xs:nonNegativeInteger", 1000),
            fixed("setConfigurationTimeout", "xs:nonNegativeInteger", 1000),
            fixed("captureTimeout", "xs:nonNegativeInteger", ms(wsbd.capture_timeout_s)),
            fixed("postAcquisitionProcessingTime", "xs:nonNegativeInteger", ms(wsbd.post_acquisition_processing_s)),
            fixed("lockStealingPreventionPeriod", "xs:nonNegativeInteger", ms(wsbd.lock_stealing_prevention_s)),
            fixed("maximumStorageCapacity", "xs:positiveInteger", self.config.store.max_bytes),
            fixed("lruCaptureDataAutomaticallyDropped", "xs:boolean", True),
            Parameter("modality", "xs:string", MODALITY, allowed_values=[MODALITY]),
            Parameter("submodality", "xs:string", None, read_only=False, allowed_values=list(FINGER_POSITIONS)),
            Parameter("leds", "xs:int", list(range(1, count + 1)), read_only=False, supports_multiple=True,
                      allowed_values=[Range(1, count)]),
            Parameter("exposureMicroseconds", "xs:double", None, read_only=not self.supports_exposure,
                      allowed_values=[Range(*EXPOSURE_OVERRIDE_US)]),
            Parameter("outputFormat", "xs:string", ["printPng"], read_only=False, supports_multiple=True,
                      allowed_values=list(self.formats)),
        ]
        return {p.name: p for p in parameters}


CONFIGURABLE = ("modality", "submodality", "leds", "exposureMicroseconds", "outputFormat")
