"""Latency of ``GET /v1/status`` (and ``GET /healthz``) as one client sees it, against the
real daemon on loopback (with an API key), in five phases: idle; while 20 other clients
poll status as fast as they can; with the operator page open (its MJPEG preview and its
event stream followed); with the page open while captures run back to back; and
``/healthz`` while clients without a key POST 60 MB bodies; and ``/v1/status`` while three
times as many clients download a capture's zip again and again (with the daemon's peak
resident memory: every download is built whole in memory).

The figure is that of a probe: one client in a process of its own that sends a request,
waits for the answer, sleeps ``--interval-ms`` and goes again, as a page polling status
does. Every load (the page, the pollers, the flood) runs in processes of their own too,
so that no load competes with the probe for its own interpreter's GIL: what the probe
measures is the daemon. Each phase runs ``--runs`` times; the table gives the median over
runs of each run's p50 and p99 (and the largest max).

If the event loop ever waited on a frame grab, a preview frame or a numpy solve, the p99
of the busy phases would jump to that wait; if the daemon read bodies before checking the
key, the flood would push ``/healthz`` towards the time to receive 60 MB.

Run from the repository with the test extras installed (it starts the daemon through
``tests/service_process.py`` and uses httpx)::

    .venv/bin/pip install -e '.[test]'
    .venv/bin/python -m bench.status_latency [--seconds 5] [--runs 3] [--clients 20] [--config CONFIG]
"""

from __future__ import annotations

import argparse
import asyncio
import multiprocessing
import multiprocessing.synchronize
import os
import statistics
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

import httpx
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from appliance.service.keys import KeyFile  # noqa: E402
from tests.service_process import MjpegReader, running_daemon, wait_for_job  # noqa: E402

FLOOD_BODY_BYTES = 60 * 1024 * 1024


def cpu_seconds(pid: int) -> float:
    """User plus system CPU time of process ``pid`` so far (Linux ``/proc``)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def probe(base: str, path: str, headers: dict[str, str], seconds: float, interval_s: float,
          answers: multiprocessing.Queue) -> None:
    """One client: GET ``path``, wait for the answer, sleep ``interval_s``, for ``seconds``;
    puts the latencies (ms) into ``answers``."""
    latencies = []
    with httpx.Client(base_url=base, headers=headers, timeout=30) as client:
        client.get(path).raise_for_status()  # the connection is open before timing starts
        deadline = time.perf_counter() + seconds
        while time.perf_counter() < deadline:
            started = time.perf_counter()
            client.get(path).raise_for_status()
            latencies.append((time.perf_counter() - started) * 1000)
            time.sleep(interval_s)
    answers.put(latencies)


class Load:
    """Something running in a process of its own during a phase; it stops at ``stop`` and
    puts one line saying what it did into ``report``."""

    def __init__(self, target: Callable[..., None], *args: object) -> None:
        self.stop = multiprocessing.Event()
        self.report: multiprocessing.Queue = multiprocessing.Queue()
        self.process = multiprocessing.Process(target=target, args=(*args, self.stop, self.report), daemon=True)

    def __enter__(self) -> "Load":
        self.process.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()

    def summary(self) -> str:
        line = self.report.get(timeout=120)
        self.process.join(10)
        return line


def pollers(base: str, headers: dict[str, str], clients: int, stop: multiprocessing.synchronize.Event,
            report: multiprocessing.Queue) -> None:
    """``clients`` clients each GET /v1/status one after another as fast as they can."""
    done = 0

    async def poll() -> None:
        limits = httpx.Limits(max_connections=clients, max_keepalive_connections=clients)
        async with httpx.AsyncClient(base_url=base, headers=headers, timeout=30, limits=limits) as client:

            async def one_client() -> None:
                nonlocal done
                while not stop.is_set():
                    (await client.get("/v1/status")).raise_for_status()
                    done += 1

            await asyncio.gather(*(one_client() for _ in range(clients)))

    started = time.perf_counter()
    asyncio.run(poll())
    report.put(f"{clients} pollers: {done / (time.perf_counter() - started):.0f} req/s")


def read_events(base: str, headers: dict[str, str], stop: threading.Event, seen: list[str]) -> None:
    """Follows ``/v1/events`` as the operator page does, until ``stop``."""
    with httpx.Client(base_url=base, headers=headers, timeout=30) as client, client.stream("GET", "/v1/events") as s:
        for line in s.iter_lines():
            if line.startswith("event: "):
                seen.append(line)
            if stop.is_set():
                return


def operator_page(base: str, headers: dict[str, str], stop: multiprocessing.synchronize.Event,
                  report: multiprocessing.Queue) -> None:
    """The operator page's streams: the MJPEG preview and the event stream beside it."""
    preview = MjpegReader(base, headers)
    events: list[str] = []
    follower = threading.Thread(target=read_events, args=(base, headers, preview.stop, events), daemon=True)
    preview.start()
    follower.start()
    stop.wait()
    started = time.monotonic()
    preview.stop.set()
    preview.join(10)
    times = preview.times
    gaps = [b - a for a, b in zip(times, times[1:])]
    rate = 1 / statistics.median(gaps) if gaps else 0.0
    report.put(f"page: {len(times)} frames, median {rate:.1f} frames/s, {len(events)} events"
               + ("" if time.monotonic() - started < 10 else " (reader did not stop)"))


