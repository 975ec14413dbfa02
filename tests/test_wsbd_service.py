"""WS-BD against a real uvicorn on 127.0.0.1, driven by a client written from the standard:
the whole sequence, cancel during a capture, faults, lock contention, session expiry."""

from __future__ import annotations

import contextlib
import importlib.util
import io
import threading
import uuid
import zipfile

import httpx
import numpy as np
import pytest

from appliance.config import AppConfig
from appliance.errors import CameraTimeout, CameraUnavailable
from appliance.interchange.wsq import decode_wsq
from appliance.hardware.emulator import FirmwareIdentity, PtyFirmwareEmulator
from appliance.hardware.interfaces import Camera, Frame
from appliance.service.keys import KeyFile
from appliance.storage import formats
from tests.conftest import SMALL_RIG, deep_merge, private_state
from tests.inprocess_server import build_service, serving
from tests.wsbd_client import SP500_288_V1, FakeClock, WsbdClient

STANDARD_INFO_KEYS = {
    "inactivityTimeout", "maximumConcurrentSessions", "autoDropLRUSessions", "initializationTimeout",
    "getConfigurationTimeout", "setConfigurationTimeout", "captureTimeout", "postAcquisitionProcessingTime",
    "lockStealingPreventionPeriod", "maximumStorageCapacity", "lruCaptureDataAutomaticallyDropped",
    "modality", "submodality",
}
FINGER = {"submodality": "RightIndexFinger"}


class GatedCamera(Camera):
    """The simulated camera behind a gate: while it is shut a grab waits for it, and gives up
    with ``CameraTimeout`` after the grab's timeout, as a camera that stops delivering frames
    does; opened with ``failure`` set, the waiting grab raises that instead."""

    def __init__(self, inner: Camera) -> None:
        self.inner = inner
        self.name = inner.name
        self.gate = threading.Event()
        self.gate.set()
        self.waiting = threading.Event()
        self.failure: Exception | None = None

    @property
    def bit_depth(self) -> int:
        return self.inner.bit_depth

    @property
    def shape(self) -> tuple[int, int]:
        return self.inner.shape

    @property
    def supports_exposure(self) -> bool:
        return self.inner.supports_exposure

    def set_exposure_us(self, exposure_us: float) -> float:
        return self.inner.set_exposure_us(exposure_us)

    def open(self) -> None:
        self.inner.open()

    def close(self) -> None:
        self.inner.close()

    def ground_truth(self):
        return self.inner.ground_truth()

    def grab(self, *, not_before_s: float, timeout_s: float) -> Frame:
        if not self.gate.is_set():
            self.waiting.set()
            if not self.gate.wait(timeout_s):
                raise CameraTimeout(f"no frame within {timeout_s:.3f} s")
            if self.failure is not None:
                failure, self.failure = self.failure, None
                raise failure
        return self.inner.grab(not_before_s=not_before_s, timeout_s=timeout_s)

    def shut(self, failure: Exception | None = None) -> None:
        self.waiting.clear()
        self.failure = failure
        self.gate.clear()


@contextlib.contextmanager
def wsbd_server(folder, extra: dict | None = None, *, keys: bool = False):
    """A daemon's service and API on a gated camera; yields (client, camera, facade, http)."""
    settings = {"capture": {"grab_timeout_s": 0.5}, "wsbd": {"maximum_sessions": 3, "initialization_timeout_s": 8}}
    config = AppConfig(**deep_merge(deep_merge(deep_merge(SMALL_RIG, private_state(folder)), settings), extra or {}))
    service = build_service(config)
    camera = GatedCamera(service.camera)
    service.camera = camera
    apps = []
    with serving(service, with_app=apps.append) as base, httpx.Client(base_url=base, timeout=30) as http:
        facade = apps[0].state.wsbd
        client = WsbdClient(http, prefix=config.wsbd.prefix, namespace=config.wsbd.namespace)
        yield client, camera, facade, http


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    with wsbd_server(tmp_path_factory.mktemp("wsbd")) as served:
        yield served


