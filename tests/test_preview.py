"""Live preview, placement guidance from a scripted moving finger, auto-capture, and
preview clients that misbehave; against the real daemon."""

from __future__ import annotations

import asyncio
import json
import queue
import socket
import threading
import time

import cv2
import httpx
import numpy as np
import pytest

from appliance.api.streaming import LiveStream
from appliance.capture.placement import PlacementFigures, guidance
from appliance.config import FingerMotionConfig, PlacementConfig
from appliance.simulation.motion import PoseOffset, pose_at
from tests.conftest import small_rig_config
from tests.inprocess_server import build_service, serving
from tests.service_process import MjpegReader, running_daemon, wait_for_job

# The small rig's 12 mm finger looks about 9.6 mm wide (its steep rims stay dark).
SMALL_RIG_PLACEMENT = {"finger_width_mm": 9.6}
# Out of view on the right; drifting in, too close the whole way; too high; only too close;
# then at rest. Each pose is held for 0.6 s and the finger stays too close until the last
# move, so no pose on the way can pass for "ready" however few preview frames a loaded
# machine renders.
ENTER_DRIFT_SETTLE = [
    {"at_s": 0, "x_mm": 16}, {"at_s": 0.6, "x_mm": 16},
    {"at_s": 1.4, "x_mm": 5, "z_mm": 4}, {"at_s": 2.0, "x_mm": 5, "z_mm": 4},
    {"at_s": 2.6, "y_mm": 3, "z_mm": 4}, {"at_s": 3.2, "y_mm": 3, "z_mm": 4},
    {"at_s": 3.8, "z_mm": 4}, {"at_s": 4.4, "z_mm": 4}, {"at_s": 5.0},
]


def decode_jpeg(data: bytes) -> np.ndarray:
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    assert image is not None
    return image


def test_guidance_puts_first_things_first():
    limits = PlacementConfig(finger_width_mm=10.0)
    placed = PlacementFigures(present=True, coverage=0.3, offset_mm=(0.0, 0.0), tip_in_view=True, width_mm=10.0,
                              sharpness=0.05, speed_mm_s=0.1)
    assert guidance(placed, limits) == "ready"
    cases = {
        "no_finger": {"present": False},
        "move_left": {"offset_mm": (3.0, 1.0), "speed_mm_s": 9.0},  # position before stillness
        "move_right": {"offset_mm": (-3.0, 1.0)},
        "move_down": {"offset_mm": (0.5, 3.0)},
        "move_up": {"offset_mm": (0.5, -3.0)},
        "farther": {"width_mm": 12.0},
        "closer": {"width_mm": 9.5, "sharpness": 0.001},  # blurred and a little narrow
        "hold_still": {"speed_mm_s": 5.0},
    }
    for code, change in cases.items():
        figures = PlacementFigures(**{**placed.__dict__, **change})
        assert guidance(figures, limits) == code, (code, figures)
    cut_tip = PlacementFigures(**{**placed.__dict__, "tip_in_view": False})
    assert guidance(cut_tip, limits) == "move_down"


def test_scripted_pose_is_linear_between_keyframes_and_held_after():
    motion = FingerMotionConfig(keyframes=[{"at_s": 1, "x_mm": 10}, {"at_s": 3, "z_mm": 2}])
    assert pose_at(motion, 0) == PoseOffset(x_mm=10)
    assert pose_at(motion, 2) == PoseOffset(x_mm=5, z_mm=1)
    assert pose_at(motion, 99) == PoseOffset(z_mm=2)


@pytest.fixture(scope="module")
def preview_daemon(tmp_path_factory):
    folder = tmp_path_factory.mktemp("preview")
    extra = {"preview": {"send_timeout_s": 0.5, "max_stream_clients": 2, "idle_s": 1.0},
             "placement": SMALL_RIG_PLACEMENT}
    with running_daemon(small_rig_config(folder, extra)) as daemon:
        with httpx.Client(base_url=daemon.base, timeout=30) as client:
            yield daemon, client


def test_preview_is_a_downscaled_jpeg_and_streams(preview_daemon):
    _, client = preview_daemon
    response = client.get("/v1/preview.jpg")
    assert response.status_code == 200 and response.headers["content-type"] == "image/jpeg"
    image = decode_jpeg(response.content)
    assert image.shape[:2] == (240, 320) and image.std() > 10
    codes = []
    while len(codes) < 20 and "ready" not in codes:  # the first frame cannot tell stillness
        placement = client.get("/v1/placement").json()
        codes.append(placement["code"])
        time.sleep(0.1)
    assert codes[-1] == "ready", codes
    assert placement["present"] and abs(placement["offset_mm"]["x"]) < 1 and placement["text"]
    with client.stream("GET", "/v1/preview.mjpeg") as stream:
        assert stream.headers["content-type"].startswith("multipart/x-mixed-replace")
        seen = []
        for line in stream.iter_lines():
            if line.startswith("X-Preview-Frame: "):
                seen.append(int(line.split(": ")[1]))
            if len(seen) == 3:
                break
    assert seen == sorted(set(seen))


