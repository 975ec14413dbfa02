"""Long exposures: one longer than the grab timeout is waited for, not taken for a stalled
camera, and a capture longer than the stall limit is progress, not a stuck thread."""

import time

from appliance.service.jobs import CaptureRequest, Job
from appliance.storage.store import new_capture_id
from tests.inprocess_server import build_service, hardware_open


def _with(config, **sections):
    """``config`` with the given sections' keys changed (``camera={"exposure_us": ...}``)."""
    return config.model_copy(update={name: getattr(config, name).model_copy(update=keys)
                                     for name, keys in sections.items()})


def test_exposures_longer_than_the_grab_timeout_capture(small_config):
    # 0.15 s exposures against a 0.1 s grab timeout; the simulated rig renders the same finger.
    config = _with(small_config, camera={"exposure_us": 150_000}, capture={"grab_timeout_s": 0.1})
    with hardware_open(build_service(config)) as service:
        for request in (CaptureRequest(), CaptureRequest(exposure_us=120_000)):
            job = Job(id=new_capture_id(), request=request)
            service._execute(job)
            assert job.state == "succeeded", job.error
            assert service.rig_state == "idle"


def test_a_capture_longer_than_the_stall_limit_keeps_the_hardware_thread_alive(small_config):
    # Nine frames of 0.15 s against a 1.1 s stall limit: the capture as a whole outlasts it,
    # each frame does not. The watchdog (and /healthz) must see progress, not a stuck thread.
    config = _with(small_config, camera={"exposure_us": 150_000}, daemon={"hardware_stall_s": 1.1})
    with hardware_open(build_service(config)) as service:
        # What hardware_alive compares with the stall limit, at every event of the capture
        # up to its reconstruction (the frames' part: the worker's first reconstruction and
        # NFIQ 2 take 1.2-1.9 s of their own on this rig, under the 60 s default limit).
        since_heartbeat = []
        publish = service._publish

        def watching(job):
            if job.stage == "capturing" or not any(stage == "reconstructing" for stage, _ in since_heartbeat):
                since_heartbeat.append((job.stage, time.monotonic() - service.heartbeat_s))
            publish(job)

        service._publish = watching
        service.heartbeat_s = time.monotonic()
        job = Job(id=new_capture_id(), request=CaptureRequest())
        service._execute(job)
        assert job.state == "succeeded", job.error
        assert job.timings_s["capture"] > 1.1, job.timings_s  # the frames outlast the limit...
        assert since_heartbeat[-1][0] == "reconstructing" and len(since_heartbeat) >= 10, since_heartbeat
        assert max(gap for _, gap in since_heartbeat) < 1.1, since_heartbeat  # ...each frame does not
