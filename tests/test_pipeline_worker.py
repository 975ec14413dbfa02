"""The reconstruction process: one that dies mid-job fails the job with its own problem
type; while it computes, the caller's thread is free (the preview resumes then)."""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest

from appliance.service.jobs import CaptureRequest, Job
from appliance.service.pipeline_worker import PipelineWorker
from appliance.storage.store import new_capture_id
from tests.inprocess_server import build_service, hardware_open

EXIT_CODE = 3


class ExitOnArrival:
    """Job data whose unpickling in the worker ends the worker process at once."""

    def __reduce__(self):
        return os._exit, (EXIT_CODE,)


class SlowOnArrival:
    """Job data that takes ``seconds`` to unpickle in the worker (and is then no capture)."""

    def __init__(self, seconds: float) -> None:
        self.seconds = seconds

    def __reduce__(self):
        return time.sleep, (self.seconds,)


def test_a_crashed_worker_fails_the_job_with_pipeline_crashed(small_config):
    service = build_service(small_config)
    real_run = service.pipeline.run
    service.pipeline.run = lambda data, settings, **waiting: real_run(ExitOnArrival(), settings, **waiting)
    with hardware_open(service):
        job = Job(id=new_capture_id(), request=CaptureRequest())
        service._execute(job)
    assert job.state == "failed"
    assert job.error["type"] == "pipeline_crashed", job.error
    assert f"exit code {EXIT_CODE}" in job.error["detail"]


def test_a_worker_that_dies_while_taking_the_frames_fails_the_job_with_pipeline_crashed(small_config):
    # Killed (by the OOM killer, say) while the frames were still being written to it, it
    # used to give internal_error, "[Errno 32] Broken pipe", and a traceback in the log.
    service = build_service(small_config)
    real_start = service.pipeline.start

    def start_then_die_while_reading() -> None:
        real_start()
        pid = service.pipeline._process.pid
        os.kill(pid, signal.SIGSTOP)  # it stops reading: the frames (1 MB) fill the pipe
        threading.Timer(0.3, os.kill, (pid, signal.SIGKILL)).start()

    service.pipeline.start = start_then_die_while_reading
    with hardware_open(service):
        job = Job(id=new_capture_id(), request=CaptureRequest())
        service._execute(job)
    assert (job.state, job.error["type"]) == ("failed", "pipeline_crashed"), job.error


def test_the_callers_thread_runs_meanwhile_while_the_worker_computes(small_config):
    worker = PipelineWorker()
    calls: list[float] = []

    def meanwhile() -> float:
        calls.append(time.monotonic())
        return 0.02

    try:
        with pytest.raises(AttributeError):  # None is no capture: the worker's error comes back
            worker.run(SlowOnArrival(0.5), None, cancel=threading.Event(), meanwhile=meanwhile)
    finally:
        worker.stop()
    assert len(calls) >= 10  # every 20 ms, as asked, for at least the half second of work
