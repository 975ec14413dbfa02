"""The round-trip benchmark runs and prints its table (tiny counts: a smoke test only)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parents[1]


def test_benchmark_prints_round_trip_and_codec_rows() -> None:
    result = subprocess.run(
        [sys.executable, "bench/led_roundtrip.py", "--count", "20", "--frames", "200", "--repeats", "1"],
        cwd=REPOSITORY, capture_output=True, text=True, timeout=60,
    )
    assert result.returncode == 0, result.stderr
    for row in ("SET_LED -> ACK over pty, median", "SET_LED -> ACK over pty, p99", "codec encode", "codec decode"):
        assert row in result.stdout
