"""Errors the appliance reports to people, each with a stable problem type.

Every failure a kiosk can see carries a ``problem_type`` (the last path segment of the
RFC 9457 ``type`` URI) so that integrators can switch on it without parsing prose.
"""

from __future__ import annotations


class ApplianceError(Exception):
    """Base of every expected failure; ``problem_type`` and ``status`` map it to HTTP."""

    problem_type = "appliance_error"
    title = "Appliance error"
    status = 500

    def __init__(self, detail: str, **extra: object) -> None:
        super().__init__(detail)
        self.detail = detail
        self.extra = extra


class BadInput(ApplianceError):
    """Input from outside (a file, a folder, a request) is malformed; CLI exit code 2."""

    problem_type = "bad_input"
    title = "Bad input"
    status = 400


class ConfigError(BadInput):
    problem_type = "bad_config"
    title = "Invalid configuration"


class NotFound(ApplianceError):
    problem_type = "not_found"
    title = "Not found"
    status = 404


class HardwareError(ApplianceError):
    """The rig failed during a capture; the LEDs have been switched off."""

    problem_type = "hardware_fault"
    title = "Hardware fault"
    status = 503


def is_hardware_problem(problem_type: str) -> bool:
    """Whether a capture failing with ``problem_type`` was the rig's fault (the rig is then in fault)."""
    return problem_type.startswith(("controller_", "camera_", "hardware_"))


class ControllerTimeout(HardwareError):
    problem_type = "controller_timeout"
    title = "LED controller did not acknowledge"


class ControllerUnavailable(HardwareError):
    problem_type = "controller_unavailable"
    title = "LED controller unavailable"


class ControllerRefused(HardwareError):
    """The controller answered with a NACK; ``extra["code"]`` is the protocol error code."""

    problem_type = "controller_refused"
    title = "LED controller refused a command"


class ControllerProtocolError(HardwareError):
    """The controller sent a well-framed reply that makes no sense (a firmware bug)."""

    problem_type = "controller_protocol_error"
    title = "LED controller sent a malformed reply"


class CameraUnavailable(HardwareError):
    problem_type = "camera_unavailable"
    title = "Camera unavailable"


class CameraTimeout(HardwareError):
    problem_type = "camera_timeout"
    title = "Camera delivered no frame in time"


class CameraFrameInvalid(HardwareError):
    """A frame arrived but is not what the camera was configured to deliver."""

    problem_type = "camera_frame_invalid"
    title = "Camera delivered an invalid frame"


class CaptureRejected(ApplianceError):
    """The frames were taken but are unusable (no finger, motion, dark, ...)."""

    problem_type = "capture_rejected"
    title = "Capture rejected"
    status = 422


class FingerNotDetected(CaptureRejected):
    problem_type = "finger_not_detected"
    title = "No finger detected"


class FrameNotLit(CaptureRejected):
    problem_type = "frame_not_lit"
    title = "A frame was not lit by its LED"


class FrameFromWrongLed(CaptureRejected):
    """A frame is lit, but from another side of the ring than its LED (camera and LEDs out of step)."""

    problem_type = "frame_from_wrong_led"
    title = "A frame was lit by another LED than its own"


class FingerTooSmall(CaptureRejected):
    problem_type = "finger_too_small"
    title = "The finger covers too little of the image"


class FingerOffCentre(CaptureRejected):
    problem_type = "finger_off_centre"
    title = "The finger is too far from the centre of the image"


class FingerSaturated(CaptureRejected):
    problem_type = "finger_saturated"
    title = "Too much of the finger is overexposed"


class FingerTooDark(CaptureRejected):
    problem_type = "finger_too_dark"
    title = "The finger is too dark to measure"


class FingerMoved(CaptureRejected):
    problem_type = "finger_moved"
    title = "The finger moved during the capture"


class RoomLightChanged(CaptureRejected):
    problem_type = "room_light_changed"
    title = "The room light changed during the capture"


class PreviewUnavailable(ApplianceError):
    """No fresh preview frame: the rig is capturing, has a fault, or is starting."""

    problem_type = "preview_unavailable"
    title = "No preview now"
    status = 503


class StorageFull(ApplianceError):
    problem_type = "storage_full"
    title = "Storage full"
    status = 507


class StorageUnavailable(ApplianceError):
    """The store cannot be written (read-only, no permission, its folder gone)."""

    problem_type = "storage_unavailable"
    title = "Storage unavailable"
    status = 503


class QueueTimeout(ApplianceError):
    """A capture waited longer than ``capture.queue_timeout_s`` for the rig."""

    problem_type = "queue_timeout"
    title = "Capture waited too long"
    status = 503


class InterruptedByRestart(ApplianceError):
    """The daemon stopped (killed, crashed, restarted) before the job finished."""

    problem_type = "interrupted_by_restart"
    title = "Capture interrupted by a restart"
    status = 503


class RigBusy(ApplianceError):
    problem_type = "rig_busy"
    title = "Rig cannot take a capture now"
    status = 409


class CancelTooLate(RigBusy):
    """The job is past the point where cancelling could stop it (its results are being stored)."""

    problem_type = "cancel_too_late"
    title = "Too late to cancel"


class QueueFull(ApplianceError):
    """``extra["retry_after_s"]``, when given, becomes the answer's ``Retry-After``."""

    problem_type = "queue_full"
    title = "Capture queue full"
    status = 429


class DownloadsBusy(ApplianceError):
    """Every download slot stayed taken while this one waited; ``retry_after_s`` says when to ask again."""

    problem_type = "downloads_busy"
    title = "Too many downloads at once"
    status = 503


class Cancelled(ApplianceError):
    problem_type = "cancelled"
    title = "Capture cancelled"
    status = 409


class Unauthorized(ApplianceError):
    """No API key, or one that matches no stored key."""

    problem_type = "unauthorized"
    title = "API key missing or not valid"
    status = 401


class Forbidden(ApplianceError):
    """A valid key whose role does not allow the request (a reader asking to capture)."""

    problem_type = "forbidden"
    title = "The API key's role does not allow this"
    status = 403


class CsrfRejected(Forbidden):
    """A state-changing request with a session cookie but without its CSRF token."""

    problem_type = "csrf_rejected"
    title = "Missing or wrong CSRF token"


class CrossOrigin(Forbidden):
    """A state-changing request sent by a page of another origin (a cross-site form or script)."""

    problem_type = "cross_origin"
    title = "Cross-origin request refused"


class PayloadTooLarge(ApplianceError):
    problem_type = "payload_too_large"
    title = "Request body too large"
    status = 413


class InvalidCalibration(BadInput):
    problem_type = "invalid_calibration"
    title = "Invalid calibration"
    status = 422


class CalibrationUnusable(ApplianceError):
    """The installed calibration would make captures fail (damaged, or made for another
    camera or ring); remove it (``DELETE /v1/calibration``, ``appliance calibrate reset``)
    or install another."""

    problem_type = "calibration_unusable"
    title = "The installed calibration is unusable"
    status = 409


class ExposureUnsupported(BadInput):
    problem_type = "exposure_unsupported"
    title = "The camera has no exposure control"


class PipelineCrashed(ApplianceError):
    """The reconstruction process died (killed, out of memory) before it answered."""

    problem_type = "pipeline_crashed"
    title = "Reconstruction process crashed"
    status = 500


class HardwareThreadDead(ApplianceError):
    """The thread that owns the hardware stopped or is stuck; systemd's watchdog will act."""

    problem_type = "hardware_thread_dead"
    title = "Hardware thread not running"
    status = 503
