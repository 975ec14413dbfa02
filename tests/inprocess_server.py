"""The API on a real uvicorn in a thread of the test process, for tests that inject faults
(a controller that times out, a disk that is full) into the service it serves."""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from collections.abc import Callable, Iterator

import uvicorn
from fastapi import FastAPI

from appliance.api.app import create_app
from appliance.api.auth import Authenticator
from appliance.config import AppConfig
from appliance.hardware.interfaces import Camera, LedController
from appliance.hardware.registry import build_rig
from appliance.commands.serve import build_store
from appliance.service.capture_service import CaptureService
from appliance.service.keys import KeyRing
from appliance.storage.calibration import CalibrationStore


def build_service(
    config: AppConfig, *, leds: LedController | None = None, camera: Camera | None = None
) -> CaptureService:
    """The service as ``appliance serve`` builds it, optionally with other devices."""
    built_leds, built_camera = build_rig(config)
    return CaptureService(config, leds or built_leds, camera or built_camera, build_store(config),
                          CalibrationStore(config.store.path))


@contextlib.contextmanager
def hardware_open(service: CaptureService) -> Iterator[CaptureService]:
    """The service's devices open and its pipeline worker running, without its hardware
    thread: a test runs jobs by hand (``service._execute``). Closed and stopped after."""
    assert service._open_hardware()
    try:
        yield service
    finally:
        service._close_hardware()
        service.pipeline.stop()


@contextlib.contextmanager
def serving(service: CaptureService, *, with_app: Callable[[FastAPI], None] | None = None) -> Iterator[str]:
    """Start the service and serve its API on a free loopback port; yield the base URL.

    ``with_app`` sees the application before it serves (to inject a clock, say)."""
    app = create_app(service, Authenticator(KeyRing(service.config.api.keys_file), require_keys=False))
    if with_app is not None:
        with_app(app)
    # Bound here and handed to uvicorn, so that no other process can take the port between
    # choosing it and listening on it (as it can with a port number alone).
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_config=None, access_log=False))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, name="uvicorn", daemon=True)
    service.start()
    thread.start()
    deadline = time.monotonic() + 10
    while not server.started:
        if time.monotonic() > deadline:
            raise TimeoutError("uvicorn did not start")
        time.sleep(0.02)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(10)
        sock.close()
        service.stop(10)
