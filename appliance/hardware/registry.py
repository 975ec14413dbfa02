"""Build the configured LED controller and camera.

Backends register a factory under their ``backend`` name; the simulated rig is one of
them. Factories get the whole configuration and a shared ``RigContext`` so that two
simulated devices can share one simulated world.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

from appliance.config import AppConfig
from appliance.hardware.interfaces import Camera, LedController


class RigContext:
    """What backends built for one rig share (the simulated world, if any)."""

    def __init__(self, config: AppConfig) -> None:
        self.config = config

    @functools.cached_property
    def simulated_world(self):
        from appliance.hardware.simulated import SimulatedWorld

        return SimulatedWorld.from_config(self.config)

    def undriven_world(self):
        """The simulated world if a camera renders it but no simulated controller drives it."""
        world = self.__dict__.get("simulated_world")
        return world if world is not None and not world.driven else None


LedFactory = Callable[[AppConfig, RigContext], LedController]
CameraFactory = Callable[[AppConfig, RigContext], Camera]


def _simulated_leds(config: AppConfig, context: RigContext) -> LedController:
    from appliance.hardware.simulated import SimulatedLedController

    return SimulatedLedController(context.simulated_world, latency_ms=config.leds.latency_ms)


def _simulated_camera(config: AppConfig, context: RigContext) -> Camera:
    from appliance.hardware.simulated import SimulatedCamera

    return SimulatedCamera(
        context.simulated_world,
        frame_rate_hz=config.camera.frame_rate_hz,
        exposure_us=config.camera.exposure_us,
        exposure_control=config.camera.exposure_control,
    )


def _link_settings(leds):
    from appliance.hardware.protocol_leds import LinkSettings

    return LinkSettings(
        ack_timeout_s=leds.ack_timeout_ms / 1000, retries=leds.retries, heartbeat_s=leds.heartbeat_ms / 1000,
        reconnect_initial_s=leds.reconnect_initial_ms / 1000, reconnect_max_s=leds.reconnect_max_ms / 1000,
    )


def _serial_leds(config: AppConfig, context: RigContext) -> LedController:
    from appliance.hardware.protocol_leds import ProtocolLedController, SerialTransport

    return ProtocolLedController(SerialTransport(config.leds.port, config.leds.baud), _link_settings(config.leds),
                                 name="serial", expected_led_count=config.rig.leds.count)


def _hid_leds(config: AppConfig, context: RigContext) -> LedController:
    from appliance.hardware.protocol_leds import HidTransport, ProtocolLedController

    leds = config.leds
    transport = HidTransport(leds.vid, leds.pid, leds.serial, report_id=leds.report_id, report_size=leds.report_size)
    return ProtocolLedController(transport, _link_settings(leds), name="hid", expected_led_count=config.rig.leds.count)


def _v4l2_camera(config: AppConfig, context: RigContext) -> Camera:
    from appliance.hardware.v4l2_camera import build_v4l2_camera

    return build_v4l2_camera(config.camera)


def _image_sequence_camera(config: AppConfig, context: RigContext) -> Camera:
    from appliance.hardware.image_sequence_camera import build_image_sequence_camera

    return build_image_sequence_camera(config.camera)


LED_BACKENDS: dict[str, LedFactory] = {"simulated": _simulated_leds, "serial": _serial_leds, "hid": _hid_leds}
CAMERA_BACKENDS: dict[str, CameraFactory] = {
    "simulated": _simulated_camera,
    "v4l2": _v4l2_camera,
    "image_sequence": _image_sequence_camera,
}


def build_rig(config: AppConfig) -> tuple[LedController, Camera]:
    """The configured LED controller and camera, not yet opened."""
    context = RigContext(config)
    leds = LED_BACKENDS[config.leds.backend](config, context)
    camera = CAMERA_BACKENDS[config.camera.backend](config, context)
    world = context.undriven_world()
    if world is not None:
        # A real controller with a simulated camera: the camera renders what it lights.
        from appliance.hardware.mirror import MirroringLedController

        leds = MirroringLedController(leds, world.apply_change)
    return leds, camera
