"""Daemon life on a real process: readiness and watchdog over a fake NOTIFY_SOCKET, SIGTERM
during a capture, SIGHUP reload, and kill -9 in the middle of a store write."""

import asyncio
import os
import shutil
import signal
import socket
import stat
import tempfile
import threading
import time

import httpx
import pytest
import uvicorn
import yaml

from appliance.api.server import ApplianceServer
from appliance.commands.serve import listening_socket
from appliance.config import AppConfig
from appliance.errors import ConfigError
from appliance.service.sd_notify import Notifier
from tests import service_process
from tests.conftest import SMALL_RIG, deep_merge, private_state
from tests.service_process import Daemon, running_daemon, wait_for_job, wait_healthy_through


@pytest.fixture
def notify_socket():
    """A datagram socket playing systemd's part; yields (socket, path)."""
    folder = tempfile.mkdtemp(prefix="notify-")  # short: unix socket paths are limited to 108 bytes
    path = os.path.join(folder, "notify")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(0.2)
    yield sock, path
    sock.close()
    os.unlink(path)
    os.rmdir(folder)


def messages_until(sock, predicate, timeout_s: float) -> list[str]:
    received: list[str] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            received.append(sock.recv(4096).decode())
        except socket.timeout:
            continue
        if predicate(received):
            return received
    raise TimeoutError(f"expected message not received; got {received}")


def test_ready_then_watchdog_then_stopping(write_config, notify_socket):
    sock, path = notify_socket
    daemon = Daemon(write_config(), env={"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "200000"})
    try:
        received = messages_until(sock, lambda got: any("READY=1" in m for m in got), 30)
        # READY only once the API listens: it must answer right away.
        assert httpx.get(daemon.base + "/healthz", timeout=2).status_code == 200
        assert "STATUS=serving; rig idle" in received[-1]
        pings = messages_until(sock, lambda got: sum(m == "WATCHDOG=1" for m in got) >= 3, 5)
        assert pings.count("WATCHDOG=1") >= 3
        daemon.signal(signal.SIGTERM)
        messages_until(sock, lambda got: any("STOPPING=1" in m for m in got), 10)
        assert daemon.wait(15) == 0
    finally:
        daemon.stop()


class _Service:
    """Just what ApplianceServer.on_tick reads from a CaptureService."""

    def __init__(self, alive: bool) -> None:
        self.hardware_alive = alive
        self.rig_state = "idle"
        self.probed = threading.Event()
        self.probed.set()


@pytest.mark.parametrize("alive, pings", [(True, True), (False, False)])
def test_watchdog_pings_only_while_the_hardware_thread_lives(notify_socket, alive, pings):
    sock, path = notify_socket
    notifier = Notifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "100000"})
    server = ApplianceServer(uvicorn.Config(app=None), service=_Service(alive), keyring=None,
                             notifier=notifier, load_config=None, streams_end=asyncio.Event())
    server.started = True
    asyncio.run(server.on_tick(1))
    received = messages_until(sock, lambda got: got, 2)
    assert "READY=1" in received[0]
    try:
        got_ping = "WATCHDOG=1" in sock.recv(4096).decode()
    except socket.timeout:
        got_ping = False
    assert got_ping == pings


def test_abstract_notify_socket_address():
    assert Notifier({"NOTIFY_SOCKET": "@sd/notify"}).address == "\0sd/notify"
    assert not Notifier({}).enabled and not Notifier({}).send(READY="1")
    assert Notifier({"WATCHDOG_USEC": "1000000", "WATCHDOG_PID": "1"}).watchdog_interval_s is None


def test_sigterm_during_a_capture_cancels_it_and_exits_cleanly(write_config):
    config_path = write_config({"daemon": {"stop_timeout_s": 5}, "camera": {"frame_rate_hz": 5}})
    with running_daemon(config_path) as daemon:
        client = httpx.Client(base_url=daemon.base, timeout=10)
        url = client.post("/v1/captures").headers["location"]
        deadline = time.monotonic() + 20
        while client.get(url).json()["state"] != "running":
            assert time.monotonic() < deadline
            time.sleep(0.02)
        started = time.monotonic()
        daemon.signal(signal.SIGTERM)
        assert daemon.wait(15) == 0
        assert time.monotonic() - started < 5 + 2
    assert "hardware released: LEDs off, camera closed" in daemon.output
    assert "Traceback" not in daemon.output


