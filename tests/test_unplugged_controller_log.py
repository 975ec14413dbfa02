"""A controller unplugged mid-capture is an expected fault: the log says so in one line
per event, without a traceback, and does not repeat the same fault at every retry."""

import logging
import time

import pytest

from appliance.config import AppConfig
from appliance.errors import ControllerUnavailable
from appliance.hardware.emulator import FirmwareIdentity, PtyFirmwareEmulator
from appliance.hardware.protocol_leds import controller as controller_module
from appliance.hardware.protocol_leds.controller import LINK_GRACE_S, ProtocolLedController
from appliance.hardware.protocol_leds.link import LinkState
from appliance.hardware.protocol_leds.serial_transport import SerialTransport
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


def test_a_link_down_for_less_than_the_watchdog_deadline_is_no_fault(monkeypatch):
    # A glitch that the link's keeper reconnected within its first retries closed the rig.
    controller = ProtocolLedController(SerialTransport("/dev/null"))
    now = [100.0]
    monkeypatch.setattr(controller_module.time, "monotonic", lambda: now[0])
    controller.link.state, controller.link.down_since_s = LinkState.RECONNECTING, 100.0
    now[0] = 100.0 + LINK_GRACE_S * 0.9
    assert controller.link_problem() is None
    now[0] = 100.0 + LINK_GRACE_S * 1.1
    problem = controller.link_problem()
    assert problem is not None and problem.problem_type == "controller_unavailable"


def test_a_controller_that_drops_each_time_it_opens_is_retried_ever_less_often(tmp_path, caplog, monkeypatch):
    # Reopened at once after each idle-loop fault, it was opened and closed in a tight loop,
    # with an ERROR line per turn.
    service = build_service(AppConfig(**deep_merge(SMALL_RIG, private_state(tmp_path))))
    opens = []
    real_open = service.leds.open
    monkeypatch.setattr(service.leds, "open", lambda: (opens.append(time.monotonic()), real_open())[1])
    monkeypatch.setattr(service.leds, "link_problem", lambda: ControllerUnavailable("the link dropped again"))
    with caplog.at_level(logging.DEBUG):
        service.start()
        try:
            time.sleep(6.5)  # opened at 0, 1, 3 and 7 s
        finally:
            service.stop(10)
    assert 2 <= len(opens) <= 4, opens
    assert [b - a for a, b in zip(opens, opens[1:])] == pytest.approx([1.0, 2.0][:len(opens) - 1], abs=0.5)
    faults = [r for r in caplog.records if r.getMessage().startswith("rig fault")]
    assert [r.levelno for r in faults] == [logging.ERROR] + [logging.DEBUG] * (len(faults) - 1)
