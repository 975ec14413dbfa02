"""Benchmark the LED controller path: SET_LED -> ACK over a pseudo-terminal, and the codec.

Run from the repository root: ``python bench/led_roundtrip.py [--count N] [--repeats R]``.
Prints median and 99th percentile round-trip times of the real serial backend talking to
the firmware emulator, and the codec's encode and decode rates; every figure is the
median over the repeats.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from firmware_protocol import SetLed, StreamDecoder, encode_message  # noqa: E402

from appliance.hardware.emulator import PtyFirmwareEmulator  # noqa: E402
from appliance.hardware.protocol_leds import ProtocolLedController, SerialTransport  # noqa: E402


def percentile(values: list[float], fraction: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(fraction * (len(ordered) - 1)))]


def roundtrip_ms(count: int, repeats: int) -> tuple[float, float]:
    """Median over repeats of the median and p99 SET_LED round trip, ms."""
    medians, p99s = [], []
    with PtyFirmwareEmulator() as emulator:
        with ProtocolLedController(SerialTransport(emulator.port), name="serial") as controller:
            for index in range(50):  # warm up caches and the emulator thread
                controller.set_led(index % 7 + 1, 1.0)
            for _ in range(repeats):
                times = []
                for index in range(count):
                    sent = time.monotonic()
                    acknowledged = controller.set_led(index % 7 + 1, (index % 2) * 1.0)
                    times.append((acknowledged - sent) * 1000)
                medians.append(statistics.median(times))
                p99s.append(percentile(times, 0.99))
    return statistics.median(medians), statistics.median(p99s)


def codec_rates(count: int, repeats: int) -> tuple[float, float]:
    """Median over repeats of frames encoded and decoded per second."""
    messages = [SetLed(index % 7, (index * 37) & 0xFFFF) for index in range(count)]
    encode_rates, decode_rates = [], []
    for _ in range(repeats):
        started = time.perf_counter()
        wires = [encode_message(index & 0xFF, message) for index, message in enumerate(messages)]
        encode_rates.append(count / (time.perf_counter() - started))
        stream = b"".join(wires)
        decoder = StreamDecoder()
        started = time.perf_counter()
        frames = decoder.feed(stream)
        decode_rates.append(count / (time.perf_counter() - started))
        assert len(frames) == count
    return statistics.median(encode_rates), statistics.median(decode_rates)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=500, help="SET_LED round trips per repeat (default 500)")
    parser.add_argument("--frames", type=int, default=20000, help="frames per codec repeat (default 20000)")
    parser.add_argument("--repeats", type=int, default=5, help="repeats; figures are medians over them (default 5)")
    args = parser.parse_args()
    median_ms, p99_ms = roundtrip_ms(args.count, args.repeats)
    encode_fps, decode_fps = codec_rates(args.frames, args.repeats)
    rows = [
        ("SET_LED -> ACK over pty, median", f"{median_ms:.3f} ms"),
        ("SET_LED -> ACK over pty, p99", f"{p99_ms:.3f} ms"),
        ("codec encode", f"{encode_fps:,.0f} frames/s"),
        ("codec decode (streaming)", f"{decode_fps:,.0f} frames/s"),
    ]
    width = max(len(name) for name, _ in rows)
    print(f"{'measure':<{width}}  value")
    print(f"{'-' * width}  {'-' * 18}")
    for name, value in rows:
        print(f"{name:<{width}}  {value}")
    print(f"({args.repeats} repeats of {args.count} round trips and {args.frames} frames; medians over repeats)")


if __name__ == "__main__":
    main()