def test_sighup_reloads_retention_and_keeps_a_good_config_on_a_bad_one(write_config):
    config_path = write_config({"store": {"keep_captures": 50}})
    with running_daemon(config_path) as daemon:
        status = lambda: httpx.get(daemon.base + "/v1/status").json()["store"]["retention"]
        assert status()["keep_captures"] == 50
        data = yaml.safe_load(config_path.read_text())
        data["store"]["keep_captures"] = 7
        data["api"]["port"] = 1  # not safe to reload: reported, not applied
        config_path.write_text(yaml.safe_dump(data))
        daemon.signal(signal.SIGHUP)
        deadline = time.monotonic() + 10
        while status()["keep_captures"] != 7:
            assert time.monotonic() < deadline
            time.sleep(0.1)
        config_path.write_text("store: {keep_captures: -3}\n")
        daemon.signal(signal.SIGHUP)
        time.sleep(0.5)
        assert status()["keep_captures"] == 7
        assert httpx.get(daemon.base + "/healthz").status_code == 200
    assert "api.port take effect only after a restart" in daemon.output
    assert "configuration not reloaded" in daemon.output


def test_kill_9_during_a_store_write_then_restart(write_config, tmp_path):
    config_path = write_config()
    store = tmp_path / "store"
    with running_daemon(config_path) as daemon:
        client = httpx.Client(base_url=daemon.base, timeout=30)
        earlier = wait_for_job(client, client.post("/v1/captures").headers["location"])
        assert earlier["state"] == "succeeded"
        earlier_depth = client.get(f"/v1/captures/{earlier['id']}/depth").content
        killed_mid_write = False
        for _ in range(5):  # the write takes tens of ms; try a few captures to land in it
            url = client.post("/v1/captures").headers["location"]
            polls = 0
            while not killed_mid_write:
                if any(name.startswith(".incomplete-") for name in os.listdir(store)):
                    daemon.process.send_signal(signal.SIGKILL)
                    killed_mid_write = True
                polls += 1
                if polls % 500 == 0 and client.get(url).json()["state"] != "running" and polls > 2000:
                    break
            if killed_mid_write:
                break
        daemon.wait(10)
    assert killed_mid_write, "never caught the store mid-write"
    assert any(name.startswith(".incomplete-") for name in os.listdir(store))
    with running_daemon(config_path) as restarted:
        client = httpx.Client(base_url=restarted.base, timeout=30)
        status = client.get("/v1/status").json()
        assert status["store"]["removed_leftovers"]
        assert not any(name.startswith((".incomplete-", ".deleting-")) for name in os.listdir(store))
        listed = client.get("/v1/captures", params={"limit": 100}).json()["items"]
        interrupted = [item for item in listed if item["state"] != "succeeded"]
        assert [(item["id"], item["error"]["type"]) for item in interrupted] == [
            (httpx.URL(url).path.rsplit("/", 1)[1], "interrupted_by_restart")]
        for item in listed:
            assert client.get(f"/v1/captures/{item['id']}/depth").status_code == (409 if item in interrupted else 200)
        assert client.get(f"/v1/captures/{earlier['id']}/depth").content == earlier_depth
    assert "removed 1 leftovers of interrupted writes" in restarted.output


