"""A controller unplugged mid-capture is an expected fault: the log says so in one line
per event, without a traceback, and does not repeat the same fault at every retry."""

import logging
import time

from appliance.config import AppConfig
from appliance.hardware.emulator import FirmwareIdentity, PtyFirmwareEmulator
from appliance.service.jobs import CaptureRequest
from tests.conftest import SMALL_RIG, deep_merge, private_state
from tests.inprocess_server import build_service


def wait_for(predicate, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, "condition not reached"
        time.sleep(0.02)


def test_an_unplugged_controller_is_logged_without_a_traceback(tmp_path, caplog):
    with PtyFirmwareEmulator(FirmwareIdentity(led_count=7)) as emulator:
        config = AppConfig(**deep_merge(deep_merge(SMALL_RIG, private_state(tmp_path)), {
            "leds": {"backend": "serial", "port": emulator.port}, "camera": {"frame_rate_hz": 10},
        }))
        service = build_service(config)
        service.start()
        try:
            wait_for(lambda: service.rig_state == "idle")
            job = service.submit(CaptureRequest())
            wait_for(lambda: service.job(job.id)["state"] == "running")
            with caplog.at_level(logging.INFO):
                emulator.unplug()
                wait_for(lambda: service.job(job.id)["state"] == "failed")
                wait_for(lambda: service.rig_state == "fault")
                time.sleep(3.5)  # retries at 1 and 2 s after the fault
        finally:
            service.stop(10)
    assert service.job(job.id)["error"]["type"] == "controller_unavailable"
    assert not [r for r in caplog.records if r.exc_info], [r.getMessage() for r in caplog.records if r.exc_info]
    faults = [r for r in caplog.records if r.getMessage().startswith("rig fault")]
    assert len(faults) == 1 and faults[0].levelno == logging.ERROR


def test_a_controller_lost_while_the_rig_idles_is_a_fault_at_once_and_recovers(tmp_path, caplog):
    # It stayed "idle" with no fault (and /healthz "ok") until a capture was accepted and failed.
    with PtyFirmwareEmulator(FirmwareIdentity(led_count=7)) as emulator:
        config = AppConfig(**deep_merge(deep_merge(SMALL_RIG, private_state(tmp_path)), {
            "leds": {"backend": "serial", "port": emulator.port}}))
        service = build_service(config)
        service.start()
        try:
            wait_for(lambda: service.rig_state == "idle")
            with caplog.at_level(logging.INFO):
                emulator.unplug()
                lost_s = time.monotonic()
                wait_for(lambda: service.rig_state == "fault", timeout_s=5)
                assert time.monotonic() - lost_s < 3.0  # the link's heartbeat, then the idle loop
                assert service.fault["type"] == "controller_unavailable"
                time.sleep(2.5)  # retries at 1 and 2 s: logged once
                emulator.replug()
                wait_for(lambda: service.rig_state == "idle", timeout_s=20)
        finally:
            service.stop(10)
    messages = [r.getMessage() for r in caplog.records]
    assert len([m for m in messages if m.startswith("rig fault")]) == 1, messages
    assert any(m.startswith("rig recovered from controller_unavailable") for m in messages), messages
    assert not [r for r in caplog.records if r.exc_info]
