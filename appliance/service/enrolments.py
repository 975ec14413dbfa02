"""Enrolments: one accepted print per finger of a subject, gathered over several captures.

An enrolment lists the fingers to collect and how many attempts each may take. Each
attempt is an ordinary capture (finger and subject set) queued on the capture service;
its verdict decides whether the finger is done or must be repeated. The enrolment keeps,
per finger, the best attempt: an accepted one, else the highest NFIQ 2. It is complete
once every finger is accepted or out of attempts; then it yields one ANSI/NIST-ITL
transaction with the best print of each finger.

The record stores the attempts' outcomes as they become known (a capture's own record may
expire first); everything else (next finger, progress) is derived from it.
"""

from __future__ import annotations

import logging
import threading
from typing import Any

from appliance.errors import ApplianceError, NotFound, RigBusy, is_hardware_problem
from appliance.interchange.fingers import finger_name
from appliance.service.capture_service import CaptureService
from appliance.service.jobs import FINAL_STATES, CaptureRequest, utc_now
from appliance.storage.enrolments import ENROLMENTS_FOLDER, EnrolmentStore
from appliance.storage.interchange_files import read_print, transaction_bytes
from appliance.storage.store import capture_time, new_capture_id

log = logging.getLogger(__name__)

RECORD_FORMAT = "fingerprint-enrolment"


def _outcome(job: dict[str, Any]) -> dict[str, Any]:
    """What an enrolment keeps of a finished attempt."""
    quality = job.get("quality") or {}
    if job["state"] != "succeeded":
        error = job.get("error") or {}
        reason = {"code": error.get("type", job["state"]), "detail": error.get("detail", f"capture {job['state']}")}
        return {"state": job["state"], "verdict": "retry", "nfiq2": None, "reasons": [reason]}
    return {"state": "succeeded", "verdict": quality.get("verdict", "retry"), "nfiq2": quality.get("nfiq2"),
            "usable_area_mm2": quality.get("usable_area_mm2"), "reasons": quality.get("reasons", [])}


# Failures that say nothing of the finger's presentation: the appliance lost the attempt
# (a restart, a crashed or failing pipeline, a full or missing store, a late queue, a
# capture whose record vanished before it ended) or its rig failed (any hardware problem,
# ``is_hardware_problem``, an LED that did not light or lit out of step).
APPLIANCE_FAILURES = frozenset({
    "interrupted_by_restart", "pipeline_crashed", "internal_error", "storage_full", "storage_unavailable",
    "queue_timeout", "calibration_unusable", "capture_lost", "frame_not_lit", "frame_from_wrong_led",
})


def _failed_by_the_appliance(attempt: dict[str, Any]) -> bool:
    codes = [reason["code"] for reason in attempt.get("reasons") or []]
    return attempt["state"] == "failed" and any(code in APPLIANCE_FAILURES or is_hardware_problem(code)
                                                for code in codes)


def _rank(attempt: dict[str, Any]) -> tuple:
    """Sort key of a finger's attempts, best last: stored prints, accepted, NFIQ 2, print area."""
    return (attempt["state"] == "succeeded", attempt["verdict"] == "accept",
            attempt["nfiq2"] if attempt["nfiq2"] is not None else -1, attempt.get("usable_area_mm2") or 0.0)