def test_a_taken_port_is_never_mistaken_for_the_daemon(write_config, monkeypatch):
    """Another server that takes the daemon's port first answers /healthz 200 too: the
    daemon exits 2 ("the port is in use") and the tests' helper starts it again on another
    port instead of handing the test the stranger."""
    stranger = uvicorn.Server(uvicorn.Config(_healthy_app, host="127.0.0.1", port=0, log_config=None))
    thread = threading.Thread(target=stranger.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 10
    while not stranger.started:
        assert time.monotonic() < deadline
        time.sleep(0.02)
    taken = stranger.servers[0].sockets[0].getsockname()[1]
    try:
        ports, any_free = iter([taken]), service_process.free_port
        monkeypatch.setattr(service_process, "free_port", lambda: next(ports, None) or any_free())
        with running_daemon(write_config()) as daemon:
            assert daemon.port != taken
            assert httpx.get(daemon.base + "/v1/status", timeout=5).json()["versions"]
    finally:
        stranger.should_exit = True
        thread.join(10)


async def _healthy_app(scope, receive, send):
    """An ASGI app that answers every request 200, as any other daemon's /healthz would."""
    if scope["type"] != "http":
        return
    await send({"type": "http.response.start", "status": 200, "headers": [(b"content-type", b"application/json")]})
    await send({"type": "http.response.body", "body": b'{"status": "ok", "hardware_thread": "alive"}'})


def test_a_second_daemon_on_the_same_store_is_refused_and_the_first_keeps_its_job(write_config):
    # It used to report the first one's running job as interrupted, delete its half-written
    # capture and make it fail to store ("... exists already"): the capture was lost.
    config = write_config()
    with running_daemon(config) as first, httpx.Client(base_url=first.base, timeout=30) as client:
        job = client.post("/v1/captures", json={}).headers["location"]
        second = Daemon(config)
        try:
            assert second.wait(30) == 2
            assert "is in use by another appliance daemon" in second.output
        finally:
            second.stop()
        assert wait_for_job(client, job)["state"] == "succeeded"


def test_a_served_unix_socket_is_not_taken_over_and_a_stale_one_is(write_config, tmp_path):
    folder = tempfile.mkdtemp(prefix="uds-")  # unix socket paths are limited to 108 bytes
    path = os.path.join(folder, "api.sock")
    first = Daemon(write_config({"api": {"unix_socket": path}}))
    try:
        transport = httpx.HTTPTransport(uds=path, retries=50)
        with httpx.Client(transport=transport, base_url="http://appliance", timeout=30) as client:
            wait_healthy_through(client, first)
            # Another daemon, on a store of its own, must not unlink the socket the first serves.
            other_store = {"store": {"path": str(tmp_path / "other-store")}, "api": {"unix_socket": path}}
            second = Daemon(write_config(other_store, name="other.yaml"))
            assert second.wait(30) == 2 and "is served by another process" in second.output
            assert client.get("/healthz").status_code == 200
        first.stop()
        # The first is gone; its socket file, left behind as SIGKILL leaves it, is taken over.
        if not os.path.exists(path):
            stale = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            stale.bind(path)
            stale.close()
        assert stat.S_ISSOCK(os.stat(path).st_mode)
        third = Daemon(write_config(other_store, name="other.yaml"))
        try:
            with httpx.Client(transport=httpx.HTTPTransport(uds=path), base_url="http://appliance", timeout=5) as client:
                wait_healthy_through(client, third)
        finally:
            third.stop()
    finally:
        first.stop()
        shutil.rmtree(folder, ignore_errors=True)


def test_a_unix_socket_too_busy_to_answer_is_not_taken_over(tmp_path):
    # Every failed connection counted as stale: a daemon whose backlog was full at that
    # instant (EAGAIN) had its socket unlinked under it.
    folder = tempfile.mkdtemp(prefix="uds-")
    path = os.path.join(folder, "api.sock")
    config = AppConfig(**deep_merge(deep_merge(SMALL_RIG, private_state(tmp_path)), {"api": {"unix_socket": path}}))
    busy = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    queued = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        busy.bind(path)
        busy.listen(0)
        queued.connect(path)  # the backlog is full now; it is never accepted
        with pytest.raises(ConfigError, match="is not free: it cannot be checked"):
            listening_socket(config, "127.0.0.1", 0)
        assert os.path.exists(path)
    finally:
        queued.close()
        busy.close()
        shutil.rmtree(folder, ignore_errors=True)


def test_sigterm_with_live_streams_open_ends_them_and_exits_at_once(write_config):
    # The operator page always holds the preview and the event stream: uvicorn waited out
    # its graceful timeout for them (stop_timeout_s / 2, 5 s), then logged their
    # cancellation as ERROR tracebacks.
    config_path = write_config({"daemon": {"stop_timeout_s": 10}})
    with running_daemon(config_path) as daemon:
        ended: dict[str, bool] = {}
        streaming = {path: threading.Event() for path in ("/v1/events", "/v1/preview.mjpeg")}

        def read_to_the_end(path: str) -> None:
            with httpx.Client(base_url=daemon.base, timeout=30) as client, client.stream("GET", path) as stream:
                for _ in stream.iter_bytes():
                    streaming[path].set()
                ended[path] = True  # the body ended cleanly, not with a broken connection

        readers = [threading.Thread(target=read_to_the_end, args=(path,), daemon=True) for path in streaming]
        for reader in readers:
            reader.start()
        for path, first_bytes in streaming.items():
            assert first_bytes.wait(30), f"{path} sent nothing"
        started = time.monotonic()
        daemon.signal(signal.SIGTERM)
        assert daemon.wait(15) == 0
        stopped_s = time.monotonic() - started
        for reader in readers:
            reader.join(5)
    assert stopped_s < 2.5, stopped_s
    assert ended == {"/v1/events": True, "/v1/preview.mjpeg": True}
    assert "ERROR" not in daemon.output and "Traceback" not in daemon.output, daemon.output[-2000:]
