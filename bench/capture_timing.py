"""How long a capture takes on the simulated rig, per frame and per capture.

Run from the repository root::

    .venv/bin/python -m bench.capture_timing --frame-rate-hz 60 --led-latency-ms 1 --captures 5

With a frame clock the camera starts an exposure only on frame boundaries and delivers
it one period later, so a capture can take no less than one frame period per frame. The
report compares the measured time with (LEDs + 1) frame periods, the bound for an
ambient frame plus one frame per LED, and with (LEDs + 2) periods, which also counts
the ambient_after frame the sequence now takes. Rendering is part of the simulated
camera's time, so a small image keeps the figures about timing rather than rendering.

With ``--preview-client`` it also runs captures through the capture service behind its
API, alternately with no client and with an MJPEG preview client attached, and compares
their capture times (the preview must not slow a capture), their reconstruction times
(the preview resumes once the frames are grabbed and must not slow the reconstruction
either), and the preview's frame rate between captures and while one is reconstructed.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

from appliance.capture.sequencer import CapturedFrames, run_capture
from appliance.config import AppConfig
from appliance.hardware.registry import build_rig

# The default rig sees 640 px x 0.04 mm; smaller images keep that field of view.
FIELD_OF_VIEW_MM = 25.6


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frame-rate-hz", type=float, default=60.0, help="simulated frame rate; 0 renders on demand")
    parser.add_argument("--led-latency-ms", type=float, default=1.0, help="LED command to acknowledgement")
    parser.add_argument("--settle-ms", type=float, default=2.0, help="wait after the acknowledgement")
    parser.add_argument("--leds", type=int, default=7, help="LEDs on the ring, all used")
    parser.add_argument("--width", type=int, default=320, help="image width; height is 3/4 of it")
    parser.add_argument("--captures", type=int, default=5, help="timed captures, after one warm-up")
    parser.add_argument("--preview-client", action="store_true",
                        help="also time captures through the service with and without an MJPEG client")
    return parser.parse_args(argv)


def bench_config(args: argparse.Namespace) -> AppConfig:
    return AppConfig(
        camera={
            "backend": "simulated",
            "width": args.width,
            "height": args.width * 3 // 4,
            "bit_depth": 10,
            "frame_rate_hz": args.frame_rate_hz,
        },
        leds={"backend": "simulated", "latency_ms": args.led_latency_ms},
        rig={"pixel_pitch_mm": FIELD_OF_VIEW_MM / args.width, "leds": {"count": args.leds}},
        capture={"settle_ms": args.settle_ms},
    )


def print_frames(captured: CapturedFrames) -> None:
    print(f"  {'frame':<14}{'ack -> exposure ms':>20}{'exposure -> next ms':>22}")
    records = captured.records
    for record, following in zip(records, records[1:] + [None]):
        waited_ms = (record.exposure_start_s - record.ack_s) * 1000
        step = f"{(following.exposure_start_s - record.exposure_start_s) * 1000:.2f}" if following else "-"
        print(f"  {record.frame:<14}{waited_ms:>20.2f}{step:>22}")


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    config = bench_config(args)
    leds, camera = build_rig(config)
    led_numbers = list(range(1, args.leds + 1))
    positions = config.rig.leds.positions_mm()
    period_ms = 1000.0 / args.frame_rate_hz if args.frame_rate_hz > 0 else 0.0
    print(
        f"simulated rig: {config.camera.width}x{config.camera.height}, {args.leds} LEDs, "
        f"frame rate {args.frame_rate_hz:g} Hz (period {period_ms:.2f} ms), LED latency {args.led_latency_ms:g} ms, "
        f"settle {args.settle_ms:g} ms"
    )
    captures = []
    with leds, camera:
        # The first capture renders each LED's light transport once; it is not timed.
        run_capture(leds, camera, led_numbers=led_numbers, led_positions_mm=positions, settings=config.capture)
        for _ in range(args.captures):
            captures.append(
                run_capture(leds, camera, led_numbers=led_numbers, led_positions_mm=positions, settings=config.capture)
            )
    print_frames(captures[-1])

    frames_per_capture = len(captures[0].records)
    frames_ms = [c.timings_s["frames"] * 1000 for c in captures]
    checks_ms = [c.timings_s["checks"] * 1000 for c in captures]
    total_ms = [c.timings_s["total"] * 1000 for c in captures]
    print(f"per frame:   {statistics.mean(frames_ms) / frames_per_capture:.2f} ms "
          f"({frames_per_capture} frames: ambient, {args.leds} LEDs, ambient_after)")
    print(f"per capture: frames {statistics.mean(frames_ms):.1f} ms (min {min(frames_ms):.1f}, "
          f"max {max(frames_ms):.1f}), checks {statistics.mean(checks_ms):.1f} ms, "
          f"total {statistics.mean(total_ms):.1f} ms over {len(captures)} captures")
    if period_ms:
        for label, frame_count in (("LEDs + 1", args.leds + 1), ("LEDs + 2", args.leds + 2)):
            ideal_ms = frame_count * period_ms
            overhead_ms = statistics.mean(frames_ms) - ideal_ms
            print(f"vs ({label}) x period = {ideal_ms:.1f} ms: overhead {overhead_ms:+.1f} ms "
                  f"({overhead_ms / ideal_ms:+.0%})")
    if args.preview_client:
        compare_with_preview_client(config, args.captures)
    return 0


def compare_with_preview_client(config: AppConfig, captures: int) -> None:
    """Capture and reconstruction times of the daemon, alternating no client and an MJPEG
    client (in this process, as a browser would be in its own), and the preview's frame
    rate between captures and while a capture is reconstructed (the camera is free then)."""
    import httpx
    import yaml

    from tests.service_process import MjpegReader, running_daemon, wait_for_job

    with tempfile.TemporaryDirectory() as folder:
        settings = config.model_dump(mode="json", include={"camera", "leds", "rig", "capture"})
        settings.update(store={"path": str(Path(folder) / "store")}, api={"keys_file": str(Path(folder) / "keys.json")})
        config_path = Path(folder) / "config.yaml"
        config_path.write_text(yaml.safe_dump(settings))
        phases = ("no client", "MJPEG client")
        capture_ms: dict[str, list[float]] = {phase: [] for phase in phases}
        reconstruction_ms: dict[str, list[float]] = {phase: [] for phase in phases}
        rates: list[float] = []
        rates_reconstructing: list[float] = []
        with running_daemon(config_path) as daemon, httpx.Client(base_url=daemon.base, timeout=60) as client:
            wait_for_job(client, client.post("/v1/captures").headers["location"])  # warm-up
            for _ in range(captures):
                for phase in phases:
                    reader = MjpegReader(daemon.base) if phase == "MJPEG client" else None
                    if reader:
                        reader.start()
                        # The stream's first frame first (a busy machine is slow to connect), then the
                        # preview runs a second before the capture, as at a kiosk.
                        connected_by = time.monotonic() + 10.0
                        while not reader.times and time.monotonic() < connected_by:
                            time.sleep(0.02)
                        time.sleep(1.0)
                        window = [t for t in reader.times if t > time.monotonic() - 0.8]
                        if len(window) > 1:
                            rates.append((len(window) - 1) / (window[-1] - window[0]))
                    else:
                        time.sleep(1.0)
                    posted = time.monotonic()
                    record = wait_for_job(client, client.post("/v1/captures").headers["location"])
                    timings = record["timings_s"]
                    reconstruction_s = sum(v for k, v in timings.items() if k.startswith("pipeline_"))
                    if reader:
                        reader.stop.set()
                        # Frames that arrived after the capture's own frames were grabbed.
                        grabbed = posted + timings["capture"]
                        after = [t for t in reader.times if grabbed < t < grabbed + reconstruction_s]
                        rates_reconstructing.append(len(after) / reconstruction_s)
                    capture_ms[phase].append(timings["capture"] * 1000)
                    reconstruction_ms[phase].append(reconstruction_s * 1000)
    print(f"\ncaptures through the service ({captures} per phase, alternating), capture = frames + checks, "
          "reconstruction = the pipeline's stages in its worker process")
    print(f"  {'phase':<16}{'capture ms':>11}{'min':>8}{'max':>8}{'ratio':>7}{'reconstruction ms':>19}{'ratio':>7}")
    for phase in phases:
        c, r = capture_ms[phase], reconstruction_ms[phase]
        print(f"  {phase:<16}{statistics.median(c):>11.1f}{min(c):>8.1f}{max(c):>8.1f}"
              f"{statistics.median(c) / statistics.median(capture_ms['no client']):>7.3f}"
              f"{statistics.median(r):>19.1f}{statistics.median(r) / statistics.median(reconstruction_ms['no client']):>7.3f}")
    if rates:
        print(f"preview between captures: {statistics.median(rates):.1f} frames/s (median over {len(rates)} windows; "
              f"preview.frame_rate_hz {config.preview.frame_rate_hz:g}); while reconstructing: "
              f"{statistics.median(rates_reconstructing):.1f} frames/s")


if __name__ == "__main__":
    sys.exit(main())