class EnrolmentService:
    def __init__(self, captures: CaptureService) -> None:
        self.captures = captures
        self.store = EnrolmentStore(captures.store.root / ENROLMENTS_FOLDER, cipher=captures.store.cipher)
        self._lock = threading.Lock()
        captures.retention_hooks.append(self.expire)

    # -- records ------------------------------------------------------------
    def create(self, *, subject: str, fingers: list[int], attempts: int) -> dict[str, Any]:
        self.expire()
        record = {
            "format": RECORD_FORMAT, "version": 1, "id": new_capture_id(), "created": utc_now(),
            "subject": subject, "fingers": fingers, "attempts": attempts, "captures": [],
        }
        self.store.save(record)
        return self.view(record)

    def get(self, enrolment_id: str) -> dict[str, Any]:
        self.expire()
        with self._lock:
            return self.view(self._refreshed(enrolment_id))

    def delete(self, enrolment_id: str) -> None:
        """Remove the enrolment and every capture taken for it; ``RigBusy``, with nothing
        removed, while one of them is still waiting or running."""
        with self._lock:
            record = self.store.load(enrolment_id)
            for attempt in record["captures"]:
                try:
                    state = self.captures.job(attempt["capture"])["state"]
                except NotFound:
                    continue
                if state not in FINAL_STATES:
                    raise RigBusy(f"capture {attempt['capture']} of enrolment {enrolment_id} is {state}; "
                                  "cancel it first")
            for attempt in record["captures"]:
                try:
                    self.captures.delete(attempt["capture"])
                except NotFound:
                    pass  # expired or deleted already
            self.store.delete(enrolment_id)

    def expire(self) -> None:
        """Delete the enrolments (and their captures) older than the captures' ``max_age_hours``."""
        for enrolment_id in self.store.expired(self.captures.config.store.max_age_hours):
            try:
                self.delete(enrolment_id)
                log.info("retention removed enrolment %s", enrolment_id)
            except RigBusy as exc:  # an attempt still waiting or running: the next round
                log.info("retention keeps enrolment %s for now: %s", enrolment_id, exc.detail)
            except (NotFound, ApplianceError, OSError):
                log.exception("retention could not remove enrolment %s", enrolment_id)

    def _refreshed(self, enrolment_id: str) -> dict[str, Any]:
        """The record, with the outcome of attempts that finished since it was last read."""
        record = self.store.load(enrolment_id)
        changed = False
        for attempt in record["captures"]:
            # A succeeded attempt is looked for too: its capture may have been deleted or
            # expired since, and its print with it.
            if attempt["state"] in FINAL_STATES and attempt["state"] != "succeeded" or attempt["state"] == "lost":
                continue
            try:
                job = self.captures.job(attempt["capture"])
            except NotFound:
                # A print that was made and is gone is "lost" (it counts); an attempt whose
                # record vanished before it ended failed through no fault of the finger.
                attempt.update(state="lost" if attempt["state"] == "succeeded" else "failed", verdict="retry",
                               nfiq2=None, reasons=[{"code": "capture_lost", "detail": "the capture is no longer stored"}])
                changed = True
                continue
            if attempt["state"] in FINAL_STATES:
                continue
            if job["state"] in FINAL_STATES:
                attempt.update(_outcome(job))
                changed = True
            elif job["state"] != attempt["state"]:
                attempt["state"] = job["state"]
        if changed:
            self.store.save(record)
        return record

    # -- progress -----------------------------------------------------------
    @staticmethod
    def _counted(attempts: list[dict[str, Any]]) -> list[dict[str, Any]]:
        """The attempts that use up one of the subject's: not cancelled, nor failed by the
        appliance (``APPLIANCE_FAILURES``, the rig's faults) rather than by the finger."""
        return [a for a in attempts if a["state"] != "cancelled" and not _failed_by_the_appliance(a)]

    def view(self, record: dict[str, Any]) -> dict[str, Any]:
        """The enrolment as the kiosk sees it: per-finger progress and what to do next."""
        fingers, next_step, in_progress = [], None, None
        for finger in record["fingers"]:
            attempts = [a for a in record["captures"] if a["finger"] == finger]
            counted = self._counted(attempts)
            pending = [a for a in attempts if a["state"] not in FINAL_STATES and a["state"] != "lost"]
            finished = [a for a in counted if a not in pending]
            printed = [a for a in finished if a["state"] in ("succeeded", "lost")]  # made a print, kept or not
            best = max(printed, key=_rank) if printed else None
            if best is not None and best["verdict"] == "accept":
                status = "accepted"
            elif len(counted) >= record["attempts"] and not pending:
                status = "exhausted"
            else:
                status = "pending"
            if pending:
                in_progress = in_progress or pending[0]["capture"]
            if status == "pending" and next_step is None and not pending:
                # The last that ended, counted or not: why it must be taken again.
                ended = [a for a in attempts if a["state"] in FINAL_STATES and a["state"] != "cancelled"]
                last = ended[-1] if ended else None
                next_step = {
                    "finger": finger, "name": finger_name(finger), "attempt": len(counted) + 1,
                    "repeat": last is not None,
                    "reasons": last["reasons"] if last is not None else [],
                }
            fingers.append({
                "finger": finger, "name": finger_name(finger), "status": status,
                "attempts_used": len(counted), "attempts_left": max(record["attempts"] - len(counted), 0),
                "best": None if best is None else {k: best.get(k) for k in ("capture", "verdict", "nfiq2")},
                "captures": attempts,
            })
        complete = all(f["status"] != "pending" for f in fingers)
        return {
            "id": record["id"], "subject": record["subject"], "created": record["created"],
            "attempts": record["attempts"], "state": "complete" if complete else "open",
            "in_progress": in_progress, "next": None if in_progress else next_step, "fingers": fingers,
        }

    # -- attempts -----------------------------------------------------------
    def submit_attempt(self, enrolment_id: str, *, leds: list[int] | None = None,
                       exposure_us: float | None = None) -> dict[str, Any]:
        """Queue the capture of the next finger; 409 while one runs or once complete."""
        with self._lock:
            record = self._refreshed(enrolment_id)
            view = self.view(record)
            if view["in_progress"]:
                raise RigBusy(f"capture {view['in_progress']} of this enrolment has not finished; wait for its verdict")
            if view["next"] is None:
                raise RigBusy(f"enrolment {enrolment_id} is complete; nothing more to capture")
            finger = view["next"]["finger"]
            job = self.captures.submit(CaptureRequest(
                leds=leds, exposure_us=exposure_us, finger=finger, subject=record["subject"],
                enrolment=enrolment_id))
            record["captures"].append({"capture": job.id, "finger": finger, "state": job.state,
                                       "verdict": None, "nfiq2": None, "reasons": []})
            self.store.save(record)
            return job.to_record()

    def transaction(self, enrolment_id: str) -> bytes:
        """One ANSI/NIST-ITL transaction: the best print of every finger; 409 until complete."""
        view = self.get(enrolment_id)
        if view["state"] != "complete":
            waiting = [f["name"] for f in view["fingers"] if f["status"] == "pending"]
            raise RigBusy(f"enrolment {enrolment_id} is still open: {', '.join(waiting)} to capture")
        prints, gone = [], []
        for finger in view["fingers"]:
            best = finger["best"]
            if best is None:
                continue  # no attempt of this finger left a print
            capture_id = best["capture"]
            if not self._has_print(capture_id):
                gone.append(f"{finger['name']} (capture {capture_id})")
                continue
            prints.append(read_print(
                lambda name, capture_id=capture_id: self.captures.store.read_bytes(capture_id, f"results/{name}"),
                source_file=f"{capture_id}.zip", captured_utc=capture_time(capture_id)))
        if gone:  # sent without them, the transaction would say those fingers were never taken
            raise RigBusy(f"enrolment {enrolment_id}: the print of {', '.join(gone)} is no longer stored "
                          "(deleted or expired); the transaction would lack it")
        if not prints:
            raise RigBusy(f"enrolment {enrolment_id} has no stored print to send")
        return transaction_bytes(prints, self.captures.config.interchange, control_number=enrolment_id)

    def _has_print(self, capture_id: str) -> bool:
        try:
            self.captures.store.read_bytes(capture_id, "results/fingerprint.png")
        except NotFound:
            return False
        return True
