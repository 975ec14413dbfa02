"""WS-BD operations over the capture service: the same jobs, store and hardware owner as REST.

Each operation answers a ``Result`` whose status carries the outcome. A WS-BD capture is
a capture job of the service: the operation returns once the frames are taken (so the
finger may leave), and a download answers ``preparingDownload`` until the reconstruction
is stored.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from appliance.api.wsbd import capture_ids, payloads
from appliance.api.wsbd.documents import BadValues, DocumentError, Resolution, Result, parse_configuration
from appliance.api.wsbd.parameters import FINGER_POSITIONS, OUTPUT_FORMATS, Configuration, Rejection, Sensor
from appliance.api.wsbd.sessions import Clock, SessionTable
from appliance.api.wsbd.status import Status
from appliance.errors import ApplianceError, NotFound, QueueFull, RigBusy, is_hardware_problem
from appliance.service.capture_service import CaptureService
from appliance.service.jobs import FINAL_STATES, CaptureRequest


POLL_S = 0.02
FRAMES_TAKEN = ("reconstructing", "storing")  # job stages after the last frame


class WsbdFacade:
    def __init__(self, service: CaptureService, *, clock: Clock = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self.service = service
        self.settings = service.config.wsbd
        self.clock = clock
        self.sleep = sleep
        self.sessions = SessionTable(
            inactivity_timeout_s=self.settings.inactivity_timeout_s,
            maximum_sessions=self.settings.maximum_sessions,
            drop_least_recently_used=self.settings.auto_drop_lru_sessions,
            lock_stealing_prevention_s=self.settings.lock_stealing_prevention_s,
            clock=clock,
        )
        self.sensor = Sensor(service.config, supports_exposure=service.camera.supports_exposure,
                             formats=OUTPUT_FORMATS)
        self.configuration = Configuration()
        self.initialized = False
        self._waiting_for: str | None = None  # the job a capture operation waits for
        self._cancel_requested = threading.Event()

    # -- sessions and the lock ---------------------------------------------------
    def register(self) -> Result:
        status, session_id = self.sessions.register()
        if status is not Status.SUCCESS:
            return Result(status, message=f"{self.settings.maximum_sessions} sessions are registered already")
        return Result(status, session_id=session_id)

    def unregister(self, session_id: str) -> Result:
        return Result(self.sessions.unregister(session_id))

    def lock(self, session_id: str) -> Result:
        return Result(self.sessions.lock(session_id))

    def steal_lock(self, session_id: str) -> Result:
        status = self.sessions.steal(session_id)
        if status is Status.FAILURE:
            return Result(status, message="the lock holder was active within the last "
                                          f"{self.settings.lock_stealing_prevention_s:g} s")
        return Result(status)

    def unlock(self, session_id: str) -> Result:
        return Result(self.sessions.unlock(session_id))

    def info(self) -> Result:
        return Result(Status.SUCCESS, metadata=self.sensor.info())

    # -- sensor operations: the lock holder's, one at a time ----------------------
    def _operation(self, session_id: str, run: Callable[[], Result]) -> Result:
        status = self.sessions.begin(session_id)
        if status is not Status.SUCCESS:
            return Result(status)
        try:
            return run()
        finally:
            self.sessions.end(session_id)

    def initialize(self, session_id: str) -> Result:
        return self._operation(session_id, self._initialize)

    def _initialize(self) -> Result:
        """Wait for the hardware owner to have the rig up, then check the LED link."""
        deadline = self.clock() + self.settings.initialization_timeout_s
        while self.service.rig_state in ("starting", "fault") and self.clock() < deadline:
            self.sleep(POLL_S)
        self.initialized = False
        state = self.service.rig_state
        if state == "starting":
            return Result(Status.SENSOR_TIMEOUT, message="the rig did not come up in time")
        if state == "fault":
            fault = self.service.fault or {}
            return Result(Status.SENSOR_FAILURE, message=f"rig fault: {fault.get('detail', 'unknown')}")
        if state == "stopped":
            return Result(Status.FAILURE, message="the service is stopping")
        link = self.service.status()["controller"].get("link", "up")
        if link != "up":
            return Result(Status.SENSOR_FAILURE, message=f"the LED controller's link is {link}")
        self.initialized = True
        return Result(Status.SUCCESS)

    def get_configuration(self, session_id: str) -> Result:
        return self._operation(session_id, self._get_configuration)

    def _get_configuration(self) -> Result:
        if not self.initialized:
            return Result(Status.INITIALIZATION_NEEDED)
        values = self.configuration.as_dictionary(self.service.config.rig.leds.count)
        if not self.configuration.complete:
            return Result(Status.CONFIGURATION_NEEDED, metadata=values, message="set submodality (the finger)")
        return Result(Status.SUCCESS, metadata=values)

    def set_configuration(self, session_id: str, body: bytes) -> Result:
        return self._operation(session_id, lambda: self._set_configuration(body))

    def _set_configuration(self, body: bytes) -> Result:
        if not self.initialized:
            return Result(Status.INITIALIZATION_NEEDED)
        try:
            proposed = parse_configuration(body)
        except BadValues as exc:
            return Result(Status.BAD_VALUE, bad_fields=exc.keys, message=str(exc))
        except DocumentError as exc:
            return Result(Status.FAILURE, message=str(exc))
        outcome = self.sensor.configure(self.configuration, proposed)
        if isinstance(outcome, Rejection):
            return Result(outcome.status, bad_fields=outcome.bad_fields, message=outcome.message)
        self.configuration = outcome
        return Result(Status.SUCCESS)

    def capture(self, session_id: str) -> Result:
        return self._operation(session_id, self._capture)

    def _capture(self) -> Result:
        if not self.initialized:
            return Result(Status.INITIALIZATION_NEEDED)
        configuration = self.configuration
        if not configuration.complete:
            return Result(Status.CONFIGURATION_NEEDED, message="set submodality (the finger) first")
        request = CaptureRequest(leds=list(configuration.leds) if configuration.leds else None,
                                 exposure_us=configuration.exposure_us,
                                 finger=FINGER_POSITIONS[configuration.submodality])
        self._cancel_requested.clear()
        try:
            job = self.service.submit(request)
        except QueueFull as exc:
            return Result(Status.SENSOR_BUSY, message=exc.detail)
        except RigBusy as exc:
            if self.service.rig_state == "fault":
                self.initialized = False
                return Result(Status.SENSOR_FAILURE, message=exc.detail)
            return Result(Status.SENSOR_BUSY, message=exc.detail)
        except ApplianceError as exc:
            return Result(Status.FAILURE, message=exc.detail)
        self._waiting_for = job.id
        try:
            record = self._wait_for_frames(job.id)
        finally:
            self._waiting_for = None
        return self._capture_outcome(record, configuration)

    def _wait_for_frames(self, job_id: str) -> dict[str, Any] | None:
        """The job's record once its frames are taken or it ended; None after the capture timeout."""
        deadline = self.clock() + self.settings.capture_timeout_s
        while True:
            record = self.service.job(job_id)
            if record["state"] in FINAL_STATES or record.get("stage") in FRAMES_TAKEN:
                return record
            if self.clock() >= deadline:
                self._cancel(job_id)
                return None
            self.sleep(POLL_S)

    def _capture_outcome(self, record: dict[str, Any] | None, configuration: Configuration) -> Result:
        if record is None:
            return Result(Status.SENSOR_TIMEOUT,
                          message=f"no frames within {self.settings.capture_timeout_s:g} s; the capture was cancelled")
        if record["state"] == "cancelled":
            return Result(Status.CANCELED)
        if record["state"] == "failed":
            error = record["error"] or {}
            problem = error.get("type", "internal_error")
            message = f"{error.get('title', 'failed')}: {error.get('detail', '')} ({problem})"
            if is_hardware_problem(problem):
                self.initialized = False
                if self._cancel_requested.is_set():
                    return Result(Status.CANCELED_WITH_SENSOR_FAILURE, message=message)
                status = Status.SENSOR_TIMEOUT if problem == "camera_timeout" else Status.SENSOR_FAILURE
                return Result(status, message=message)
            return Result(Status.FAILURE, message=message)
        ids = [capture_ids.to_uuid(record["id"], self.sensor.formats[name].code)
               for name in configuration.output_formats]
        return Result(Status.SUCCESS, capture_ids=ids)

    def cancel(self, session_id: str) -> Result:
        """Cancel the running capture, if any (the capture answers canceled); needs the lock."""
        status = self.sessions.holds_lock(session_id)
        if status is not Status.SUCCESS:
            return Result(status)
        job_id = self._waiting_for
        if job_id is not None:
            self._cancel_requested.set()
            self._cancel(job_id)
        return Result(Status.SUCCESS)

    def _cancel(self, job_id: str) -> None:
        try:
            self.service.cancel(job_id)
        except (RigBusy, NotFound):
            pass  # it ended meanwhile; the capture reports how

    # -- downloads: by capture id alone --------------------------------------------
    def _stored(self, capture_uuid: str) -> tuple[dict[str, Any], Any] | Result:
        named = capture_ids.from_uuid(capture_uuid)
        fmt = self.sensor.format_by_code(named[1]) if named else None
        if named is None or fmt is None:
            # Not echoed: the id is the client's text, and XML cannot carry every character.
            return Result(Status.INVALID_ID, message="no capture with this id")
        try:
            record = self.service.job(named[0])
        except NotFound:
            return Result(Status.INVALID_ID, message=f"no capture {capture_uuid} (deleted or expired?)")
        if record["state"] not in FINAL_STATES:
            return Result(Status.PREPARING_DOWNLOAD)
        if record["state"] != "succeeded":
            return Result(Status.FAILURE, message=f"capture {capture_uuid} {record['state']}; it has no data")
        return record, fmt

    def download_info(self, capture_uuid: str) -> Result:
        stored = self._stored(capture_uuid)
        if isinstance(stored, Result):
            return stored
        record, fmt = stored
        try:
            described = payloads.description(self.service.store, record["id"], fmt)
        except NotFound:
            return Result(Status.INVALID_ID, message=f"capture {capture_uuid} was deleted")
        return Result(Status.SUCCESS, metadata={**self._metadata(record, fmt), **described})

    def _metadata(self, record: dict[str, Any], fmt) -> dict[str, Any]:
        return payloads.metadata(record, fmt, pixel_pitch_mm=self.service.config.rig.pixel_pitch_mm)

    def download(self, capture_uuid: str) -> Result:
        stored = self._stored(capture_uuid)
        if isinstance(stored, Result):
            return stored
        record, fmt = stored
        try:
            body, extra = payloads.data(self.service.store, record["id"], fmt, self.service.config.interchange)
        except NotFound:
            return Result(Status.INVALID_ID, message=f"capture {capture_uuid} was deleted")
        return Result(Status.SUCCESS, metadata={**self._metadata(record, fmt), **extra}, sensor_data=body)

    def thumbnail(self, capture_uuid: str, max_size: str) -> Result:
        # ASCII digits only ("²" passes isdigit), and few of them (int() refuses 5000 digits).
        if not (max_size.isascii() and max_size.isdigit() and len(max_size) <= 6) or int(max_size) < 1:
            return Result(Status.BAD_VALUE, bad_fields=["maxSize"], message="maxSize is a positive number of pixels")
        stored = self._stored(capture_uuid)
        if isinstance(stored, Result):
            return stored
        record, fmt = stored
        if not fmt.thumbnail:
            return Result(Status.UNSUPPORTED, message=f"{fmt.name} is not an image; it has no thumbnail")
        try:
            body, extra = payloads.image(self.service.store, record["id"], fmt)
        except NotFound:
            return Result(Status.INVALID_ID, message=f"capture {capture_uuid} was deleted")
        small, scale = payloads.thumbnail(body, int(max_size))
        metadata = {**self._metadata(record, fmt), **extra, **payloads.size_of(small), "contentType": "image/png"}
        full = metadata["resolution"]
        metadata["resolution"] = Resolution(full.width * scale, full.height * scale, full.unit)
        return Result(Status.SUCCESS, metadata=metadata, sensor_data=small)
