"""Request and response bodies of the REST API, as they appear in the OpenAPI schema."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, StringConstraints, WithJsonSchema, field_validator

from appliance.capture.led_selection import MIN_LEDS
from appliance.interchange.fingers import FINGER_NAMES, SUBJECT_PATTERN
from appliance.service.jobs import JobStage, JobState
from appliance.storage.calibration import GAIN_MAP_NAME


def _json_number(value: Any) -> Any:
    """JSON's numbers: 6 and 6.0 (an integer, as JSON Schema has it), never true or "6"
    (which lax pydantic would take). Put constraints before it in ``Annotated`` (the
    schema loses those after it)."""
    if isinstance(value, (bool, str)):
        raise ValueError("must be a number")
    return value


def decimal_digits(text: str) -> str:
    """An integer in a URL (a path segment, a query value) as written: ASCII decimal digits,
    no sign, point or padding (lax pydantic reads "1.0", "01" and " 1" as 1). Put
    constraints before it in ``Annotated``, as for ``_json_number``."""
    if not (text.isascii() and text.isdigit()) or (len(text) > 1 and text[0] == "0"):
        raise ValueError("must be an integer written in decimal digits, e.g. 1")
    return text


# Which LEDs a rig can use is checked against its ring (400 bad_input, one rule for every
# wrong choice); the body's schema documents those limits (``document_rig`` puts in the
# ring's count) and validates only the types (422).
LED_CHOICE_SCHEMA = {
    "type": "array", "items": {"type": "integer", "minimum": 1, "maximum": 32},
    "minItems": MIN_LEDS, "maxItems": 32, "uniqueItems": True,
}
# A capture's exposure override, µs: what REST and WS-BD accept alike.
EXPOSURE_OVERRIDE_US = (10.0, 10_000_000.0)
# No control characters (C0, DEL, C1): a label is shown to people and written into logs and files.
PRINTABLE = r"^[^\x00-\x1f\x7f-\x9f]*$"


class AttemptBody(BaseModel):
    """How to capture: the body of an enrolment's next attempt, and the start of a capture's."""

    model_config = ConfigDict(extra="forbid")

    # The schema's bound checked too: a body of millions of LEDs is refused before any is read.
    leds: Annotated[list[Annotated[int, BeforeValidator(_json_number)]], Field(max_length=LED_CHOICE_SCHEMA["maxItems"]),
                    WithJsonSchema(LED_CHOICE_SCHEMA)] | None = (
        Field(None, description="LEDs to use, numbered from 1 (the schema's maximum is this rig's count); default "
              "all. An LED the ring lacks, a repeated one or fewer than three: 400.")
    )
    exposure_us: Annotated[float, Field(ge=EXPOSURE_OVERRIDE_US[0], le=EXPOSURE_OVERRIDE_US[1], allow_inf_nan=False),
                           BeforeValidator(_json_number)] | None = Field(
        None, description="Exposure for this capture, µs; default the configured one."
    )


class CaptureBody(AttemptBody):
    label: Annotated[str, StringConstraints(max_length=200, pattern=PRINTABLE)] | None = Field(
        None, description="Free text stored with the capture; no control characters."
    )
    finger: FingerCode | FingerName = Field(
        0, description="Finger position: ISO/IEC 19794 / ANSI/NIST-ITL code 0-10 (0 unknown, 1-5 right thumb to "
        "little, 6-10 left thumb to little) or its name, e.g. right_index. Written into every record.",
    )
    subject: Subject | None = Field(
        None, description="Opaque subject reference from the kiosk: stored with the capture and written into "
        "its records, never logged.",
    )


FingerCode = Annotated[int, Field(ge=0, le=len(FINGER_NAMES) - 1), BeforeValidator(_json_number)]
FingerName = Literal[FINGER_NAMES]  # type: ignore[valid-type]
Subject = Annotated[str, StringConstraints(pattern=f"^{SUBJECT_PATTERN.pattern}$")]


class Quality(BaseModel):
    nfiq2: int | None = Field(description="NFIQ 2 score 0-100; null when it could not be computed (see nfiq2_reason).")
    nfiq2_reason: str | None
    verdict: Literal["accept", "retry"]
    reasons: list[dict[str, str]] = Field(description="Why to retry: {code, detail}, e.g. nfiq2_low, finger_moved.")
    model_config = ConfigDict(extra="allow")


EnrolledCode = Annotated[int, Field(ge=1, le=len(FINGER_NAMES) - 1), BeforeValidator(_json_number)]
EnrolledName = Literal[FINGER_NAMES[1:]]  # type: ignore[valid-type]


class EnrolmentBody(BaseModel):
    model_config = ConfigDict(extra="forbid")

    subject: Subject = Field(description="Opaque subject reference: stored, written into the records, never logged.")
    fingers: list[EnrolledCode] | list[EnrolledName] = Field(
        description="Fingers to collect, in order: codes 1-10, or names (right_thumb ... left_little), each once.",
        json_schema_extra={"minItems": 1, "maxItems": len(FINGER_NAMES) - 1, "uniqueItems": True},
    )
    attempts: Annotated[int, BeforeValidator(_json_number)] = Field(
        3, ge=1, le=10, description="Captures each finger may take at most.")

    @field_validator("fingers")
    @classmethod
    def _distinct(cls, fingers: list[int] | list[str]) -> list[int] | list[str]:
        if not 1 <= len(fingers) < len(FINGER_NAMES):
            raise ValueError(f"name 1 to {len(FINGER_NAMES) - 1} fingers")
        repeated = sorted({str(f) for f in fingers if fingers.count(f) > 1})
        if repeated:
            raise ValueError(f"each finger once; repeated: {', '.join(repeated)}")
        return fingers


class EnrolmentFinger(BaseModel):
    finger: int
    name: str
    status: Literal["pending", "accepted", "exhausted"]
    attempts_used: int
    attempts_left: int
    best: dict[str, Any] | None = Field(description="The best attempt so far: capture, verdict, nfiq2.")
    captures: list[dict[str, Any]] = Field(description="Every attempt: capture, state, verdict, nfiq2, reasons.")


class Enrolment(BaseModel):
    id: str
    subject: str
    created: str
    attempts: int
    state: Literal["open", "complete"] = Field(description="complete: every finger accepted or out of attempts.")
    in_progress: str | None = Field(description="The capture of this enrolment still running, if any.")
    next: dict[str, Any] | None = Field(
        description="What to capture now: finger, name, attempt, repeat, and reasons (why to repeat the last attempt)."
    )
    fingers: list[EnrolmentFinger]
    url: str


class Verification(BaseModel):
    capture: str
    reference: Literal["png", "wsq", "iso19794-2"] = Field(description="What the reference was.")
    score: int = Field(description="Bozorth3 similarity; higher is more alike.")
    threshold: int = Field(description="quality.match_threshold")
    decision: Literal["match", "no_match"]
    minutiae: list[int] = Field(description="Minutiae of the capture's print and of the reference.")


class Problem(BaseModel):
    """RFC 9457 problem details; ``type`` ends in a stable name such as ``finger_not_detected``."""

    type: str
    title: str
    status: int
    detail: str


class CaptureError(BaseModel):
    type: str = Field(description="Stable problem type, e.g. finger_not_detected, controller_timeout.")
    title: str
    detail: str


class JobProgress(BaseModel):
    fraction: float = Field(description="Share of the job done, 0 to 1 (frames are the first half).")
    frame: int = Field(description="Frames taken so far.")
    frames: int = Field(description="Frames the capture takes: ambient, one per LED, ambient again.")


class CaptureJob(BaseModel):
    id: str
    state: JobState
    stage: JobStage | None = Field(
        None, description="What a running job does; a finished one keeps the stage it ended in. "
        "From `storing` on, a cancel is refused (409 cancel_too_late).")
    progress: JobProgress = JobProgress(fraction=0.0, frame=0, frames=0)
    label: str | None = None
    leds: list[int] | None = None
    exposure_us: float | None = None
    finger: int = 0
    subject: str | None = None
    enrolment: str | None = Field(None, description="The enrolment this capture is an attempt of.")
    created: str
    started: str | None = None
    finished: str | None = None
    timings_s: dict[str, float] = {}
    error: CaptureError | None = None
    figures: dict[str, Any] = {}
    quality: Quality | None = Field(None, description="NFIQ 2 and the verdict, once the capture is reconstructed.")
    url: str


class CapturePage(BaseModel):
    items: list[CaptureJob]
    next: str | None = Field(description="URL of the next (older) page; null on the last page.")


class RetentionStatus(BaseModel):
    keep_captures: int = Field(description="Most captures kept.")
    max_bytes: int = Field(description="Most bytes kept.")
    max_age_hours: float = Field(description="Captures older than this are deleted.")
    min_free_bytes: int = Field(description="A capture fails with storage_full below this much free space.")


class StoreStatus(BaseModel):
    captures: int
    bytes: int
    encrypted: bool
    removed_leftovers: list[str] = Field(description="Leftovers of interrupted writes removed at start-up.")
    retention: RetentionStatus


class CalibrationState(BaseModel):
    installed: str | None = Field(description="When the loaded calibration was installed (ISO 8601); null if none.")
    created_utc: str | None = Field(description="When the loaded calibration was measured; null if none or unusable.")
    healthy: bool = Field(description="false: the installed calibration would make captures fail (they answer "
                          "calibration_unusable); remove it with DELETE /v1/calibration or install another.")
    problem: str | None = Field(description="What is wrong with it, when not healthy.")


class Status(BaseModel):
    rig: Literal["starting", "idle", "capturing", "processing", "fault", "stopped"]
    fault: dict[str, Any] | None
    queue: dict[str, int]
    current_capture: str | None
    backends: dict[str, str]
    controller: dict[str, Any]
    camera: dict[str, Any]
    last_capture_timings_s: dict[str, float]
    quality: dict[str, Any] = Field(
        description="nfiq2_available (false without nbis-py, with nfiq2_unavailable_reason) and last_capture: "
        "the latest capture's NFIQ 2, verdict and reasons."
    )
    calibration_age_s: float | None = Field(description="Seconds since the calibration was installed; null if none.")
    calibration: CalibrationState
    store: StoreStatus
    versions: dict[str, str]
    uptime_s: float


class PlacementOffset(BaseModel):
    x: float = Field(description="mm to the right of the image centre")
    y: float = Field(description="mm above the image centre")


class Placement(BaseModel):
    code: Literal["no_finger", "move_left", "move_right", "move_up", "move_down", "closer", "farther",
                  "hold_still", "ready"] = Field(description="What the person should do, first things first; "
                                                 "directions are those of the preview image.")
    text: str = Field(description="The code in words, for the screen.")
    ready_for_s: float = Field(description="How long the placement has been ready without a break, s.")
    frame: int = Field(description="Preview frame number the guidance is from.")
    age_s: float = Field(description="Age of that frame, s.")
    present: bool
    coverage: float = Field(description="Share of the frame the finger covers.")
    offset_mm: PlacementOffset | None = Field(description="Fingertip pad centre from the image centre.")
    tip_in_view: bool
    width_mm: float | None = Field(description="Apparent finger width (a closer finger looks wider).")
    sharpness: float | None = Field(description="Band-passed ridge contrast: low when out of focus.")
    speed_mm_s: float | None = Field(description="Speed of the pad centre between frames.")
    frame_mm: dict[str, float] = Field(description="The preview's field of view, `width` and `height`, mm.")


class Health(BaseModel):
    status: Literal["ok", "fault"] = Field(description="fault: the rig has a fault (the daemon keeps retrying).")
    hardware_thread: Literal["alive"]


FiniteNumber = Annotated[float, Field(allow_inf_nan=False), BeforeValidator(_json_number)]
PositiveNumber = Annotated[float, Field(gt=0, allow_inf_nan=False), BeforeValidator(_json_number)]
Vector3 = Annotated[list[FiniteNumber], Field(min_length=3, max_length=3)]


class CalibrationLens(BaseModel):
    """The lens model of ``appliance calibrate pitch`` (OpenCV's camera matrix and k1, k2, p1, p2, k3)."""

    model_config = ConfigDict(extra="allow")

    camera_matrix: Annotated[list[Vector3], Field(min_length=3, max_length=3)] = Field(description="3x3, pixels.")
    distortion: Annotated[list[FiniteNumber], Field(min_length=5, max_length=5)] = Field(
        description="k1, k2, p1, p2, k3.")
    reprojection_rms_px: FiniteNumber | None = None


class CalibrationLed(BaseModel):
    """One LED's calibration; each field left out keeps the configured value."""

    model_config = ConfigDict(extra="allow")

    led: Annotated[int, Field(ge=1, le=32), BeforeValidator(_json_number)] = Field(
        description="LED number from 1, each once.")
    direction: Vector3 | None = Field(None, description="Unit vector toward the LED (not of zero length).")
    position_mm: Vector3 | None = Field(None, description="Position in the camera frame, mm.")
    position_rms_mm: FiniteNumber | None = None
    relative_intensity: PositiveNumber | None = None
    gain: Annotated[str, StringConstraints(pattern=GAIN_MAP_NAME.pattern.removesuffix("$") + r"\.npy$")] | None = (
        Field(None, description="File name of its flat-field gain map: gain_led1.npy is the map gain_led1 of "
              "gain_maps, which must be uploaded with it."))


class CalibrationDocument(BaseModel):
    """A calibration record's ``calibration.json``, as ``appliance calibrate`` writes it.

    ``leds[].gain`` names a gain map of ``gain_maps`` (``gain_led1.npy`` is the map
    ``gain_led1``). The whole record is validated before it is installed; what the schema
    cannot say (LED numbers each once, gain maps that are uploaded, of the camera's shape,
    and a calibration that keeps captures working) is refused with invalid_calibration.
    """

    model_config = ConfigDict(extra="allow")

    format: Literal["fingerprint-calibration"] = Field(description="Always fingerprint-calibration.")
    version: Literal[1] = Field(description="Version of the record format.")
    created_utc: str = Field(description="When the calibration was measured, ISO 8601 UTC.")
    leds: Annotated[list[CalibrationLed], Field(max_length=32)] = Field(description="Calibrated LEDs (may be empty).")
    image_shape: Annotated[list[Annotated[int, Field(ge=1), BeforeValidator(_json_number)]],
                           Field(min_length=2, max_length=2)] | None = Field(None, description="[rows, cols].")
    pixel_pitch_mm: PositiveNumber | None = Field(None, description="Size of a pixel on the reference plane, mm.")
    lens: CalibrationLens | None = None


class CalibrationBody(BaseModel):
    model_config = ConfigDict(extra="forbid")

    document: CalibrationDocument
    gain_maps: dict[Annotated[str, StringConstraints(pattern=GAIN_MAP_NAME.pattern)], str] = Field(
        {}, max_length=64, json_schema_extra={"additionalProperties": False},
        description="Flat-field gain maps by name, each a base64 .npy float array of the camera's shape "
        "(checked on upload: 422 invalid_calibration otherwise).",
    )


class Calibration(BaseModel):
    document: dict[str, Any]
    installed: str
    age_s: float
    gain_maps: list[str]


def problem_response(description: str) -> dict[str, Any]:
    return {"model": Problem, "description": description, "content": {"application/problem+json": {}}}


PROBLEMS = {
    400: "Bad input, e.g. an LED the ring does not have",
    401: "API key missing or not valid",
    403: "The key's role does not allow this",
    404: "No such capture or file",
    409: "The rig cannot do this now (fault, busy, already finished)",
    413: "Request body too large",
    422: "Malformed request",
    429: "The capture queue is full",
    500: "Internal error",
    503: "The service is stopping, or its store cannot be read or written (storage_unavailable)",
    507: "Storage full (under store.min_free_bytes free, or no space left)",
}


def problems(*codes: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` entries for the given error codes."""
    return {code: problem_response(PROBLEMS[code]) for code in codes}


# A file download's 503 (``api.download_slots``): also when every slot stayed taken.
DOWNLOADS_BUSY = {503: {
    **problem_response("Every download slot stayed taken for api.download_wait_s (downloads_busy), the service "
                       "is stopping, or its store cannot be read (storage_unavailable)"),
    "headers": {"Retry-After": {"description": "Seconds until a slot is likely free (downloads_busy)",
                                "schema": {"type": "integer"}}},
}}
