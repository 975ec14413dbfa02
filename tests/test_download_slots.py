"""Concurrent file downloads: a few are built at once, the others wait holding no worker
thread, and the rest of the API keeps answering."""

from __future__ import annotations

import contextlib
import io
import signal
import socket
import threading
import time
import uuid
import zipfile

import httpx
import pytest
import yaml

from appliance.api import downloads
from appliance.config import AppConfig
from appliance.service.keys import KeyFile
from tests.conftest import SMALL_RIG, deep_merge, private_state
from tests.inprocess_server import build_service, serving
from tests.service_process import running_daemon, wait_for_job
from tests.wsbd_client import WsbdClient


def zipped_files(body: bytes) -> dict[str, bytes]:
    with zipfile.ZipFile(io.BytesIO(body)) as archive:
        return {name: archive.read(name) for name in archive.namelist()}


class SlowZips:
    """``downloads.write_zip`` held until ``release``, counting the zips begun."""

    def __init__(self, monkeypatch) -> None:
        self.begun, self.release = threading.Semaphore(0), threading.Event()
        self.count = 0
        real = downloads.write_zip

        def slow(*arguments, **options):
            self.count += 1
            self.begun.release()
            self.release.wait(30)
            return real(*arguments, **options)

        monkeypatch.setattr(downloads, "write_zip", slow)


def keyed_service(tmp_path, slots: int, wait_s: float):
    config = AppConfig(**deep_merge(deep_merge(SMALL_RIG, private_state(tmp_path)),
                                    {"api": {"download_slots": slots, "download_wait_s": wait_s}}))
    key, _ = KeyFile(config.api.keys_file).add("kiosk", "operator")
    return build_service(config), {"X-API-Key": key}


def test_downloads_beyond_the_slots_wait_then_get_503_while_the_api_answers(tmp_path, monkeypatch):
    # Sixty concurrent capture zips took the daemon to about 1 GB and /v1/status to 2.4 s:
    # each was built whole in memory on one of Starlette's 40 worker threads.
    service, key = keyed_service(tmp_path, slots=2, wait_s=1.0)
    with serving(service) as base, httpx.Client(base_url=base, headers=key, timeout=60) as client:
        capture = wait_for_job(client, client.post("/v1/captures", json={}).headers["location"])
        zip_url = f"/v1/captures/{capture['id']}/capture.zip"
        expected = zipped_files(client.get(zip_url).content)
        zips = SlowZips(monkeypatch)
        answers: list[httpx.Response] = []

        def download() -> None:
            with httpx.Client(base_url=base, headers=key, timeout=60) as own:
                answers.append(own.get(zip_url))

        downloaders = [threading.Thread(target=download) for _ in range(6)]
        for downloader in downloaders:
            downloader.start()
        assert zips.begun.acquire(timeout=10) and zips.begun.acquire(timeout=10)  # two are built...
        assert not zips.begun.acquire(timeout=0.5)  # ...and no third
        # What is not a file download takes no slot: it is answered at once. (A 405, a
        # WS-BD download's info, a WS-BD download without a key waited 30 s, then got 503
        # or "preparingDownload".)
        wsbd, keyless_wsbd = WsbdClient(client), WsbdClient(httpx.Client(base_url=base, timeout=60))
        started = time.monotonic()
        assert client.get("/v1/status").status_code == 200
        assert client.get(f"/v1/captures/{capture['id']}").status_code == 200
        assert client.get(f"/v1/captures/{capture['id']}/cancel").status_code == 405
        assert wsbd.download_info(str(uuid.uuid4())).status == "invalidId"
        assert keyless_wsbd.download(str(uuid.uuid4())).status == "failure"
        assert time.monotonic() - started < 0.9
        # WS-BD clients are told in WS-BD's words (HTTP 200, a result document): ask later.
        assert wsbd.download(str(uuid.uuid4())).status == "preparingDownload"
        threading.Timer(1.0, zips.release.set).start()  # the waiting four have given up by then
        for downloader in downloaders:
            downloader.join(30)
    statuses = sorted(answer.status_code for answer in answers)
    assert statuses == [200, 200, 503, 503, 503, 503], statuses
    busy = next(answer for answer in answers if answer.status_code == 503)
    assert busy.headers["content-type"] == "application/problem+json" and busy.headers["retry-after"] == "1"
    assert busy.json()["type"].endswith("/downloads_busy")
    assert all(zipped_files(answer.content) == expected for answer in answers if answer.status_code == 200)


def test_a_download_whose_client_hangs_up_while_waiting_leaves_the_queue(tmp_path, monkeypatch):
    # Its file was built all the same once a slot came free, ahead of clients still waiting.
    service, key = keyed_service(tmp_path, slots=1, wait_s=10.0)
    with serving(service) as base, httpx.Client(base_url=base, headers=key, timeout=60) as client:
        capture = wait_for_job(client, client.post("/v1/captures", json={}).headers["location"])
        zip_url = f"/v1/captures/{capture['id']}/capture.zip"
        zips = SlowZips(monkeypatch)
        holder = threading.Thread(target=lambda: client.get(zip_url))
        holder.start()
        assert zips.begun.acquire(timeout=10)

        def hang_up() -> None:
            with httpx.Client(base_url=base, headers=key, timeout=0.3) as impatient:
                with contextlib.suppress(httpx.TimeoutException):
                    impatient.get(zip_url)

        impatient = [threading.Thread(target=hang_up) for _ in range(3)]
        for thread in impatient:
            thread.start()
        for thread in impatient:
            thread.join(10)
        time.sleep(0.3)  # the daemon has seen them go
        zips.release.set()
        holder.join(30)
        assert client.get(zip_url).status_code == 200
    assert zips.count == 2  # the holder's and the last one: none for the three that left