def back_to_back_captures(base: str, headers: dict[str, str], stop: multiprocessing.synchronize.Event,
                          report: multiprocessing.Queue) -> None:
    """Keeps the rig busy: a new capture as soon as the last one finished."""
    finished = []
    with httpx.Client(base_url=base, headers=headers, timeout=60) as client:
        while not stop.is_set():
            url = client.post("/v1/captures").headers["location"]
            while client.get(url).json()["state"] in ("queued", "running"):
                time.sleep(0.05)
            finished.append(time.perf_counter())
    gaps = [b - a for a, b in zip(finished, finished[1:])]
    report.put(f"{len(finished)} captures" + (f", {statistics.median(gaps):.1f} s each" if gaps else ""))


class Repeaters:
    """``clients`` threads, each with a client of its own, sending ``ask`` again and again
    until ``stop``; ``joined`` waits for them and says how often each answer came."""

    def __init__(self, clients: int, base: str, headers: dict[str, str], timeout_s: float,
                 ask: Callable[[httpx.Client], str], stop: multiprocessing.synchronize.Event) -> None:
        self.counts: dict[str, int] = {}
        self._lock = threading.Lock()
        self.threads = [threading.Thread(target=self._repeat, args=(base, headers, timeout_s, ask, stop))
                        for _ in range(clients)]
        for thread in self.threads:
            thread.start()

    def _repeat(self, base: str, headers: dict[str, str], timeout_s: float, ask: Callable[[httpx.Client], str],
                stop: multiprocessing.synchronize.Event) -> None:
        with httpx.Client(base_url=base, headers=headers, timeout=timeout_s) as client:
            while not stop.is_set():
                answer = ask(client)
                with self._lock:
                    self.counts[answer] = self.counts.get(answer, 0) + 1

    def joined(self) -> str:
        for thread in self.threads:
            thread.join()
        return ", ".join(f"{count} x {answer}" for answer, count in sorted(self.counts.items()))


def flood(base: str, senders: int, stop: multiprocessing.synchronize.Event, report: multiprocessing.Queue) -> None:
    """``senders`` clients without a key, each POSTing a 60 MB JSON body again and again."""
    body = b'{"label": "' + b"x" * (FLOOD_BODY_BYTES - 13) + b'"}'

    def post(client: httpx.Client) -> str:
        try:
            return str(client.post("/v1/captures", content=body, headers={"content-type": "application/json"})
                       .status_code)
        except httpx.TransportError:  # refused before the body was sent
            return "connection closed"

    report.put("POSTs: " + Repeaters(senders, base, {}, 60, post, stop).joined())


def resident_mb(pid: int) -> float:
    """Resident memory of process ``pid`` now, MB (Linux ``/proc``)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return 0.0


def zip_downloads(base: str, headers: dict[str, str], clients: int, url: str, pid: int,
                  stop: multiprocessing.synchronize.Event, report: multiprocessing.Queue) -> None:
    """``clients`` clients each downloading a capture's zip again and again; reports the
    daemon's resident memory at its largest meanwhile (sampled every 50 ms)."""
    peak_mb = resident_mb(pid)
    downloads = Repeaters(clients, base, headers, 120, lambda client: str(client.get(url).status_code), stop)
    while not stop.wait(0.05):
        peak_mb = max(peak_mb, resident_mb(pid))
    report.put(f"zips: {downloads.joined()}; daemon peak {peak_mb:.0f} MB")