@pytest.fixture
def session_clock(rig):
    """A fake clock for the sessions of ``rig``, so that no test waits out a timeout."""
    facade = rig[2]
    clock = FakeClock()
    facade.sessions.clock = clock
    yield clock
    facade.sessions.clock = facade.clock


def ready_session(client: WsbdClient, configuration: dict | None = None) -> str:
    """A registered session holding the lock, the sensor initialized and configured."""
    session = client.register().session_id
    assert client.lock(session).status == "success"
    assert client.initialize(session).status == "success"
    assert client.set_configuration(session, configuration or FINGER).status == "success"
    return session


def in_background(call, *args):
    """Run ``call`` in a thread; the returned function joins it and gives its answer."""
    answers = []
    thread = threading.Thread(target=lambda: answers.append(call(*args)))
    thread.start()

    def join():
        thread.join(30)
        return answers[0]

    return join


def test_a_standard_client_drives_the_whole_sequence(rig, monkeypatch):
    client, camera, facade, http = rig
    session = client.register()
    assert session.status == "success" and session.elements == ["status", "sessionId"]
    session_id = session.session_id
    assert client.lock(session_id).status == "success"

    info = client.info()
    assert info.status == "success"
    assert STANDARD_INFO_KEYS <= set(info.metadata)
    assert info.metadata["modality"]["defaultValue"] == "Finger"
    assert info.metadata["inactivityTimeout"]["defaultValue"] == 600
    assert info.metadata["lockStealingPreventionPeriod"]["defaultValue"] == 10_000  # milliseconds
    assert info.metadata["leds"]["readOnly"] == "false"

    assert client.initialize(session_id).status == "success"
    needed = client.get_configuration(session_id)
    assert needed.status == "configurationNeeded" and "submodality" not in needed.metadata
    formats_wanted = ["printPng", "printWsq", "depthMap", "rawFrames"]
    configured = client.set_configuration(session_id, {**FINGER, "leds": [1, 3, 5, 7], "outputFormat": formats_wanted},
                                          content_type="text/xml")
    assert configured.status == "success"
    current = client.get_configuration(session_id)
    assert current.status == "success"
    assert current.metadata["leds"] == [1, 3, 5, 7] and current.metadata["submodality"] == "RightIndexFinger"

    # Hold the reconstruction's storing back, to see downloads prepare.
    stored = threading.Event()
    original_save = facade.service.store.save

    def held_save(capture_id, write):
        assert stored.wait(20)
        return original_save(capture_id, write)

    monkeypatch.setattr(facade.service.store, "save", held_save)
    captured = client.capture(session_id)
    assert captured.status == "success" and len(captured.capture_ids) == 4
    print_id, wsq_id, depth_id, raw_id = captured.capture_ids
    assert client.download(print_id).status == "preparingDownload"
    assert client.download_info(print_id).status == "preparingDownload"
    stored.set()
    wait_for_download(client, print_id)

    downloaded = client.download(print_id)
    assert downloaded.status == "success"
    meta = downloaded.metadata
    assert meta["contentType"] == "image/png" and meta["submodality"] == "RightIndexFinger"
    assert meta["fingerPosition"] == 2
    assert float(meta["resolution"]["width"]) == pytest.approx(500.0)
    print_image = formats.decode_png(downloaded.sensor_data, what="print")
    assert print_image.dtype == np.uint8 and (meta["height"], meta["width"]) == print_image.shape

    # REST sees the same capture: same id, same print, the LEDs asked for.
    store_id = meta["applianceCaptureId"]
    record = http.get(f"/v1/captures/{store_id}").json()
    assert record["state"] == "succeeded" and record["leds"] == [1, 3, 5, 7] and record["finger"] == 2
    assert meta.get("nfiq2") == record["quality"]["nfiq2"] and meta["verdict"] == record["quality"]["verdict"]
    if importlib.util.find_spec("nbis") is not None:  # NIST's NFIQ 2 ships for x86-64 only
        assert isinstance(meta["nfiq2"], int) and 0 <= meta["nfiq2"] <= 100
    assert http.get(f"/v1/captures/{store_id}/fingerprint", params={"format": "png"}).content == downloaded.sensor_data

    # The info is the download's metadata without the data: every format's, size included.
    for format_id in (print_id, wsq_id, depth_id, raw_id):
        described, downloaded_too = client.download_info(format_id), client.download(format_id)
        assert described.status == "success" and described.sensor_data is None
        assert described.metadata == downloaded_too.metadata, format_id
    assert client.download_info(print_id).metadata["applianceCaptureId"] == store_id
    assert (client.download_info(print_id).metadata["height"],
            client.download_info(print_id).metadata["width"]) == print_image.shape

    small = client.thumbnail(print_id, 64)
    assert small.status == "success" and small.metadata["contentType"] == "image/png"
    assert max(formats.decode_png(small.sensor_data, what="thumbnail").shape) <= 64
    assert float(small.metadata["resolution"]["width"]) < 500

    wsq = client.download(wsq_id)
    assert wsq.metadata["contentType"] == "image/x-wsq"
    assert decode_wsq(wsq.sensor_data).shape == print_image.shape
    assert client.thumbnail(wsq_id, 32).metadata["contentType"] == "image/png"
    depth = client.download(depth_id)
    assert formats.decode_png(depth.sensor_data, what="depth").dtype == np.uint16
    assert "depthScaleMillimetres" in depth.metadata
    raw = client.download(raw_id)
    assert raw.metadata["contentType"] == "application/zip"
    names = zipfile.ZipFile(io.BytesIO(raw.sensor_data)).namelist()
    assert f"{store_id}/capture/capture.json" in names and f"{store_id}/capture/led7.png" in names
    assert client.thumbnail(raw_id, 64).status == "unsupported"
    refused = client.thumbnail(print_id, "large")
    assert refused.status == "badValue" and refused.bad_fields == ["maxSize"]

    assert client.unlock(session_id).status == "success"
    assert client.unregister(session_id).status == "success"

    # A deletion over REST removes it for WS-BD too.
    assert http.delete(f"/v1/captures/{store_id}").status_code == 204
    assert client.download(print_id).status == "invalidId"


