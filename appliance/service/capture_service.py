"""The one owner of the hardware: runs captures one at a time on its own thread.

The REST layer submits jobs and reads their state; it never touches a device or runs a
numpy solve on the event loop.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from typing import Any

from appliance import __version__
from appliance.capture.sequencer import run_capture
from appliance.config import AppConfig
from appliance.errors import ApplianceError, BadInput, Cancelled, QueueFull, RigBusy
from appliance.hardware.interfaces import Camera, LedController
from appliance.processing import (
    capture_data,
    installed_calibration,
    reconstruction_settings,
    run_pipeline,
    write_result_folder,
)
from appliance.service.jobs import FINAL_STATES, CaptureRequest, Job, utc_now
from appliance.storage.capture_folder import write_capture_folder
from appliance.storage.store import CaptureStore, new_capture_id

log = logging.getLogger(__name__)

# Finished jobs kept in memory for polling (failed ones are not stored on disk).
RECENT_JOBS = 256


class CaptureService:
    def __init__(self, config: AppConfig, leds: LedController, camera: Camera, store: CaptureStore) -> None:
        self.config = config
        self.leds = leds
        self.camera = camera
        self.store = store
        self.started_monotonic = time.monotonic()
        self._queue: queue.Queue[Job | None] = queue.Queue(maxsize=config.api.queue_size)
        self._jobs: dict[str, Job] = {}
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="hardware", daemon=True)
        self._stopping = threading.Event()
        self.rig_state = "starting"
        self.fault: dict[str, Any] | None = None
        self.current: Job | None = None
        self.last_capture_timings_s: dict[str, float] = {}

    # -- life -----------------------------------------------------------------
    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout_s: float = 10.0) -> None:
        """Cancel the running capture, switch LEDs off, release the devices."""
        self._stopping.set()
        current = self.current
        if current is not None:
            current.cancel_event.set()
        try:
            self._queue.put_nowait(None)
        except queue.Full:
            pass
        self._thread.join(timeout_s)

    @property
    def hardware_alive(self) -> bool:
        return self._thread.is_alive()

    def _open_hardware(self) -> bool:
        try:
            self.leds.open()
            self.camera.open()
        except ApplianceError as exc:
            self.rig_state = "fault"
            self.fault = {"type": exc.problem_type, "detail": exc.detail}
            log.error("rig fault: %s", exc.detail)
            return False
        self.rig_state, self.fault = "idle", None
        return True

    def _close_hardware(self) -> None:
        for device in (self.leds, self.camera):
            try:
                device.close()
            except Exception:
                log.exception("closing %s failed", device.name)

    def _run(self) -> None:
        retry_s = 1.0
        while not self._stopping.is_set():
            if self.rig_state != "idle" and not self._open_hardware():
                self._stopping.wait(retry_s)
                retry_s = min(retry_s * 2, 30.0)
                continue
            retry_s = 1.0
            try:
                job = self._queue.get(timeout=0.5)
            except queue.Empty:
                continue
            if job is None:
                break
            self._execute(job)
        self._close_hardware()
        self.rig_state = "stopped"

    # -- jobs -----------------------------------------------------------------
    def submit(self, request: CaptureRequest) -> Job:
        count = self.leds.led_count
        if request.leds is not None:
            wrong = [n for n in request.leds if not 1 <= n <= count]
            if wrong:
                raise BadInput(f"LED {wrong[0]} does not exist; the ring has LEDs 1 to {count}")
            if len(set(request.leds)) < 3:
                raise BadInput("a capture needs at least 3 distinct LEDs")
        if self.rig_state == "fault":
            raise RigBusy(f"the rig has a fault: {self.fault['detail'] if self.fault else 'unknown'}")
        if self._stopping.is_set():
            raise RigBusy("the service is stopping")
        job = Job(id=new_capture_id(), request=request)
        with self._lock:
            try:
                self._queue.put_nowait(job)
            except queue.Full:
                raise QueueFull(f"{self._queue.maxsize} captures are waiting already; try again shortly") from None
            self._jobs[job.id] = job
            self._forget_old_jobs()
        return job

    def _forget_old_jobs(self) -> None:
        finished = [j for j in self._jobs.values() if j.state in FINAL_STATES]
        for job in finished[: max(0, len(finished) - RECENT_JOBS)]:
            del self._jobs[job.id]

    def job(self, capture_id: str) -> dict[str, Any]:
        with self._lock:
            job = self._jobs.get(capture_id)
        if job is not None:
            return job.to_record()
        return self.store.record(capture_id)

    def cancel(self, capture_id: str) -> dict[str, Any]:
        with self._lock:
            job = self._jobs.get(capture_id)
        if job is None:
            self.store.path(capture_id)  # NotFound for unknown ids
            raise RigBusy(f"capture {capture_id} has finished; it cannot be cancelled")
        if job.state == "queued":
            job.state, job.finished = "cancelled", utc_now()
        elif job.state == "running":
            job.cancel_event.set()
        return job.to_record()

    def _execute(self, job: Job) -> None:
        if job.state == "cancelled":
            return
        self.current = job
        job.state, job.started = "running", utc_now()
        self.rig_state = "capturing"
        led_numbers = job.request.leds or list(range(1, self.leds.led_count + 1))
        started = time.perf_counter()
        try:
            captured = run_capture(
                self.leds,
                self.camera,
                led_numbers=led_numbers,
                led_positions_mm=self.config.rig.leds.positions_mm(),
                settings=self.config.capture,
                cancel=job.cancel_event,
            )
            job.timings_s["capture"] = captured.timings_s["total"]
            self.last_capture_timings_s = captured.timings_s
            self.rig_state = "processing"
            data = capture_data(captured, self.config, installed_calibration(self.config))
            settings = reconstruction_settings(self.config.pipeline)
            result = run_pipeline(data, settings)
            job.timings_s.update({f"pipeline_{k}": v for k, v in result.timings_s.items()})
            job.figures = result.figures
            if job.cancel_event.is_set():
                raise Cancelled("capture cancelled")

            def write(folder):
                (folder / "capture").mkdir()
                extra = {**data.metadata, "label": job.request.label, "created": job.created}
                write_capture_folder(folder / "capture", data, extra=extra)
                (folder / "results").mkdir()
                write_result_folder(folder / "results", data, result, settings)
                job.timings_s["total"] = time.perf_counter() - started
                # The stored record says succeeded; the job says so only once the folder is in place.
                return {**job.to_record(), "state": "succeeded", "finished": utc_now()}

            record = self.store.save(job.id, write)
            job.state, job.finished = "succeeded", record["finished"]
        except Cancelled:
            job.state, job.finished = "cancelled", utc_now()
        except ApplianceError as exc:
            job.state, job.finished = "failed", utc_now()
            job.error = {"type": exc.problem_type, "title": exc.title, "detail": exc.detail}
            log.warning("capture %s failed: %s", job.id, exc.detail)
            if exc.problem_type.startswith(("controller_", "camera_", "hardware_")):
                self._close_hardware()
                self.rig_state = "fault"
                self.fault = {"type": exc.problem_type, "detail": exc.detail}
        except Exception as exc:  # a bug must not kill the hardware thread
            log.exception("capture %s failed unexpectedly", job.id)
            job.state, job.finished = "failed", utc_now()
            job.error = {"type": "internal_error", "title": "Internal error", "detail": str(exc)}
        finally:
            job.timings_s.setdefault("total", time.perf_counter() - started)
            self.current = None
            if self.rig_state in ("capturing", "processing"):
                self.rig_state = "idle"

    def status(self) -> dict[str, Any]:
        return {
            "rig": self.rig_state,
            "fault": self.fault,
            "queue": {"waiting": self._queue.qsize(), "capacity": self._queue.maxsize},
            "current_capture": self.current.id if self.current else None,
            "backends": {"leds": self.config.leds.backend, "camera": self.config.camera.backend},
            "controller": {**self.leds.info(), **self.leds.status()},
            "camera": self.camera.info(),
            "last_capture_timings_s": self.last_capture_timings_s,
            "store": {"captures": len(self.store.ids())},
            "version": __version__,
            "uptime_s": round(time.monotonic() - self.started_monotonic, 3),
        }
