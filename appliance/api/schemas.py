"""Request and response bodies of the REST API, as they appear in the OpenAPI schema."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field


class CaptureBody(BaseModel):
    model_config = ConfigDict(extra="forbid")

    leds: list[int] | None = Field(
        None, min_length=3, max_length=32, description="LEDs to use, numbered from 1; default all."
    )
    label: str | None = Field(None, max_length=200, description="Free text stored with the capture.")


class Problem(BaseModel):
    """RFC 9457 problem details."""

    type: str
    title: str
    status: int
    detail: str


class CaptureJob(BaseModel):
    id: str
    state: Literal["queued", "running", "succeeded", "failed", "cancelled"]
    label: str | None = None
    leds: list[int] | None = None
    created: str
    started: str | None = None
    finished: str | None = None
    timings_s: dict[str, float] = {}
    error: dict[str, Any] | None = None
    figures: dict[str, Any] = {}
    url: str


class Status(BaseModel):
    rig: str
    fault: dict[str, Any] | None
    queue: dict[str, int]
    current_capture: str | None
    backends: dict[str, str]
    controller: dict[str, Any]
    camera: dict[str, Any]
    last_capture_timings_s: dict[str, float]
    store: dict[str, Any]
    version: str
    uptime_s: float


PROBLEM_RESPONSE = {"model": Problem, "content": {"application/problem+json": {}}}