def wait_for_download(client: WsbdClient, capture_id: str) -> None:
    for _ in range(600):
        if client.download_info(capture_id).status != "preparingDownload":
            return
        threading.Event().wait(0.05)
    raise AssertionError("the capture was never stored")


def test_cancel_during_a_capture_and_a_busy_sensor(rig):
    client, camera, facade, http = rig
    holder = ready_session(client)
    other = client.register().session_id
    camera.shut()
    answer = in_background(client.capture, holder)
    assert camera.waiting.wait(10)
    assert client.initialize(holder).status == "sensorBusy"
    assert client.capture(holder).status == "sensorBusy"
    assert client.lock(other).status == "lockHeldByAnother"
    assert client.steal_lock(other).status == "sensorBusy"
    assert client.cancel(other).status == "lockHeldByAnother"
    assert client.cancel(holder).status == "success"
    camera.gate.set()
    assert answer().status == "canceled"
    assert client.cancel(holder).status == "success"  # nothing left to cancel
    client.unregister(other)
    client.unregister(holder)


def test_a_sensor_failure_during_a_cancel_is_reported_with_it(rig):
    client, camera, facade, http = rig
    holder = ready_session(client)
    camera.shut(failure=CameraUnavailable("camera unplugged"))
    answer = in_background(client.capture, holder)
    assert camera.waiting.wait(10)
    assert client.cancel(holder).status == "success"
    camera.gate.set()
    failed = answer()
    assert failed.status == "canceledWithSensorFailure" and "camera unplugged" in failed.message
    assert client.capture(holder).status == "initializationNeeded"
    assert client.initialize(holder).status == "success"  # once the rig has reopened the camera
    client.unregister(holder)


