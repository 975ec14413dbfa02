"""PROTOCOL.md agrees with the codec, and the codec stands on its own."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import firmware_protocol
from firmware_protocol.examples import BEGIN_MARKER, END_MARKER, render_examples

PACKAGE = Path(firmware_protocol.__file__).parent


def test_worked_examples_in_protocol_md_match_the_codec() -> None:
    document = (PACKAGE / "PROTOCOL.md").read_text(encoding="utf-8")
    start = document.index(BEGIN_MARKER)
    end = document.index(END_MARKER) + len(END_MARKER)
    assert document[start:end] == render_examples(), (
        "PROTOCOL.md examples are stale: regenerate with python -m firmware_protocol.examples"
    )


def test_protocol_md_states_the_timing_constants() -> None:
    from firmware_protocol import constants

    document = (PACKAGE / "PROTOCOL.md").read_text(encoding="utf-8")
    for value in (constants.FIRMWARE_REPLY_DEADLINE_MS, constants.HOST_ACK_TIMEOUT_MS,
                  constants.HEARTBEAT_PERIOD_MS, constants.WATCHDOG_TIMEOUT_MS):
        assert f"{value} ms" in document
    assert f"0..{constants.MAX_PAYLOAD_BYTES}" in document


def test_firmware_protocol_does_not_import_the_appliance() -> None:
    code = (
        "import sys, firmware_protocol, firmware_protocol.examples; "
        "sys.exit(any(name == 'appliance' or name.startswith('appliance.') for name in sys.modules))"
    )
    assert subprocess.run([sys.executable, "-c", code], cwd=PACKAGE.parent).returncode == 0
    for source in PACKAGE.glob("*.py"):
        text = source.read_text(encoding="utf-8")
        assert "import appliance" not in text and "from appliance" not in text, source.name
