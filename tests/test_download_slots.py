"""Concurrent file downloads: a few are built at once, the others wait holding no worker
thread, and the rest of the API keeps answering."""

from __future__ import annotations

import io
import socket
import threading
import time
import uuid
import zipfile

import httpx

from appliance.api import downloads
from appliance.config import AppConfig
from tests.conftest import SMALL_RIG, deep_merge, private_state
from tests.inprocess_server import build_service, serving
from tests.service_process import running_daemon, wait_for_job
from tests.wsbd_client import WsbdClient


def zipped_files(body: bytes) -> dict[str, bytes]:
    with zipfile.ZipFile(io.BytesIO(body)) as archive:
        return {name: archive.read(name) for name in archive.namelist()}


def test_downloads_beyond_the_slots_wait_then_get_503_while_the_api_answers(tmp_path, monkeypatch):
    # Sixty concurrent capture zips took the daemon to 1.2 GB and /v1/status to 2.4 s: each
    # was built whole in memory on one of Starlette's 40 worker threads.
    config = AppConfig(**deep_merge(deep_merge(SMALL_RIG, private_state(tmp_path)),
                                    {"api": {"download_slots": 2, "download_wait_s": 1.0}}))
    building, release = threading.Semaphore(0), threading.Event()
    real_write_zip = downloads.write_zip

    def slow_write_zip(*arguments, **options):
        building.release()
        release.wait(30)
        return real_write_zip(*arguments, **options)

    with serving(build_service(config)) as base, httpx.Client(base_url=base, timeout=60) as client:
        capture = wait_for_job(client, client.post("/v1/captures", json={}).headers["location"])
        zip_url = f"/v1/captures/{capture['id']}/capture.zip"
        expected = zipped_files(client.get(zip_url).content)
        monkeypatch.setattr(downloads, "write_zip", slow_write_zip)
        answers: list[httpx.Response] = []

        def download() -> None:
            with httpx.Client(base_url=base, timeout=60) as own:
                answers.append(own.get(zip_url))

        downloaders = [threading.Thread(target=download) for _ in range(6)]
        for downloader in downloaders:
            downloader.start()
        assert building.acquire(timeout=10) and building.acquire(timeout=10)  # two are built...
        assert not building.acquire(timeout=0.5)  # ...and no third
        assert client.get("/v1/status").status_code == 200
        assert client.get(f"/v1/captures/{capture['id']}").status_code == 200
        # WS-BD clients are told in WS-BD's words (HTTP 200, a result document): ask later.
        assert WsbdClient(client).download(str(uuid.uuid4())).status == "preparingDownload"
        threading.Timer(1.0, release.set).start()  # the waiting four have given up by then
        for downloader in downloaders:
            downloader.join(30)
    statuses = sorted(answer.status_code for answer in answers)
    assert statuses == [200, 200, 503, 503, 503, 503], statuses
    busy = next(answer for answer in answers if answer.status_code == 503)
    assert busy.headers["content-type"] == "application/problem+json" and busy.headers["retry-after"] == "1"
    assert busy.json()["type"].endswith("/downloads_busy")
    assert all(zipped_files(answer.content) == expected for answer in answers if answer.status_code == 200)


def test_a_client_that_stops_reading_a_download_is_dropped_and_frees_its_slot(write_config):
    # A slot is held while the file is sent: a client that never read held it for good,
    # and with every slot so held no download was answered again.
    config = write_config({"api": {"download_slots": 1, "download_wait_s": 20, "download_send_timeout_s": 1}})
    with running_daemon(config) as daemon, httpx.Client(base_url=daemon.base, timeout=60) as client:
        capture = wait_for_job(client, client.post("/v1/captures", json={}).headers["location"])
        zip_url = f"/v1/captures/{capture['id']}/capture.zip"
        host, port = daemon.base.removeprefix("http://").split(":")
        stalled = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # before connecting: a small window
        try:
            stalled.connect((host, int(port)))
            stalled.sendall(f"GET {zip_url} HTTP/1.1\r\nHost: {host}\r\n\r\n".encode())  # and never reads
            time.sleep(0.5)
            started = time.monotonic()
            answer = client.get(zip_url)
            waited_s = time.monotonic() - started
        finally:
            stalled.close()
        assert answer.status_code == 200 and waited_s < 15, (answer.status_code, waited_s)
        assert client.get("/v1/status").status_code == 200
    assert "client too slow" in daemon.output and "a response was cut short" in daemon.output
    assert "ERROR" not in daemon.output and "Traceback" not in daemon.output, daemon.output[-3000:]