def test_a_camera_that_stops_delivering_frames_is_a_sensor_timeout(rig):
    client, camera, facade, http = rig
    holder = ready_session(client)
    camera.shut()
    timed_out = client.capture(holder)
    assert timed_out.status == "sensorTimeout" and "camera_timeout" in timed_out.message
    camera.gate.set()
    assert client.initialize(holder).status == "success"

    # No frames within the advertised captureTimeout (here shorter than the grab's): the
    # capture is cancelled and answers sensorTimeout itself.
    configured = facade.settings
    facade.settings = configured.model_copy(update={"capture_timeout_s": 0.1})
    try:
        camera.shut()
        late = client.capture(holder)
        assert late.status == "sensorTimeout" and "no frames within 0.1 s" in late.message
    finally:
        facade.settings = configured
        camera.gate.set()
    client.unregister(holder)


def test_statuses_of_requests_out_of_order(rig):
    client, camera, facade, http = rig
    session = client.register().session_id
    assert client.capture(session).status == "lockNotHeld"
    assert client.capture(str(uuid.uuid4())).status == "invalidId"
    assert client.lock("not-a-session").status == "invalidId"
    assert client.download(str(uuid.uuid4())).status == "invalidId"
    # Ids no capture has, with characters XML cannot carry, and sizes that are no number:
    # a result document each, never a 500.
    for odd in ("%01", "%00", "%1b", "%EF%BF%BE"):
        assert client.download(odd).status == "invalidId"
    for size in ("%C2%B2", "9" * 5000):
        assert client.thumbnail(str(uuid.uuid4()), size).status == "badValue"
    assert client.lock(session).status == "success"
    facade.initialized = False  # as after a restart: nobody has initialized the sensor
    assert client.capture(session).status == "initializationNeeded"
    assert client.get_configuration(session).status == "initializationNeeded"
    assert client.set_configuration(session, FINGER).status == "initializationNeeded"
    assert client.initialize(session).status == "success"

    unknown = client.set_configuration(session, {"shutterSound": True})
    assert unknown.status == "noSuchParameter" and unknown.bad_fields == ["shutterSound"]
    bad = client.set_configuration(session, {"leds": [1, 9], "submodality": "Nose", "outputFormat": "printPng"})
    assert bad.status == "badValue" and bad.bad_fields == ["leds", "submodality"]
    tiny = client.set_configuration(session, {"exposureMicroseconds": 1e-300})  # REST's floor holds here too
    assert tiny.status == "badValue" and tiny.bad_fields == ["exposureMicroseconds"]
    untyped = client.call("POST", f"/configure/{session}", content=b"<configuration",
                          headers={"Content-Type": "application/xml"})
    assert untyped.status == "failure" and "well-formed" in untyped.message
    form = client.call("POST", f"/configure/{session}", content=b"a=b",
                       headers={"Content-Type": "application/x-www-form-urlencoded"})
    assert form.status == "failure"
    assert client.call("GET", "/info", headers={"Accept": "text/xml"}).http.headers["content-type"].startswith("text/xml")
    # A body over 64 KiB was a 413 problem+json, which no WS-BD client reads: by its length,
    # and as a chunked body that grows past the limit.
    padded = client.configuration(FINGER).replace(b"<configuration", b"<!--" + b" " * 70_000 + b"-->\n<configuration", 1)
    too_large = client.call("POST", f"/configure/{session}", content=padded, headers={"Content-Type": "application/xml"})
    chunked = client.call("POST", f"/configure/{session}", content=iter([padded[:40_000], padded[40_000:]]),
                          headers={"Content-Type": "application/xml"})
    for refused in (too_large, chunked):
        assert refused.status == "failure" and "limited to 65536 bytes" in refused.message
    client.unregister(session)


