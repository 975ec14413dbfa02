"""The pipeline in a child process, so that its Python-level work never holds the GIL
the event loop needs: status answers stay fast while a capture is being reconstructed.

One long-lived worker (started with ``spawn``, safe beside threads) takes one job at a
time over a pipe. Cancelling a job, or stopping the daemon, kills the worker; the next
job starts a fresh one.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import threading
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Any, NoReturn

from appliance.errors import Cancelled, PipelineCrashed
from appliance.reconstruction.run import run_pipeline

POLL_S = 0.05
WORKER_NICENESS = 10


def _serve(connection: Connection) -> None:
    """The worker's loop: ``(data, settings)`` in, ``(True, result)`` or ``(False, error)`` out."""
    # Reconstruction can wait a few milliseconds; the API and the capture's timing cannot.
    # (A seccomp filter may forbid it; reconstruction then runs at normal priority.)
    with contextlib.suppress(OSError):
        os.nice(WORKER_NICENESS)
    while True:
        try:
            data, settings = connection.recv()
        except EOFError:
            return
        try:
            connection.send((True, run_pipeline(data, settings)))
        except Exception as exc:  # sent back to be raised in the service, as if run there
            try:
                connection.send((False, exc))
            except Exception:  # the exception itself does not pickle
                connection.send((False, RuntimeError(repr(exc))))


class PipelineWorker:
    def __init__(self) -> None:
        self._context = multiprocessing.get_context("spawn")
        self._process: Any = None
        self._connection: Connection | None = None
        self._lock = threading.Lock()

    def start(self) -> None:
        """Start the worker now (it imports numpy and scipy), not at the first capture."""
        with self._lock:
            if self._process is None or not self._process.is_alive():
                parent, child = self._context.Pipe()
                self._process = self._context.Process(target=_serve, args=(child,), name="pipeline", daemon=True)
                self._process.start()
                child.close()
                self._connection = parent

    def run(self, data, settings, *, cancel: threading.Event, meanwhile: Callable[[], float] | None = None):
        """``run_pipeline(data, settings)`` in the worker; ``Cancelled`` as soon as ``cancel`` is set.

        ``meanwhile`` is called while the worker computes, again after the seconds it returns
        (at most ``POLL_S``): the caller's thread is free to do other work until the result is in.
        """
        self.start()
        assert self._connection is not None
        try:
            self._connection.send((data, settings))
        except (BrokenPipeError, ConnectionResetError, EOFError):  # it died before taking them all
            self._crashed()
        wait_s = POLL_S
        while not self._connection.poll(wait_s):
            if cancel.is_set():
                self.stop()
                raise Cancelled("capture cancelled during reconstruction")
            if not self._process.is_alive():
                self._crashed()
            if meanwhile is not None:
                wait_s = min(POLL_S, max(0.0, meanwhile()))
        try:
            ok, payload = self._connection.recv()
        except EOFError:  # the worker died and its end of the pipe closed
            self._crashed()
        if not ok:
            raise payload
        return payload

    def _crashed(self) -> NoReturn:
        self._process.join(5)  # a worker seen dead through its pipe may not have been reaped yet
        exit_code = self._process.exitcode  # read before stop() forgets the process
        self.stop()
        raise PipelineCrashed(f"the pipeline process died with exit code {exit_code}")

    def stop(self) -> None:
        with self._lock:
            if self._process is not None:
                self._process.kill()
                self._process.join(5)
                self._connection.close()
                self._process, self._connection = None, None