def slow_reader(daemon, url: str, *, bytes_per_s: float, stop: threading.Event) -> threading.Thread:
    """A client of ``url`` with a small receive window that reads at ``bytes_per_s`` (0: never)."""
    host, port = daemon.base.removeprefix("http://").split(":")
    reader = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    reader.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # before connecting: a small window
    reader.connect((host, int(port)))
    reader.sendall(f"GET {url} HTTP/1.1\r\nHost: {host}\r\n\r\n".encode())

    def read() -> None:
        with reader:
            reader.settimeout(0.5)
            while not stop.wait(0.1):
                if bytes_per_s:
                    try:
                        if not reader.recv(int(bytes_per_s / 10)):
                            return  # the daemon closed it
                    except (TimeoutError, OSError):
                        pass

    thread = threading.Thread(target=read, daemon=True)
    thread.start()
    return thread


@pytest.fixture(scope="module")
def one_slot_daemon(tmp_path_factory):
    """A daemon with one download slot that drops a client after 1 s without progress, and
    one stored capture: shared by the slow-client cases (each leaves the slot free)."""
    folder = tmp_path_factory.mktemp("one_slot")
    data = deep_merge(deep_merge(SMALL_RIG, private_state(folder)),
                      {"api": {"download_slots": 1, "download_wait_s": 20, "download_send_timeout_s": 1}})
    config = folder / "config.yaml"
    config.write_text(yaml.safe_dump(data), encoding="utf-8")
    with running_daemon(config) as daemon, httpx.Client(base_url=daemon.base, timeout=60) as client:
        capture = wait_for_job(client, client.post("/v1/captures", json={}).headers["location"])
        yield daemon, client, capture["id"]


# A slot is held while the file is sent: a client that never read held it for good, one
# answer sent as a single message (an .npy) was copied whole into the server's buffer and
# the client never dropped, and a client reading 20 kB/s kept its slot for minutes; with
# every slot so held no download was answered again.
@pytest.mark.parametrize("path, bytes_per_s", [("capture.zip", 0), ("normals?format=npy", 0), ("capture.zip", 20_000)])
def test_a_client_too_slow_for_its_download_is_dropped_and_frees_its_slot(one_slot_daemon, path, bytes_per_s):
    daemon, client, capture_id = one_slot_daemon
    logged_before = len(daemon.output)
    stop = threading.Event()
    url = f"/v1/captures/{capture_id}/{path}"
    reader = slow_reader(daemon, url, bytes_per_s=bytes_per_s, stop=stop)
    try:
        time.sleep(0.5)
        started = time.monotonic()
        answer = client.get(url)
        waited_s = time.monotonic() - started
    finally:
        stop.set()
        reader.join(5)
    assert answer.status_code == 200 and waited_s < 15, (answer.status_code, waited_s)
    assert client.get("/v1/status").status_code == 200
    logged = daemon.output[logged_before:]
    assert "the download was cut short" in logged and "a response was cut short" in logged, logged
    assert "ERROR" not in logged and "Traceback" not in logged, logged[-3000:]


def test_sigterm_answers_the_downloads_waiting_for_a_slot_and_exits_cleanly(write_config):
    # Cancelled by the shutdown, 34 waiting downloads logged tracebacks and got 500s.
    config = write_config({"api": {"download_slots": 1, "download_wait_s": 60}, "daemon": {"stop_timeout_s": 5}})
    stop = threading.Event()
    answers: list[int] = []
    with running_daemon(config) as daemon, httpx.Client(base_url=daemon.base, timeout=60) as client:
        capture = wait_for_job(client, client.post("/v1/captures", json={}).headers["location"])
        url = f"/v1/captures/{capture['id']}/capture.zip"
        reader = slow_reader(daemon, url, bytes_per_s=0, stop=stop)

        def wait_for_a_slot() -> None:
            with httpx.Client(base_url=daemon.base, timeout=60) as own:
                try:
                    answers.append(own.get(url).status_code)
                except httpx.TransportError:
                    answers.append(0)  # the connection closed with the daemon

        waiting = [threading.Thread(target=wait_for_a_slot) for _ in range(5)]
        for thread in waiting:
            thread.start()
        time.sleep(1.0)
        started = time.monotonic()
        daemon.signal(signal.SIGTERM)
        assert daemon.wait(15) == 0
        stopped_s = time.monotonic() - started
        stop.set()
        for thread in waiting + [reader]:
            thread.join(10)
    assert stopped_s < 5 + 2 and set(answers) <= {503, 0} and 503 in answers, (stopped_s, answers)
    assert "ERROR" not in daemon.output and "Traceback" not in daemon.output, daemon.output[-3000:]