def test_two_sessions_contend_for_the_lock_and_steal_it_after_the_prevention_period(rig, session_clock):
    client, camera, facade, http = rig
    clock = session_clock
    first, second = client.register().session_id, client.register().session_id
    try:
        assert client.lock(first).status == "success"
        assert client.lock(first).status == "success"
        assert client.lock(second).status == "lockHeldByAnother"
        assert client.unlock(second).status == "lockHeldByAnother"
        assert client.initialize(second).status == "lockHeldByAnother"
        clock.now += 9.0
        refused = client.steal_lock(second)
        assert refused.status == "failure" and "10 s" in refused.message
        clock.now += 1.5
        assert client.steal_lock(second).status == "success"
        assert client.initialize(first).status == "lockHeldByAnother"
        assert client.lock(first).status == "lockHeldByAnother"
        assert client.unlock(second).status == "success"
        assert client.lock(first).status == "success"
    finally:
        for session in (first, second):
            client.unregister(session)


def test_sessions_expire_and_the_least_recently_used_is_dropped(rig, session_clock):
    client, camera, facade, http = rig
    clock = session_clock
    oldest, middle, newest = (client.register().session_id for _ in range(3))  # the table holds 3
    clock.now += 1
    assert client.lock(oldest).status == "success"  # oldest is now the most recently used
    fourth = client.register().session_id
    assert client.lock(middle).status == "invalidId"  # dropped
    assert client.lock(newest).status == "lockHeldByAnother"  # still registered
    clock.now += 601  # past the inactivity timeout
    for session in (oldest, newest, fourth):
        assert client.lock(session).status == "invalidId"
    assert facade.sessions.lock_holder is None


def test_keys_namespace_prefix_and_a_camera_without_exposure_control(tmp_path):
    keys = KeyFile(tmp_path / "api-keys.json")
    operator, _ = keys.add("kiosk", "operator")
    reader, _ = keys.add("audit", "reader")
    extra = {"wsbd": {"namespace": SP500_288_V1, "prefix": "/bws", "auto_drop_lru_sessions": False,
                      "maximum_sessions": 1},
             "camera": {"exposure_control": False}}
    with wsbd_server(tmp_path, extra) as (client, camera, facade, http):
        anonymous = client.register()
        assert anonymous.status == "failure" and "X-API-Key" in anonymous.message
        # The key before the body: a keyless body over the limit was told its size.
        oversized = client.call("POST", "/register", content=b" " * 200_000, headers={"Content-Type": "application/xml"})
        assert oversized.status == "failure" and "X-API-Key" in oversized.message, oversized.message
        http.headers["X-API-Key"] = reader
        assert client.info().status == "success"
        assert "reader key" in client.register().message
        http.headers["X-API-Key"] = operator
        session = client.register().session_id
        full = client.register()
        assert full.status == "failure" and "1 sessions" in full.message
        client.lock(session)
        client.initialize(session)
        refused = client.set_configuration(session, {"exposureMicroseconds": 2000.0})
        assert refused.status == "unsupported" and refused.bad_fields == ["exposureMicroseconds"]
        assert client.info().metadata["exposureMicroseconds"]["readOnly"] == "true"


def test_the_led_controller_unplugged_is_a_sensor_failure(tmp_path):
    link = {"ack_timeout_ms": 100, "retries": 1, "heartbeat_ms": 50, "reconnect_initial_ms": 20,
            "reconnect_max_ms": 100}
    with PtyFirmwareEmulator(FirmwareIdentity(led_count=7)) as emulator:
        extra = {"leds": {"backend": "serial", "port": emulator.port, **link},
                 "wsbd": {"initialization_timeout_s": 0.5}}
        with wsbd_server(tmp_path, extra) as (client, camera, facade, http):
            holder = ready_session(client)
            emulator.unplug()
            failed = client.capture(holder)
            assert failed.status == "sensorFailure" and "controller" in failed.message
            assert not emulator.lit()
            assert client.capture(holder).status == "initializationNeeded"
            unplugged = client.initialize(holder)
            assert unplugged.status == "sensorFailure" and "rig fault" in unplugged.message
