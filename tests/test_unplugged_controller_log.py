"""A controller unplugged mid-capture is an expected fault: the log says so in one line
per event, without a traceback, and does not repeat the same fault at every retry."""

import logging
import threading
import time

from appliance.config import AppConfig
from appliance.errors import ControllerUnavailable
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


def test_a_controller_lost_while_the_rig_idles_is_a_fault_within_seconds_and_recovers(tmp_path, caplog):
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
                assert time.monotonic() - lost_s < 3.0  # the link's heartbeat, the grace, then the idle loop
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


def test_a_link_glitch_the_keeper_reconnects_is_no_fault_and_the_preview_lights_again(tmp_path):
    # The idle loop closed the rig the moment the link was lost, though its keeper
    # reconnects within the watchdog's second; and once that was allowed, the preview went
    # on dark: the controller had switched its LEDs off, the preview thought them lit.
    with PtyFirmwareEmulator(FirmwareIdentity(led_count=7)) as emulator:
        config = AppConfig(**deep_merge(deep_merge(SMALL_RIG, private_state(tmp_path)), {
            "leds": {"backend": "serial", "port": emulator.port}, "camera": {"frame_rate_hz": 10}}))
        service = build_service(config)
        service.start()
        link = service.leds.inner.link
        watching = threading.Event()

        def watch() -> None:  # as the operator page's open preview stream does
            while not watching.wait(0.2):
                service.preview.watch()

        watcher = threading.Thread(target=watch, daemon=True)
        try:
            wait_for(lambda: service.rig_state == "idle")
            service.preview.watch()
            watcher.start()
            wait_for(lambda: service.preview.lit and len(emulator.firmware.lit) == 7)
            with link._lock:
                link._lose("a glitch on the line")  # what the keeper does when heartbeats go unanswered
            wait_for(lambda: not emulator.firmware.lit, timeout_s=2)  # the blind ALL_OFF, before any reconnection
            wait_for(lambda: link.counters.reconnects == 1, timeout_s=5)
            wait_for(lambda: any(emulator.firmware.lit), timeout_s=5)  # it stayed dark
            assert service.fault is None and service.rig_state == "idle"
            watching.set()
            job = service.submit(CaptureRequest())
            wait_for(lambda: service.job(job.id)["state"] in ("succeeded", "failed"), timeout_s=60)
            assert service.job(job.id)["state"] == "succeeded", service.job(job.id)["error"]
        finally:
            watching.set()
            service.stop(10)


def test_a_job_waits_out_a_short_link_loss_rather_than_fail(tmp_path, monkeypatch):
    # A link lost for less than the watchdog's second closed the rig (a fault event, the
    # devices reopened); held off, the job taken meanwhile failed on the link instead.
    service = build_service(AppConfig(**deep_merge(SMALL_RIG, private_state(tmp_path))))
    lost_until = [0.0]
    monkeypatch.setattr(service.leds, "link_problem", lambda: ControllerUnavailable("reconnecting")
                        if time.monotonic() < lost_until[0] else None)
    faults = []
    monkeypatch.setattr(service, "_enter_fault", faults.append)
    service.start()
    try:
        wait_for(lambda: service.rig_state == "idle")
        lost_until[0] = time.monotonic() + 0.7
        time.sleep(0.3)  # the idle loop has seen the link down
        job = service.submit(CaptureRequest())
        wait_for(lambda: service.job(job.id)["state"] in ("succeeded", "failed"), timeout_s=60)
        assert service.job(job.id)["state"] == "succeeded", service.job(job.id)["error"]
        assert faults == []
    finally:
        service.stop(10)


def test_a_controller_that_drops_each_time_it_opens_is_retried_ever_less_often(tmp_path, caplog, monkeypatch):
    # Reopened at once after each idle-loop fault, it was opened and closed in a tight loop
    # (32 595 opens in 6.5 s), with an ERROR line per turn.
    service = build_service(AppConfig(**deep_merge(SMALL_RIG, private_state(tmp_path))))
    opens = []
    real_open = service.leds.open
    monkeypatch.setattr(service.leds, "open", lambda: (opens.append(time.monotonic()), real_open())[1])
    monkeypatch.setattr(service.leds, "link_problem", lambda: ControllerUnavailable("the link dropped again"))
    with caplog.at_level(logging.DEBUG):
        service.start()
        try:
            time.sleep(7.0)  # each open: the grace, then a wait of 1, 2, 4 s
        finally:
            service.stop(10)
    gaps = [b - a for a, b in zip(opens, opens[1:])]
    assert 2 <= len(opens) <= 4 and gaps == sorted(gaps), opens
    faults = [r for r in caplog.records if r.getMessage().startswith("rig fault")]
    assert [r.levelno for r in faults] == [logging.ERROR] + [logging.DEBUG] * (len(faults) - 1)
    recoveries = [r for r in caplog.records if r.getMessage().startswith("rig recovered")]
    assert recoveries and {r.levelno for r in recoveries[1:]} <= {logging.DEBUG}