def test_a_capture_takes_the_camera_and_the_preview_resumes_after(preview_daemon):
    daemon, client = preview_daemon
    reader = MjpegReader(daemon.base)
    reader.start()
    try:
        while len(reader.frames) < 2:
            time.sleep(0.05)
        record = wait_for_job(client, client.post("/v1/captures").headers["location"])
        assert record["state"] == "succeeded", record
        frames_at_end = len(reader.frames)
        deadline = time.monotonic() + 10
        while len(reader.frames) < frames_at_end + 3 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert len(reader.frames) >= frames_at_end + 3  # the stream went on after the capture
    finally:
        reader.stop.set()


def test_the_preview_resumes_while_a_capture_is_reconstructed(small_config):
    """Once a capture's frames are grabbed the camera is free: the preview goes on while
    the worker reconstructs, and a client gets those frames (stage still reconstructing)."""
    service = build_service(small_config)
    real_run = service.pipeline.run
    reconstructing_after: queue.Queue[int] = queue.Queue()
    seen = threading.Event()

    def unhurried_run(data, settings, *, cancel, meanwhile):
        """The real reconstruction, then more of the time a bigger one would take."""
        reconstructing_after.put(service.preview.frame.sequence)
        result = real_run(data, settings, cancel=cancel, meanwhile=meanwhile)
        deadline = time.monotonic() + 20
        while not seen.is_set() and time.monotonic() < deadline:
            time.sleep(max(0.005, meanwhile()))
        return result

    service.pipeline.run = unhurried_run
    with serving(service) as base, httpx.Client(base_url=base, timeout=30) as client:
        assert client.get("/v1/preview.jpg").status_code == 200
        url = client.post("/v1/captures").headers["location"]
        last_before = reconstructing_after.get(timeout=30)
        deadline = time.monotonic() + 10
        while int((frame := client.get("/v1/preview.jpg")).headers["x-preview-frame"]) <= last_before:
            assert time.monotonic() < deadline, "no preview frame while the capture was reconstructed"
        stage = client.get(url).json()["stage"]
        seen.set()
        assert stage == "reconstructing"
        assert decode_jpeg(frame.content).std() > 10
        assert wait_for_job(client, url)["state"] == "succeeded"


