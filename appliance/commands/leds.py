"""``appliance leds``: talk to an LED controller by hand, emulator or real.

Without ``--port`` or ``--hid`` the configured controller is used.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable

from appliance.config import AppConfig
from appliance.errors import BadInput, ControllerUnavailable, HardwareError
from appliance.hardware.interfaces import LedController, monotonic_s


def configure(parser: argparse.ArgumentParser) -> None:
    parser.description = ("Talk to an LED controller: the one on --port or --hid, else the configured one. "
                          "LEDs are numbered from 1.")
    target = parser.add_mutually_exclusive_group()
    target.add_argument("--port", help="serial device or pyserial URL, e.g. the path emulate-leds printed")
    target.add_argument("--hid", metavar="VID:PID[:SERIAL]", help="USB HID controller, ids in hex")
    parser.add_argument("--baud", type=int, default=115200, help="baud rate for --port (default 115200)")
    actions = parser.add_subparsers(dest="action", required=True)
    actions.add_parser("info", help="identity of the controller")
    actions.add_parser("status", help="link state, error counters, faults and temperature (JSON)")
    on = actions.add_parser("on", help="switch one LED on until Ctrl-C (or --for-s), then off")
    on.add_argument("led", type=int, help="LED number, from 1")
    on.add_argument("--level", type=float, default=1.0, help="drive level in [0, 1] (default 1)")
    on.add_argument("--for-s", type=float, default=None, help="keep it on this many seconds instead of until Ctrl-C")
    actions.add_parser("off", help="switch every LED off")
    actions.add_parser("list", help="serial ports and HID devices this machine can see")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace, config_loader: Callable[[], AppConfig]) -> int:
    if args.action == "list":
        return _list()
    controller = _controller(args, config_loader)
    with controller:
        if args.action == "info":
            for key, value in controller.info().items():
                print(f"{key}: {', '.join(value) if isinstance(value, list) else value}")
        elif args.action == "status":
            read_status = getattr(controller, "read_status", None)
            if read_status is not None:
                read_status()
            print(json.dumps(controller.status(), indent=2))
        elif args.action == "on":
            _hold_on(controller, args.led, args.level, args.for_s)
        elif args.action == "off":
            controller.all_off()
            print("all LEDs off")
    return 0


def _controller(args: argparse.Namespace, config_loader: Callable[[], AppConfig]) -> LedController:
    from appliance.hardware.protocol_leds import HidTransport, ProtocolLedController, SerialTransport

    if args.port:
        return ProtocolLedController(SerialTransport(args.port, args.baud), name="serial")
    if args.hid:
        vid, pid, serial = _parse_hid(args.hid)
        return ProtocolLedController(HidTransport(vid, pid, serial), name="hid")
    from appliance.hardware.registry import LED_BACKENDS, RigContext

    config = config_loader()
    return LED_BACKENDS[config.leds.backend](config, RigContext(config))


def _parse_hid(text: str) -> tuple[int, int, str | None]:
    parts = text.split(":", 2)
    try:
        vid, pid = int(parts[0], 16), int(parts[1], 16)
    except (ValueError, IndexError):
        raise BadInput(f"--hid wants VID:PID[:SERIAL] in hex, e.g. 1209:4c44, got {text!r}") from None
    return vid, pid, parts[2] if len(parts) == 3 else None


def _hold_on(controller: LedController, led: int, level: float, hold_s: float | None) -> None:
    if not 1 <= led <= controller.led_count:
        raise BadInput(f"LED {led} does not exist: this controller has LEDs 1 to {controller.led_count}")
    if not 0 < level <= 1:
        raise BadInput(f"--level must be in (0, 1], got {level}")
    if hold_s is not None and not (math.isfinite(hold_s) and hold_s > 0):
        raise BadInput(f"--for-s must be a number of seconds above 0, got {hold_s}")
    sent_s = monotonic_s()
    acknowledged_s = controller.set_led(led, level)
    until = "for {:g} s".format(hold_s) if hold_s is not None else "until Ctrl-C"
    print(f"LED {led} on at level {level:g}, acknowledged in {(acknowledged_s - sent_s) * 1000:.2f} ms; "
          f"keeping it on {until}", flush=True)
    try:
        _keep_lit(controller, led, level, hold_s)
    except KeyboardInterrupt:
        pass
    try:
        controller.all_off()
    except HardwareError as exc:
        raise ControllerUnavailable(
            f"LED {led} may still be on: the controller did not acknowledge switching it off ({exc.detail}); "
            "one that speaks the appliance's protocol switches every LED off by its watchdog a second after "
            "the last frame it hears") from None
    print(f"LED {led} off")


# How often a held LED checks that its controller has not restarted (which switches it off).
HOLD_CHECK_S = 0.1


def _keep_lit(controller: LedController, led: int, level: float, hold_s: float | None) -> None:
    """Wait ``hold_s`` (None: for ever), setting the LED again whenever the controller
    restarted or reconnected (``generation``): a reboot switches every LED off, and the
    command said it was still on."""
    generation = controller.generation()
    deadline_s = None if hold_s is None else time.monotonic() + hold_s
    while deadline_s is None or time.monotonic() < deadline_s:
        time.sleep(HOLD_CHECK_S if deadline_s is None else max(min(HOLD_CHECK_S, deadline_s - time.monotonic()), 0.0))
        if controller.generation() != generation:
            generation = controller.generation()
            controller.set_led(led, level)
            print(f"the controller restarted or reconnected, which switched LED {led} off: set on again", flush=True)


def _list() -> int:
    from appliance.hardware.protocol_leds.discovery import list_hid_devices, list_serial_ports

    ports = list_serial_ports()
    for port in ports:
        by_id = f"  {port['by_id']}" if port["by_id"] else ""
        print(f"serial  {port['device']}{by_id}  {port['description']}  {port['hwid']}")
    try:
        devices = list_hid_devices()
    except (ImportError, OSError) as exc:
        print(f"hid     cannot enumerate HID devices: {exc}")
        devices = []
    for device in devices:
        serial = f" serial {device['serial']}" if device["serial"] else ""
        print(f"hid     {device['vid']:04x}:{device['pid']:04x}{serial}  {device['manufacturer']} "
              f"{device['product']}  {device['path']}".rstrip())
    if not ports and not devices:
        print("no serial ports or HID devices found")
    return 0