class Phase:
    """The probe's figures over the runs of one phase."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.p50: list[float] = []
        self.p99: list[float] = []
        self.max: list[float] = []
        self.rate: list[float] = []
        self.daemon_cpu: list[float] = []
        self.loads: list[str] = []

    def row(self, baseline: "Phase") -> str:
        p99 = statistics.median(self.p99)
        return (f"{self.name:<34} {statistics.median(self.rate):6.0f} {statistics.median(self.p50):7.1f} "
                f"{p99:7.1f} {max(self.max):7.1f} {p99 / statistics.median(baseline.p99):6.2f} "
                f"{statistics.median(self.daemon_cpu):6.2f}  {self.loads[-1] if self.loads else ''}")


def measure(phase: Phase, pid: int, base: str, path: str, headers: dict[str, str], seconds: float,
            interval_s: float, *loads: Load) -> None:
    """One run of ``phase``: the loads start, then the probe runs for ``seconds``."""
    for load in loads:
        load.__enter__()
    time.sleep(1.0)  # every load under way (the page's first frame, the pollers' connections)
    answers: multiprocessing.Queue = multiprocessing.Queue()
    prober = multiprocessing.Process(target=probe, args=(base, path, headers, seconds, interval_s, answers))
    cpu_before, started = cpu_seconds(pid), time.perf_counter()
    prober.start()
    latencies = answers.get(timeout=seconds + 60)
    elapsed = time.perf_counter() - started
    phase.daemon_cpu.append((cpu_seconds(pid) - cpu_before) / elapsed)
    prober.join(10)
    for load in loads:
        load.__exit__()
    phase.loads.append("; ".join(load.summary() for load in loads))
    q = statistics.quantiles(latencies, n=100, method="inclusive")
    phase.p50.append(q[49])
    phase.p99.append(q[98])
    phase.max.append(max(latencies))
    phase.rate.append(len(latencies) / seconds)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="length of each run of a phase")
    parser.add_argument("--runs", type=int, default=3, help="runs of each phase (the table gives medians)")
    parser.add_argument("--clients", type=int, default=20, help="concurrent pollers (and keyless senders)")
    parser.add_argument("--interval-ms", type=float, default=20.0, help="the probe's pause between requests")
    parser.add_argument("--port", type=int, help="port for the daemon (default: a free one)")
    parser.add_argument("--config", type=Path, help="daemon configuration (default: the packaged rig, 640x480)")
    args = parser.parse_args(argv)
    interval_s = args.interval_ms / 1000
    with tempfile.TemporaryDirectory() as folder:
        config = yaml.safe_load(args.config.read_text()) if args.config else {}
        config.setdefault("store", {})["path"] = str(Path(folder) / "store")
        config.setdefault("api", {})["keys_file"] = str(Path(folder) / "api-keys.json")
        config_path = Path(folder) / "config.yaml"
        config_path.write_text(yaml.safe_dump(config))
        key, _ = KeyFile(Path(folder) / "api-keys.json").add("bench", "operator")
        keyed = {"X-API-Key": key}
        phases = {name: Phase(name) for name in (
            "idle: /v1/status", "idle: /healthz", f"{args.clients} pollers: /v1/status",
            "page open: /v1/status", "page open, captures: /v1/status", "keyless 60 MB POSTs: /healthz",
            f"{3 * args.clients} zip downloads: /v1/status")}
        with running_daemon(config_path, port=args.port) as daemon:
            pid, base = daemon.process.pid, daemon.base
            with httpx.Client(base_url=base, headers=keyed, timeout=120) as client:
                capture = wait_for_job(client, client.post("/v1/captures").headers["location"], timeout_s=120)
            zip_url = f"/v1/captures/{capture['id']}/capture.zip"
            idle_mb = resident_mb(pid)
            for _ in range(args.runs):
                run = (pid, base)
                measure(phases["idle: /v1/status"], *run, "/v1/status", keyed, args.seconds, interval_s)
                measure(phases["idle: /healthz"], *run, "/healthz", {}, args.seconds, interval_s)
                measure(phases[f"{args.clients} pollers: /v1/status"], *run, "/v1/status", keyed, args.seconds,
                        interval_s, Load(pollers, base, keyed, args.clients))
                measure(phases["page open: /v1/status"], *run, "/v1/status", keyed, args.seconds, interval_s,
                        Load(operator_page, base, keyed))
                measure(phases["page open, captures: /v1/status"], *run, "/v1/status", keyed, args.seconds,
                        interval_s, Load(operator_page, base, keyed), Load(back_to_back_captures, base, keyed))
                measure(phases["keyless 60 MB POSTs: /healthz"], *run, "/healthz", {}, args.seconds, interval_s,
                        Load(flood, base, args.clients))
                measure(phases[f"{3 * args.clients} zip downloads: /v1/status"], *run, "/v1/status", keyed,
                        args.seconds, interval_s, Load(zip_downloads, base, keyed, 3 * args.clients, zip_url, pid))
    print(f"one probe client, a request every {args.interval_ms:g} ms after the last answer; {args.runs} runs of "
          f"{args.seconds:g} s per phase, medians over runs; load average {os.getloadavg()[0]:.1f} on "
          f"{os.cpu_count()} cores")
    print("ratio: p99 over the idle p99 of the same route; daemon CPU: CPU seconds of the daemon per second; "
          f"daemon resident after its first capture: {idle_mb:.0f} MB")
    print(f"{'phase':<34} {'req/s':>6} {'p50 ms':>7} {'p99 ms':>7} {'max ms':>7} {'ratio':>6} {'daemon':>6}  load")
    for name, phase in phases.items():
        print(phase.row(phases["idle: /healthz" if name.endswith("/healthz") else "idle: /v1/status"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
