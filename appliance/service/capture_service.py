"""The one owner of the hardware: runs captures one at a time on its own thread.

The REST layer submits jobs and reads their state; it never touches a device or runs a
numpy solve on the event loop.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import platform
import queue
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

from firmware_protocol.constants import WATCHDOG_TIMEOUT_MS

from appliance import __version__
from appliance.capture.led_selection import select_leds
from appliance.capture.sequencer import run_capture
from appliance.config import AppConfig
from appliance.errors import (
    ApplianceError,
    CalibrationUnusable,
    Cancelled,
    CancelTooLate,
    ExposureUnsupported,
    InterruptedByRestart,
    NotFound,
    QueueFull,
    QueueTimeout,
    RigBusy,
    is_hardware_problem,
)
from appliance.hardware.interfaces import Camera, LedController
from appliance.interchange import nbis_engine
from appliance.reconstruction.assess import assess
from appliance.reconstruction.inputs import (
    capture_data,
    check_calibration,
    installed_calibration,
    reconstruction_settings,
)
from appliance.reconstruction.run import write_result_folder
from appliance.service.events import EventBus
from appliance.service.jobs import FINAL_STATES, CaptureRequest, Job, JobStage, error_record, utc_now
from appliance.service.metrics import Counter, Gauge, Histogram, Registry, numeric_items
from appliance.service.pipeline_worker import PipelineWorker
from appliance.service.preview import PreviewLoop
from appliance.service.reopen import ReopenSchedule
from appliance.storage.calibration import CalibrationStore
from appliance.storage.capture_folder import write_capture_folder
from appliance.storage.store import CaptureStore, Retention, check_capture_id, new_capture_id

log = logging.getLogger(__name__)

# Finished jobs kept in memory for polling (every outcome is also stored).
RECENT_JOBS = 256
# Deleted ids remembered in case a store still under way completes after the delete.
DELETED_REMEMBERED = 256
# A 429's Retry-After before any capture has been timed, seconds.
DEFAULT_JOB_S = 5.0
# How often the idle hardware thread looks for a job or a preview client, seconds.
IDLE_POLL_S = 0.2
# How long the idle rig waits, taking no job, for the link's keeper to reconnect a lost
# controller before that is a fault: by then the firmware's watchdog has switched the
# LEDs off, and a glitch on the line has been reconnected.
LINK_GRACE_S = WATCHDOG_TIMEOUT_MS / 1000


# What SIGHUP may change in a running daemon: the devices, the bind address, the store's
# location and key, and the API's limits are fixed for its lifetime.
RELOADABLE = ("capture.", "pipeline.", "daemon.", "preview.", "placement.", "store.keep_captures", "store.max_bytes",
              "store.max_age_hours", "store.min_free_bytes")


def changed_keys(old: AppConfig, new: AppConfig) -> list[str]:
    """Dotted ``section.key`` names whose values differ."""
    before, after = old.model_dump(), new.model_dump()
    return sorted(
        f"{section}.{key}"
        for section in after
        for key in set(before[section]) | set(after[section])
        if before[section].get(key) != after[section].get(key)
    )


def retention_of(config: AppConfig) -> Retention:
    store = config.store
    return Retention(keep_captures=store.keep_captures, max_bytes=store.max_bytes,
                     max_age_hours=store.max_age_hours, min_free_bytes=store.min_free_bytes)


class CaptureService:
    def __init__(
        self,
        config: AppConfig,
        leds: LedController,
        camera: Camera,
        store: CaptureStore,
        calibration: CalibrationStore,
    ) -> None:
        self.config = config
        self.leds = leds
        self.camera = camera
        self.store = store
        self.calibration = calibration
        self.started_monotonic = time.monotonic()
        self.heartbeat_s = time.monotonic()
        self.probed = threading.Event()
        self.pipeline = PipelineWorker()
        self._next_retention_s = 0.0
        self._queue: queue.Queue[Job | None] = queue.Queue(maxsize=config.api.queue_size)
        self._jobs: dict[str, Job] = {}
        # Finished jobs' records the disk refused: answered from here until retention stores them.
        self._unstored: dict[str, dict[str, Any]] = {}
        # Jobs deleted while the service might still store them (oldest first, the last
        # DELETED_REMEMBERED): a store that completes after the delete removes them again.
        self._deleted: dict[str, None] = {}
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="hardware", daemon=True)
        self._stopping = threading.Event()
        self.events = EventBus()
        self.preview = PreviewLoop(config, self.events)
        self.fault: dict[str, Any] | None = None
        self._reopen = ReopenSchedule()
        self._rig_state = "starting"
        self.current: Job | None = None
        self.last_capture_timings_s: dict[str, float] = {}
        self.last_quality: dict[str, Any] | None = None
        self.last_job_s: float | None = None
        # Run with the captures' retention: records kept beside the captures (enrolments).
        self.retention_hooks: list[Callable[[], None]] = []
        self.metrics = Registry()
        self._build_metrics()
        self._recover_pending_jobs()
        self._calibration_key: object = None
        self.calibration_state: dict[str, Any] = {}
        self._refresh_calibration_state(force=True)

    def _build_metrics(self) -> None:
        m = self.metrics
        self.captures_total = m.add(Counter(
            "appliance_captures_total", "Captures by outcome (succeeded, failed, cancelled).", ("outcome",)))
        self.failures_total = m.add(Counter(
            "appliance_capture_failures_total", "Failed captures by problem type.", ("type",)))
        self.stage_seconds = m.add(Histogram(
            "appliance_stage_duration_seconds", "Duration of each stage of a capture.", ("stage",)))
        m.add(Gauge("appliance_controller_counter", "Numeric entries of the LED controller's status (errors).",
                    ("name",), lambda: numeric_items(self.leds.status())))
        m.add(Gauge("appliance_rig_state", "1 for the rig's current state.", ("state",),
                    lambda: {(self.rig_state,): 1.0}))
        m.add(Gauge("appliance_queue_waiting", "Captures waiting.", (), lambda: {(): float(self._queue.qsize())}))
        m.add(Gauge("appliance_store_bytes", "Bytes held by stored captures.", (),
                    lambda: {(): float(self.store.usage()["bytes"])}))
        m.add(Gauge("appliance_store_captures", "Stored captures.", (),
                    lambda: {(): float(self.store.usage()["captures"])}))

    def _recover_pending_jobs(self) -> None:
        """Store the outcome of every job an earlier daemon accepted but did not finish.

        A job that was queued or running then failed with ``interrupted_by_restart``; one
        already cancelled (or failed) keeps its outcome. Every 202 thus gets an answer.
        """
        for record in self.store.pending_records():
            if record["id"] in self.store.ids():  # stored just before the daemon died
                self.store.drop_pending(record["id"])
                continue
            if record.get("state") not in FINAL_STATES:
                error = InterruptedByRestart("the daemon stopped before this capture finished; capture again")
                record = {**record, "state": "failed", "finished": utc_now(), "error": error_record(error)}
            if not self._store_record(record):
                log.warning("could not store the outcome of interrupted capture %s; kept pending", record["id"])
                with contextlib.suppress(ApplianceError, OSError):
                    self.store.write_pending(record)  # so that the next start knows its outcome too
                continue
            log.info("capture %s was %s when the daemon stopped", record["id"], record["state"])

    def _store_record(self, record: dict[str, Any]) -> bool:
        """Store a finished job's record and drop its pending one. If the disk refuses, the
        record is kept in memory (``job`` and ``list_jobs`` answer from it) and retention
        tries again; False then."""
        capture_id = record["id"]
        try:
            self.store.save(capture_id, lambda folder: record)
        except (ApplianceError, OSError):
            with self._lock:
                if capture_id not in self._deleted:
                    self._unstored[capture_id] = record
            return False
        with self._lock:
            self._unstored.pop(capture_id, None)
            deleted = capture_id in self._deleted
        try:
            if deleted:  # deleted while it was being stored: it goes again
                with contextlib.suppress(NotFound):
                    self.store.delete(capture_id)
            self.store.drop_pending(capture_id)
        except ApplianceError as exc:  # a pending record left over is dropped at the next start
            log.warning("capture %s: %s", capture_id, exc.detail)
        return True
    @property
    def rig_state(self) -> str:
        return self._rig_state

    @rig_state.setter
    def rig_state(self, state: str) -> None:
        if state != self._rig_state:
            self._rig_state = state
            self.events.publish("rig", {"rig": state, "fault": self.fault})

    def _enter_fault(self, exc: ApplianceError) -> None:
        self.fault = {"type": exc.problem_type, "detail": exc.detail}
        self.rig_state = "fault"
        self.events.publish("fault", self.fault)

    # -- life -----------------------------------------------------------------
    def start(self) -> None:
        self._thread.start()

    def request_stop(self) -> None:
        """Refuse new captures, cancel waiting ones and the running one (at its next frame)."""
        self._stopping.set()
        with self._lock:
            jobs = list(self._jobs.values())
        for job in jobs:
            if job.state == "queued":
                job.state, job.finished = "cancelled", utc_now()
            job.cancel_event.set()
        try:
            self._queue.put_nowait(None)
        except queue.Full:
            pass  # the thread also watches _stopping

    def stop(self, timeout_s: float | None = None) -> bool:
        """Cancel every capture, switch LEDs off, release the devices.

        Returns False if the hardware thread was still busy after ``timeout_s``.
        """
        self.request_stop()
        self._thread.join(self.config.daemon.stop_timeout_s if timeout_s is None else timeout_s)
        return not self._thread.is_alive()

    def reload(self, config: AppConfig) -> list[str]:
        """Take what is safe to change while running; return the changed keys that need a restart."""
        changed = changed_keys(self.config, config)
        reloadable = [key for key in changed if key.startswith(RELOADABLE)]
        store = {key.split(".")[1]: getattr(config.store, key.split(".")[1]) for key in reloadable
                 if key.startswith("store.")}
        self.config = self.config.model_copy(update={
            "capture": config.capture, "pipeline": config.pipeline, "daemon": config.daemon,
            "preview": config.preview, "placement": config.placement,
            "store": self.config.store.model_copy(update=store),
        })
        self.store.retention = retention_of(self.config)
        self.preview.config = self.config
        self._next_retention_s = 0.0  # apply a tighter retention now, not in a minute
        return [key for key in changed if key not in reloadable]

    @property
    def hardware_alive(self) -> bool:
        """The hardware thread runs and is not stuck in one step (retrying counts as alive)."""
        stalled = time.monotonic() - self.heartbeat_s > self.config.daemon.hardware_stall_s
        return self._thread.is_alive() and not stalled

    def _open_hardware(self) -> bool:
        try:
            self._open_devices()
        except ApplianceError as exc:
            # Published once per fault, not at every retry while a controller stays unplugged.
            if self.fault != {"type": exc.problem_type, "detail": exc.detail}:
                self._enter_fault(exc)
            # Logged once per kind of fault: the OS words one vanished port differently from retry
            # to retry ("No such file", "Resource temporarily unavailable").
            repeated = self._reopen.failed(exc.problem_type, while_open=False)
            log.log(logging.DEBUG if repeated else logging.ERROR, "rig fault: %s; retrying", exc.detail)
            return False
        finally:
            self.probed.set()
        repeated = self._reopen.opened()
        if self.fault is not None:
            log.log(logging.DEBUG if repeated else logging.INFO, "rig recovered from %s", self.fault["type"])
        self.fault = None
        self.rig_state = "idle"
        return True

    def _open_devices(self) -> None:
        """Open the LEDs, then the camera; a failed camera leaves the LEDs closed, ready for a retry."""
        self.leds.open()
        try:
            self.camera.open()
        except BaseException:
            self._close_device(self.leds)
            raise

    def _close_hardware(self) -> None:
        """LEDs off and released (``close`` switches them off), camera released."""
        for device in (self.leds, self.camera):
            self._close_device(device)

    @staticmethod
    def _close_device(device: LedController | Camera) -> None:
        try:
            device.close()
        except ApplianceError as exc:
            log.warning("closing %s failed: %s", device.name, exc.detail)
        except Exception:
            log.exception("closing %s failed", device.name)

    def _retention_due(self) -> None:
        now = time.monotonic()
        if now >= self._next_retention_s:
            self._next_retention_s = now + self.config.daemon.retention_interval_s
            try:
                with self._lock:
                    unstored = list(self._unstored.values())
                for record in unstored:
                    self._store_record(record)
                self.store.apply_retention()
                for hook in self.retention_hooks:
                    hook()
            except (ApplianceError, OSError) as exc:  # the hardware thread must go on
                log.warning("retention failed: %s", getattr(exc, "detail", exc))

    def _run(self) -> None:
        self.pipeline.start()
        link_lost_s: float | None = None
        while not self._stopping.is_set():
            self.heartbeat_s = time.monotonic()
            self._expire_waiting()
            if self.rig_state != "idle":
                if not self._reopen.due():
                    self._stopping.wait(0.25)  # short steps: waiting jobs reach their deadline on time
                    continue
                if not self._open_hardware():
                    continue
            self._retention_due()
            self._refresh_calibration_state()
            # A controller whose link stays down while the rig idles is a fault, in /healthz
            # and status, within LINK_GRACE_S, not when the next capture fails on it.
            lost = self.leds.link_problem()
            if lost is None:
                link_lost_s = None
            else:
                link_lost_s = link_lost_s or time.monotonic()
                if time.monotonic() - link_lost_s <= LINK_GRACE_S:
                    self._stopping.wait(IDLE_POLL_S)  # jobs wait for the reconnection
                    continue
                link_lost_s = None
                self._hardware_failed(lost)
                continue
            try:
                job = self._queue.get(timeout=self.preview.wait_s() if self.preview.wanted else IDLE_POLL_S)
            except queue.Empty:
                self._preview_frame()
                continue
            if job is None or self._stopping.is_set():
                if job is not None:
                    self._finish_unstarted(job)
                break
            self.heartbeat_s = time.monotonic()
            self.preview.released()  # the capture switches every LED off first
            self._execute(job)
        self._close_hardware()
        self.pipeline.stop()
        while True:  # the jobs still waiting were cancelled by request_stop: store that
            try:
                job = self._queue.get_nowait()
            except queue.Empty:
                break
            if job is not None:
                self._finish_unstarted(job)
        self.rig_state = "stopped"
        log.info("hardware released: LEDs off, camera closed")

    def _preview_frame(self, *, auto_capture: bool = True) -> None:
        """One preview frame while a client watches (LEDs off once none does); an auto-capture
        once placement has held ready long enough, if ``auto_capture``."""
        try:
            if not self.preview.wanted:
                self.preview.darken(self.leds)
                return
            placement = self.preview.step(self.leds, self.camera)
            if auto_capture and self.preview.auto_capture_due(placement):
                self.preview.auto_armed = False
                job = self.submit(CaptureRequest(label="auto-capture"))
                self.events.publish("auto_capture", {"id": job.id})
        except ApplianceError as exc:
            if is_hardware_problem(exc.problem_type):
                log.warning("preview failed: %s", exc.detail)
                self._hardware_failed(exc)
            else:
                log.warning("preview: %s", exc.detail)
        except Exception:  # a bug must not kill the hardware thread
            log.exception("preview frame failed unexpectedly")

    def _preview_meanwhile(self) -> float:
        """While a capture is reconstructed: its frames are in, so the camera is free for the
        preview (a frame when one is due; no auto-capture before this one is stored).
        Returns the seconds until the next frame is due."""
        if self.rig_state == "fault":  # a preview frame failed: the devices are closed
            return IDLE_POLL_S
        if not self.preview.wanted or self.preview.wait_s() == 0:
            self._preview_frame(auto_capture=False)  # LEDs off once nobody watches
        return self.preview.wait_s() if self.preview.wanted else IDLE_POLL_S

    def _hardware_failed(self, exc: ApplianceError) -> None:
        """Close the devices after ``exc``, to be opened again as ``ReopenSchedule`` says."""
        self._close_hardware()
        self.preview.released()
        self._enter_fault(exc)
        repeated = self._reopen.failed(exc.problem_type, while_open=True)
        log.log(logging.DEBUG if repeated else logging.ERROR, "rig fault: %s; retrying", exc.detail)

    # -- calibration ----------------------------------------------------------
    def install_calibration(self, document: Any, gain_maps: dict[str, Any]) -> dict[str, Any]:
        """Install a calibration unless it would make captures with this rig fail."""
        installed = self.calibration.install(document, gain_maps,
                                             check=lambda record: check_calibration(record, self.config))
        self._refresh_calibration_state(force=True)
        return installed

    def remove_calibration(self) -> None:
        self.calibration.remove()
        self._refresh_calibration_state(force=True)

    def _refresh_calibration_state(self, force: bool = False) -> None:
        """Check the installed calibration again when another one is in place (installed
        here, or by ``appliance calibrate`` beside the running daemon); status shows it."""
        key = (self.calibration.version_key(), id(self.config))
        if key == self._calibration_key and not force:
            return
        self._calibration_key = key
        try:
            installed = self.calibration.current()["installed"]
        except ApplianceError:
            installed = None
        try:
            record = installed_calibration(self.config)
            state = {"healthy": True, "problem": None, "created_utc": record.created_utc if record else None}
        except CalibrationUnusable as exc:
            state = {"healthy": False, "problem": exc.detail, "created_utc": None}
        self.calibration_state = {"installed": installed, **state}

    # -- jobs -----------------------------------------------------------------
    def submit(self, request: CaptureRequest) -> Job:
        select_leds(request.leds, self.config.rig.leds)
        if request.exposure_us is not None and not self.camera.supports_exposure:
            raise ExposureUnsupported(f"camera {self.camera.name} has no exposure control")
        if self.rig_state == "fault":
            raise RigBusy(f"the rig has a fault: {self.fault['detail'] if self.fault else 'unknown'}")
        if self._stopping.is_set():
            raise RigBusy("the service is stopping")
        job = Job(id=new_capture_id(), request=request)
        if self._queue.full():
            raise self._queue_full()
        self.store.write_pending(job.to_record())  # durable before the 202: a restart answers for it
        with self._lock:
            try:
                self._queue.put_nowait(job)
            except queue.Full:
                self.store.drop_pending(job.id)
                raise self._queue_full() from None
            self._jobs[job.id] = job
            self._forget_old_jobs()
        self._publish(job)
        return job

    def _queue_full(self) -> QueueFull:
        return QueueFull(f"{self._queue.maxsize} captures are waiting already; try again shortly",
                         retry_after_s=self._retry_after_s())

    def _retry_after_s(self) -> int:
        """Whole seconds until the queue has likely moved: one job's typical duration."""
        return max(1, math.ceil(self.last_job_s or DEFAULT_JOB_S))

    def _publish(self, job: Job) -> None:
        self.events.publish("job", job.to_record())

    def _set_stage(self, job: Job, stage: JobStage) -> None:
        job.stage = stage
        self._publish(job)

    def _keep_pending(self, job: Job) -> None:
        """Record the job's new state; if the disk refuses, the job goes on (its outcome is
        stored at the end, or a restart reports it interrupted)."""
        try:
            self.store.write_pending(job.to_record())
        except (ApplianceError, OSError):
            log.warning("could not record that capture %s is %s", job.id, job.state)

    def _forget_old_jobs(self) -> None:
        finished = [j for j in self._jobs.values() if j.state in FINAL_STATES]
        for job in finished[: max(0, len(finished) - RECENT_JOBS)]:
            del self._jobs[job.id]

    def job(self, capture_id: str) -> dict[str, Any]:
        check_capture_id(capture_id)
        with self._lock:
            job = self._jobs.get(capture_id)
        if job is not None:
            return job.to_record()
        return self._stored_record(capture_id)

    def _stored_record(self, capture_id: str) -> dict[str, Any]:
        """A job's record from the store, or from memory when the disk refused it."""
        try:
            return self.store.record(capture_id)
        except NotFound:
            with self._lock:
                record = self._unstored.get(capture_id)
            if record is None:
                raise
            return record

    def list_jobs(self, *, limit: int, before: str | None) -> tuple[list[dict[str, Any]], str | None]:
        """A page of jobs, newest first: those in memory and those stored, ids below ``before``.

        Returns the page and the cursor of the next page (None on the last).
        """
        with self._lock:
            in_memory = {job.id: job for job in self._jobs.values()}
            unstored = set(self._unstored)
        ids = sorted(set(in_memory) | set(self.store.ids()) | unstored, reverse=True)
        if before is not None:
            ids = [i for i in ids if i < before]
        page = []
        for capture_id in ids:
            if len(page) == limit:
                return page, page[-1]["id"]
            job = in_memory.get(capture_id)
            try:
                page.append(job.to_record() if job is not None else self._stored_record(capture_id))
            except NotFound:
                continue  # deleted while we listed
        return page, None

    def delete(self, capture_id: str) -> None:
        """Forget a finished job and remove every stored file of it."""
        check_capture_id(capture_id)
        with self._lock:
            job = self._jobs.get(capture_id)
            if job is not None and job.state not in FINAL_STATES:
                raise RigBusy(f"capture {capture_id} is {job.state}; cancel it first")
            self._jobs.pop(capture_id, None)
            unstored = self._unstored.pop(capture_id, None)
            if job is not None:
                job.deleted = True  # one cancelled while queued is still on the queue
            if job is not None or unstored is not None:
                self._deleted[capture_id] = None
                while len(self._deleted) > DELETED_REMEMBERED:
                    del self._deleted[next(iter(self._deleted))]
        self.store.drop_pending(capture_id)
        try:
            self.store.delete(capture_id)
        except NotFound:
            if job is None and unstored is None:
                raise

    def cancel(self, capture_id: str) -> dict[str, Any]:
        """Cancel a waiting job at once, a running one at its next frame or during reconstruction.

        Raises ``CancelTooLate`` once the job is storing its results: it will succeed, and an
        answer saying it was cancelled would be false.
        """
        check_capture_id(capture_id)
        with self._lock:
            job = self._jobs.get(capture_id)
            if job is None or job.state in FINAL_STATES:
                state = job.state if job else self._stored_record(capture_id)["state"]  # NotFound for unknown ids
                raise RigBusy(f"capture {capture_id} is {state}; it cannot be cancelled")
            if job.state == "queued":
                job.state, job.finished = "cancelled", utc_now()
                self.captures_total.inc("cancelled")
                self._keep_pending(job)  # stored for good when the hardware thread takes it off the queue
            if job.stage == "storing":
                raise CancelTooLate(f"capture {capture_id} is being stored; it can no longer be cancelled")
            job.cancel_event.set()
        if job.state == "cancelled":
            self._publish(job)
        return job.to_record()

    @contextlib.contextmanager
    def _exposure(self, exposure_us: float | None) -> Iterator[float | None]:
        """The camera at ``exposure_us`` (None: as configured) inside; the configured exposure after.

        Yields the exposure the camera uses. If restoring fails after the capture failed,
        that is logged: the capture's own error is the one to report.
        """
        if exposure_us is None:
            yield None
            return
        used = self.camera.set_exposure_us(exposure_us)
        try:
            yield used
        except BaseException:
            try:
                self._restore_exposure()
            except Exception:
                log.exception("could not restore the configured exposure of camera %s", self.camera.name)
            raise
        self._restore_exposure()

    def _restore_exposure(self) -> None:
        configured = getattr(self.config.camera, "exposure_us", None)
        if configured is not None:
            self.camera.set_exposure_us(configured)

    def _expire_waiting(self) -> None:
        """Fail the queued jobs that waited longer than ``capture.queue_timeout_s``: with the
        rig's fault if it has one (a rig that never came up), else ``queue_timeout``."""
        limit_s = self.config.capture.queue_timeout_s
        now_s = time.monotonic()
        with self._lock:
            expired = [job for job in self._jobs.values()
                       if job.state == "queued" and now_s - job.queued_monotonic_s > limit_s]
            for job in expired:
                job.state, job.finished = "failed", utc_now()
                job.error = self._waiting_error(limit_s)
        for job in expired:
            log.warning("capture %s failed: %s", job.id, job.error["detail"])
            self.failures_total.inc(job.error["type"])
            self.captures_total.inc("failed")
            self._store_outcome(job)
            self._publish(job)

    def _waiting_error(self, limit_s: float) -> dict[str, str]:
        waited = f"the capture waited {limit_s:g} s (capture.queue_timeout_s)"
        if self.fault is None:
            return error_record(QueueTimeout(f"{waited} without reaching the rig"))
        return {"type": self.fault["type"], "title": "The rig had a fault while the capture waited",
                "detail": f"{waited} while the rig had a fault: {self.fault['detail']}"}

    def _finish_unstarted(self, job: Job) -> None:
        """A job taken off the queue that will not run: one cancelled while waiting or at
        shutdown is stored now (one that expired was stored when it did)."""
        with self._lock:
            if job.state == "queued":
                job.state, job.finished = "cancelled", utc_now()
        if job.state == "cancelled" and not job.deleted:
            self._store_outcome(job)

    def _execute(self, job: Job) -> None:
        with self._lock:  # cancel and the queue deadline change waiting jobs from other threads
            waiting = job.state == "queued"
            if waiting:
                job.state, job.started = "running", utc_now()
        if not waiting:
            self._finish_unstarted(job)
            return
        self.current = job
        self._keep_pending(job)
        self.rig_state = "capturing"
        led_numbers = select_leds(job.request.leds, self.config.rig.leds)
        job.frames = len(led_numbers) + 2
        self._set_stage(job, "capturing")
        started = time.perf_counter()

        def on_frame(frame: int, frames: int) -> None:
            # Each frame is progress: a capture of long exposures outlasts hardware_stall_s
            # as a whole, and must not be taken for a stuck thread (and killed by systemd).
            self.heartbeat_s = time.monotonic()
            job.frame, job.frames = frame, frames
            self._publish(job)

        try:
            calibration = installed_calibration(self.config)  # unusable: fail before the LEDs flash
            with self._exposure(job.request.exposure_us) as exposure_us:
                if exposure_us is not None:
                    job.figures["exposure_us"] = exposure_us
                captured = run_capture(
                    self.leds, self.camera, led_numbers=led_numbers,
                    led_positions_mm=self.config.rig.leds.positions_mm(), settings=self.config.capture,
                    cancel=job.cancel_event, on_frame=on_frame,
                )
            job.timings_s["capture"] = captured.timings_s["total"]
            self.last_capture_timings_s = captured.timings_s
            self.rig_state = "processing"
            self._set_stage(job, "reconstructing")
            data = capture_data(captured, self.config, calibration)
            settings = reconstruction_settings(self.config.pipeline)
            result = self.pipeline.run(data, settings, cancel=job.cancel_event, meanwhile=self._preview_meanwhile)
            job.timings_s.update({f"pipeline_{k}": v for k, v in result.timings_s.items()})
            job.figures.update(result.figures)
            data.metadata.update(finger=job.request.finger, subject=job.request.subject)
            job.quality = assess(result, data, self.config.quality)
            self.last_quality = {"capture": job.id, "finger": job.request.finger, **job.quality}
            with self._lock:  # a cancel either lands before this or is refused as too late
                if job.cancel_event.is_set():
                    raise Cancelled("capture cancelled")
                job.stage = "storing"
            self._publish(job)

            def write(folder):
                (folder / "capture").mkdir()
                extra = {**data.metadata, "label": job.request.label, "created": job.created}
                write_capture_folder(folder / "capture", data, extra=extra)
                (folder / "results").mkdir()
                write_result_folder(folder / "results", data, result, settings, quality=lambda: job.quality)
                job.timings_s["total"] = time.perf_counter() - started
                # The stored record says succeeded; the job says so only once the folder is in place.
                return {**job.to_record(), "state": "succeeded", "finished": utc_now()}

            record = self.store.save(job.id, write)
            job.state, job.finished = "succeeded", record["finished"]
            if not self.calibration_state["healthy"]:  # mended in place since a capture found it unusable
                self._refresh_calibration_state(force=True)
            self.store.drop_pending(job.id)
        except Cancelled:
            job.state, job.finished = "cancelled", utc_now()
        except ApplianceError as exc:
            log.warning("capture %s failed: %s", job.id, exc.detail)
            if is_hardware_problem(exc.problem_type):
                # The rig is in fault before anyone sees the job fail: a client that asks
                # at once (WS-BD's initialize after a sensorFailure) is told of the fault,
                # not of a link caught closing.
                self._hardware_failed(exc)
            if isinstance(exc, CalibrationUnusable):
                # Found only now (a gain map damaged in place changes no version): the
                # status says so from here on, until a capture or another calibration
                # shows it usable again.
                self.calibration_state = {**self.calibration_state, "healthy": False, "problem": exc.detail}
            job.state, job.finished = "failed", utc_now()
            job.error = error_record(exc)
            self.failures_total.inc(exc.problem_type)
        except Exception as exc:  # a bug must not kill the hardware thread
            log.exception("capture %s failed unexpectedly", job.id)
            job.state, job.finished = "failed", utc_now()
            job.error = {"type": "internal_error", "title": "Internal error", "detail": str(exc)}
            self.failures_total.inc("internal_error")
        finally:
            job.timings_s.setdefault("total", time.perf_counter() - started)
            if job.state in ("failed", "cancelled"):
                self._store_outcome(job)
            self.captures_total.inc(job.state)
            for stage, seconds in job.timings_s.items():
                self.stage_seconds.observe(seconds, stage)
            self.last_job_s = job.timings_s["total"]
            self.current = None
            if self.rig_state in ("capturing", "processing"):
                self.rig_state = "idle"
            self._publish(job)

    def _store_outcome(self, job: Job) -> None:
        """Keep a failed or cancelled job's record (no frames) so a kiosk polling after a
        restart still learns why; it lists, expires and deletes like any capture."""
        if self._store_record(job.to_record()) or job.deleted:
            return
        # Typically storage_full: the small pending record may still fit, and a restart
        # stores it once there is room.
        log.warning("could not store the record of %s capture %s", job.state, job.id)
        self._keep_pending(job)
        with self._lock:
            deleted = job.deleted
        if deleted:  # deleted while the record was written: nor is it pending
            with contextlib.suppress(ApplianceError):
                self.store.drop_pending(job.id)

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
            "quality": {
                "nfiq2_available": nbis_engine.AVAILABLE,
                "nfiq2_unavailable_reason": nbis_engine.UNAVAILABLE_REASON,
                "last_capture": self.last_quality,
            },
            "calibration_age_s": self.calibration.age_s(),
            "calibration": self.calibration_state,
            "store": {
                **self.store.usage(),
                "encrypted": self.store.cipher is not None,
                "removed_leftovers": self.store.removed_leftovers,
                "retention": dataclasses.asdict(self.store.retention),
            },
            "versions": {"appliance": __version__, "python": platform.python_version(), **self._device_versions()},
            "uptime_s": round(time.monotonic() - self.started_monotonic, 3),
        }

    def _device_versions(self) -> dict[str, str]:
        firmware = self.leds.info().get("firmware")
        return {"controller_firmware": str(firmware)} if firmware is not None else {}
