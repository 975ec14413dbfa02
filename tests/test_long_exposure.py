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
        since_heartbeat = []  # what hardware_alive compares with the stall limit, at every event
        publish = service._publish

        def watching(job):
            since_heartbeat.append(time.monotonic() - service.heartbeat_s)
            publish(job)

        service._publish = watching
        service.heartbeat_s = time.monotonic()
        started = time.monotonic()
        job = Job(id=new_capture_id(), request=CaptureRequest())
        service._execute(job)
        assert job.state == "succeeded", job.error
        assert time.monotonic() - started > 1.1 and max(since_heartbeat) < 1.1, since_heartbeat
