"""An exposure longer than the grab timeout is waited for, not taken for a stalled camera."""

import time

from appliance.service.jobs import CaptureRequest, Job
from appliance.storage.store import new_capture_id
from tests.inprocess_server import build_service


def test_exposures_longer_than_the_grab_timeout_capture(small_config):
    # 0.15 s exposures against a 0.1 s grab timeout; the simulated rig renders the same finger.
    config = small_config.model_copy(update={
        "camera": small_config.camera.model_copy(update={"exposure_us": 150_000}),
        "capture": small_config.capture.model_copy(update={"grab_timeout_s": 0.1}),
    })
    service = build_service(config)
    assert service._open_hardware()
    try:
        for request in (CaptureRequest(), CaptureRequest(exposure_us=120_000)):
            job = Job(id=new_capture_id(), request=request)
            service._execute(job)
            assert job.state == "succeeded", job.error
            assert service.rig_state == "idle"
    finally:
        service._close_hardware()
        service.pipeline.stop()


def test_a_capture_longer_than_the_stall_limit_keeps_the_hardware_thread_alive(small_config):
    # Nine frames of 0.15 s against a 1.1 s stall limit: the capture as a whole outlasts it,
    # each frame does not. The watchdog (and /healthz) must see progress, not a stuck thread.
    config = small_config.model_copy(update={
        "camera": small_config.camera.model_copy(update={"exposure_us": 150_000}),
        "daemon": small_config.daemon.model_copy(update={"hardware_stall_s": 1.1}),
    })
    service = build_service(config)
    assert service._open_hardware()
    since_heartbeat = []  # what hardware_alive compares with the stall limit, at every event
    publish = service._publish

    def watching(job):
        since_heartbeat.append(time.monotonic() - service.heartbeat_s)
        publish(job)

    service._publish = watching
    try:
        service.heartbeat_s = time.monotonic()
        started = time.monotonic()
        job = Job(id=new_capture_id(), request=CaptureRequest())
        service._execute(job)
        assert job.state == "succeeded", job.error
        assert time.monotonic() - started > 1.1 and max(since_heartbeat) < 1.1, since_heartbeat
    finally:
        service._close_hardware()
        service.pipeline.stop()
