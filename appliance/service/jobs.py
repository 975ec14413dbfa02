"""Capture jobs: what was asked, where it stands, how it ended."""

from __future__ import annotations

import dataclasses
import datetime as dt
import threading
import time
from typing import Any, Literal

from appliance.errors import ApplianceError

JobState = Literal["queued", "running", "succeeded", "failed", "cancelled"]
FINAL_STATES: tuple[JobState, ...] = ("succeeded", "failed", "cancelled")
# What a running job is doing; once it is storing, a cancel can no longer take effect.
JobStage = Literal["capturing", "reconstructing", "storing"]


def error_record(exc: ApplianceError) -> dict[str, str]:
    """How a job's record names the error that ended it."""
    return {"type": exc.problem_type, "title": exc.title, "detail": exc.detail}


def utc_now() -> str:
    return dt.datetime.now(dt.timezone.utc).isoformat(timespec="milliseconds")


@dataclasses.dataclass
class CaptureRequest:
    leds: list[int] | None = None  # 1-based; None means every LED of the ring
    label: str | None = None
    exposure_us: float | None = None  # None keeps the configured exposure
    finger: int = 0  # ISO/IEC 19794 and ANSI/NIST-ITL finger position; 0 unknown
    subject: str | None = None  # the kiosk's opaque reference; stored and written, never logged
    enrolment: str | None = None  # the enrolment this capture is an attempt of


@dataclasses.dataclass
class Job:
    id: str
    request: CaptureRequest
    state: JobState = "queued"
    created: str = dataclasses.field(default_factory=utc_now)
    started: str | None = None
    finished: str | None = None
    timings_s: dict[str, float] = dataclasses.field(default_factory=dict)
    error: dict[str, Any] | None = None
    figures: dict[str, Any] = dataclasses.field(default_factory=dict)
    quality: dict[str, Any] | None = None  # NFIQ 2 and the verdict, once reconstructed
    stage: JobStage | None = None
    # Frames taken of the capture's total (ambient, one per LED, ambient again).
    frame: int = 0
    frames: int = 0
    cancel_event: threading.Event = dataclasses.field(default_factory=threading.Event, repr=False)
    queued_monotonic_s: float = dataclasses.field(default_factory=time.monotonic, repr=False)
    # Deleted while still queued (cancelled first): taken off the queue, it must not be stored.
    deleted: bool = dataclasses.field(default=False, repr=False)

    def to_record(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "state": self.state,
            "label": self.request.label,
            "leds": self.request.leds,
            "exposure_us": self.request.exposure_us,
            "finger": self.request.finger,
            "subject": self.request.subject,
            "enrolment": self.request.enrolment,
            "created": self.created,
            "started": self.started,
            "finished": self.finished,
            "timings_s": self.timings_s,
            "error": self.error,
            "figures": self.figures,
            "quality": self.quality,
            "stage": self.stage,
            "progress": self.progress(),
        }

    def progress(self) -> dict[str, Any]:
        """``fraction`` of the whole job done (the frames count for the first half), and the frames
        taken of the capture's total; a finished job keeps the stage and figures it ended at."""
        if self.state == "succeeded":
            fraction = 1.0
        elif self.stage in (None, "capturing"):
            fraction = 0.5 * self.frame / max(self.frames, 1)
        else:
            fraction = {"reconstructing": 0.5, "storing": 0.9}[self.stage]
        return {"fraction": fraction, "frame": self.frame, "frames": self.frames}