def test_a_client_that_does_not_read_stalls_nothing(preview_daemon):
    daemon, client = preview_daemon
    stalled = socket.socket()
    stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    stalled.connect(("127.0.0.1", daemon.port))
    stalled.sendall(b"GET /v1/preview.mjpeg HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
    try:
        first = int(client.get("/v1/preview.jpg").headers["x-preview-frame"])
        time.sleep(2.0)
        later = int(client.get("/v1/preview.jpg").headers["x-preview-frame"])
        assert later > first + 5  # the hardware thread kept grabbing
        assert wait_for_job(client, client.post("/v1/captures").headers["location"])["state"] == "succeeded"
    finally:
        stalled.close()
    assert client.get("/healthz").json()["status"] == "ok"


def test_the_daemon_drops_a_stream_whose_client_never_reads_and_others_keep_theirs(preview_daemon):
    """On the real daemon: a client that opens the MJPEG stream and never reads. Once the
    kernel's and the transport's buffers are full, a frame cannot be sent within
    ``send_timeout_s`` and the daemon drops that stream (it closes the connection); the
    hardware thread and a client that reads go on at the preview's rate meanwhile."""
    daemon, client = preview_daemon
    reader = MjpegReader(daemon.base)
    reader.start()
    stalled = socket.socket()
    stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # a small window: little in flight
    try:
        while len(reader.frames) < 2:
            time.sleep(0.05)
        drops_before = daemon.output.count("client too slow")
        stalled.connect(("127.0.0.1", daemon.port))
        stalled.sendall(b"GET /v1/preview.mjpeg HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
        stalled_at = time.monotonic()
        deadline = stalled_at + 30
        while daemon.output.count("client too slow") == drops_before:
            assert time.monotonic() < deadline, "the stream of a client that never reads was not dropped"
            time.sleep(0.1)
        dropped_at = time.monotonic()
        # What the daemon had buffered for it is bounded, and then the connection ends.
        stalled.settimeout(10)
        backlog = 0
        while chunk := stalled.recv(65536):
            backlog += len(chunk)
            assert backlog < 8 * 1024 * 1024
        during = [t for t in reader.times if stalled_at <= t <= dropped_at]
    finally:
        reader.stop.set()
        stalled.close()
    rate_hz = (len(during) - 1) / (during[-1] - during[0])
    assert rate_hz > 5, f"the reading client got {rate_hz:.1f} frames/s while the other stalled"
    assert reader.frames == sorted(set(reader.frames))
    assert client.get("/healthz").json()["status"] == "ok"


def test_a_stream_whose_client_stops_taking_chunks_is_dropped():
    """The kernel buffers a lot on loopback, so the stall is made at the ASGI send: a chunk
    that cannot be sent within send_timeout_s ends the stream, and the iterator is closed."""
    closed = asyncio.Event()

    async def endless():
        try:
            while True:
                yield b"x" * 1000
                await asyncio.sleep(0)
        finally:
            closed.set()

    async def scenario() -> float:
        sent = 0

        async def send(message):
            nonlocal sent
            if message["type"] == "http.response.body":
                sent += 1
                if sent > 3:
                    await asyncio.Event().wait()  # the client's buffer is full, for ever

        async def receive():
            await asyncio.Event().wait()

        started = time.monotonic()
        await LiveStream(endless(), media_type="multipart/x-mixed-replace; boundary=frame", send_timeout_s=0.3,
                         ends_with=asyncio.Event())(
            {"type": "http", "path": "/v1/preview.mjpeg"}, receive, send)
        return time.monotonic() - started

    assert asyncio.run(asyncio.wait_for(scenario(), 10)) < 5
    assert closed.is_set()


def test_clients_that_disconnect_halfway_free_their_stream(preview_daemon):
    daemon, client = preview_daemon
    for _ in range(5):  # more than max_stream_clients (2): each one's slot must come back
        with socket.create_connection(("127.0.0.1", daemon.port)) as sock:
            sock.sendall(b"GET /v1/preview.mjpeg HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
            assert b"200 OK" in sock.recv(4096)
            sock.recv(2048)  # part of a frame, then gone
        time.sleep(0.3)
    with client.stream("GET", "/v1/preview.mjpeg") as stream:
        assert stream.status_code == 200
    assert client.get("/healthz").json()["status"] == "ok"


def test_streams_asked_for_at_once_of_an_idle_preview_keep_to_the_limit(preview_daemon):
    daemon, client = preview_daemon
    time.sleep(1.5)  # past idle_s: the preview has stopped, the first frame is waited for
    sockets = [socket.create_connection(("127.0.0.1", daemon.port)) for _ in range(6)]
    try:
        for sock in sockets:
            sock.sendall(b"GET /v1/preview.mjpeg HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
        statuses = [sock.recv(64).split(b" ")[1] for sock in sockets]
    finally:
        for sock in sockets:
            sock.close()
    assert statuses.count(b"200") == 2 and statuses.count(b"429") == 4, statuses  # max_stream_clients
    time.sleep(0.5)
    with client.stream("GET", "/v1/preview.mjpeg") as stream:  # and the slots came back
        assert stream.status_code == 200


def test_the_leds_go_dark_when_nobody_watches(preview_daemon):
    _, client = preview_daemon
    client.get("/v1/preview.jpg")
    assert max(client.get("/v1/status").json()["controller"]["lit"]) > 0
    time.sleep(1.6)  # idle_s is 1 s
    assert max(client.get("/v1/status").json()["controller"]["lit"]) == 0


def test_guidance_follows_a_moving_finger_and_auto_capture_fires_once_settled(tmp_path):
    extra = {"simulator": {"motion": {"keyframes": ENTER_DRIFT_SETTLE}},
             "placement": {**SMALL_RIG_PLACEMENT, "auto_capture_hold_s": 0.6}}
    with running_daemon(small_rig_config(tmp_path, extra)) as daemon:
        with httpx.Client(base_url=daemon.base, timeout=30) as client:
            with client.stream("GET", "/v1/events") as events:
                reader = MjpegReader(daemon.base)  # someone watches: the preview runs
                reader.start()
                codes, auto_id, kind, codes_when_fired = [], None, None, []
                deadline = time.monotonic() + 40
                for line in events.iter_lines():
                    assert time.monotonic() < deadline, codes
                    if line.startswith("event: "):
                        kind = line[7:]
                        continue
                    if not line.startswith("data: "):
                        continue
                    data = json.loads(line[6:])
                    if kind == "placement" and (not codes or codes[-1] != data["code"]):
                        codes.append(data["code"])
                    elif kind == "auto_capture":
                        auto_id, codes_when_fired = data["id"], list(codes)
                    elif kind == "job" and data["id"] == auto_id and data["state"] in ("succeeded", "failed"):
                        break
                reader.stop.set()
            record = client.get(f"/v1/captures/{auto_id}").json()
    assert record["state"] == "succeeded" and record["label"] == "auto-capture", record
    # The capture fired on "ready"; what the preview says while it is reconstructed may differ.
    assert codes_when_fired[0] == "no_finger" and codes_when_fired[-1] == "ready", codes
    order = [codes_when_fired.index(code) for code in ("no_finger", "move_left", "farther", "ready")]
    assert order == sorted(order), codes
