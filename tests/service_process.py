"""Run the real daemon (``python -m appliance serve``) on a free loopback port for a test."""

from __future__ import annotations

import contextlib
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

import httpx

from tests.conftest import subprocess_env


# What the daemon logs when its port is taken (appliance.commands.serve).
PORT_IN_USE = "the port is in use"
PORT_ATTEMPTS = 3


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class Daemon:
    """A daemon child process; its combined output is collected as it runs."""

    def __init__(self, config_path: Path, *, env: dict[str, str] | None = None, port: int | None = None,
                 launcher: Sequence[str] = ()) -> None:
        self.port = port or free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        # ``launcher``: interpreter arguments that start the daemon's own (``-m tests.write_execute``).
        self.process = subprocess.Popen(
            [sys.executable, *launcher, "-m", "appliance", "--config", str(config_path), "serve", "--port",
             str(self.port)],
            env=subprocess_env(env),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
        )
        self._lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.process.stdout:
            self._lines.append(line.decode(errors="replace"))

    @property
    def output(self) -> str:
        return "".join(self._lines)

    def wait_healthy(self, timeout_s: float = 30.0) -> None:
        """Until this daemon says it has bound its port and ``/healthz`` answers.

        The port is free when ``free_port`` picks it, not necessarily when the daemon binds
        it: a daemon of another test session can take it in between, and its ``/healthz``
        would pass for this one's (the likely cause of a fuzzing run, under other sessions'
        suites, that found "its" daemon open without keys).
        Only this process's own "serving on http://HOST:PORT with LEDs ..." line tells the
        two apart.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            if self.process.poll() is not None:
                self._reader.join(2)
                raise RuntimeError(f"service exited with {self.process.returncode}: {self.output}")
            try:
                bound = f":{self.port} with LEDs" in self.output
                if bound and httpx.get(self.base + "/healthz", timeout=1.0).status_code == 200:
                    return
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                raise TimeoutError(f"service did not come up: {self.output}")
            time.sleep(0.1)

    def signal(self, signum: int) -> None:
        self.process.send_signal(signum)

    def wait(self, timeout_s: float) -> int:
        code = self.process.wait(timeout=timeout_s)
        self._reader.join(2)
        return code

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self._reader.join(2)


def wait_healthy_through(client: httpx.Client, daemon: Daemon, timeout_s: float = 30.0) -> None:
    """Until ``/healthz`` answers 200 through ``client`` (a daemon on a unix socket, whose
    own ``wait_healthy`` knows only its port)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            if client.get("/healthz").status_code == 200:
                return
        except httpx.TransportError:
            pass
        assert time.monotonic() < deadline and daemon.process.poll() is None, daemon.output
        time.sleep(0.1)


@contextlib.contextmanager
def running_daemon(
    config_path: Path, *, env: dict[str, str] | None = None, timeout_s: float = 30.0, port: int | None = None,
    launcher: Sequence[str] = (),
) -> Iterator[Daemon]:
    """Start the daemon (on ``port``, else a free one), wait until ``/healthz`` answers, yield it, stop it.

    A free port that another process takes before the daemon binds it gets the daemon's
    exit 2 ("the port is in use"): then it starts again on another."""
    for attempt in range(PORT_ATTEMPTS):
        daemon = Daemon(config_path, env=env, port=port, launcher=launcher)
        try:
            daemon.wait_healthy(timeout_s)
            break
        except RuntimeError:
            daemon.stop()
            if port is not None or PORT_IN_USE not in daemon.output or attempt == PORT_ATTEMPTS - 1:
                raise
    try:
        yield daemon
    finally:
        daemon.stop()


@contextlib.contextmanager
def running_service(config_path: Path, *, env: dict[str, str] | None = None, timeout_s: float = 30.0) -> Iterator[str]:
    """Like ``running_daemon`` but yields only the base URL."""
    with running_daemon(config_path, env=env, timeout_s=timeout_s) as daemon:
        yield daemon.base


def wait_for_job(client: httpx.Client, url: str, timeout_s: float = 60.0) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        record = client.get(url).json()
        if record["state"] in ("succeeded", "failed", "cancelled"):
            return record
        time.sleep(0.1)
    raise TimeoutError(f"job {url} did not finish")


class MjpegReader(threading.Thread):
    """Reads ``/v1/preview.mjpeg`` as the operator page does until told to stop; ``frames``
    holds the frame numbers received and ``times`` when (``time.monotonic()``)."""

    def __init__(self, base: str, headers: dict[str, str] | None = None) -> None:
        super().__init__(daemon=True)
        self.base = base
        self.headers = headers or {}
        self.frames: list[int] = []
        self.times: list[float] = []
        self.stop = threading.Event()

    def run(self) -> None:
        try:
            with httpx.Client(base_url=self.base, headers=self.headers, timeout=30) as client, \
                    client.stream("GET", "/v1/preview.mjpeg") as s:
                for line in s.iter_lines():
                    if line.startswith("X-Preview-Frame: "):
                        self.frames.append(int(line.split(": ")[1]))
                        self.times.append(time.monotonic())
                    if self.stop.is_set():
                        return
        except httpx.TransportError:
            # Told to stop, the reader may see the daemon close the stream before its next frame.
            if not self.stop.is_set():
                raise
