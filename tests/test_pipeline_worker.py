"""A reconstruction process that dies mid-job fails the job with its own problem type."""

from __future__ import annotations

import os

from appliance.service.jobs import CaptureRequest, Job
from appliance.storage.store import new_capture_id
from tests.inprocess_server import build_service

EXIT_CODE = 3


class ExitOnArrival:
    """Job data whose unpickling in the worker ends the worker process at once."""

    def __reduce__(self):
        return os._exit, (EXIT_CODE,)


def test_a_crashed_worker_fails_the_job_with_pipeline_crashed(small_config):
    service = build_service(small_config)
    real_run = service.pipeline.run
    service.pipeline.run = lambda data, settings, *, cancel: real_run(ExitOnArrival(), settings, cancel=cancel)
    assert service._open_hardware()
    try:
        job = Job(id=new_capture_id(), request=CaptureRequest())
        service._execute(job)
    finally:
        service._close_hardware()
        service.pipeline.stop()
    assert job.state == "failed"
    assert job.error["type"] == "pipeline_crashed", job.error
    assert f"exit code {EXIT_CODE}" in job.error["detail"]
