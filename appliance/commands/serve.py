"""``appliance serve``: the daemon (REST API plus the hardware thread)."""

from __future__ import annotations

import argparse
import logging

import uvicorn

from appliance.api.app import create_app
from appliance.hardware.registry import build_rig
from appliance.service.capture_service import CaptureService
from appliance.storage.store import CaptureStore

log = logging.getLogger("appliance.serve")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("serve", help="run the capture service and its REST API")
    parser.add_argument("--host", help="override api.host")
    parser.add_argument("--port", type=int, help="override api.port")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace, config_loader) -> int:
    config = config_loader()
    host = args.host or config.api.host
    port = args.port if args.port is not None else config.api.port
    store = CaptureStore(config.store.path, keep_captures=config.store.keep_captures)
    leds, camera = build_rig(config)
    service = CaptureService(config, leds, camera, store)
    app = create_app(service)
    service.start()
    log.info("serving on http://%s:%d with LEDs %s and camera %s; store %s",
             host, port, config.leds.backend, config.camera.backend, store.root)
    try:
        uvicorn.run(app, host=host, port=port, log_level="info")
    finally:
        service.stop()
    return 0
