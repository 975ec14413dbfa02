"""The simulated rig's HK skin: Lambertian plus the HK model's epidermal single scattering."""

import numpy as np
import pytest

from appliance.config import AppConfig
from appliance.hardware.simulated import SimulatedWorld
from appliance.hk_study import PARAMETER_SETS, render
from tests.conftest import SMALL_RIG, deep_merge

# Pixel by pixel: no light spread between pixels, under the skin or by the camera, and a
# finger that holds still.
PLAIN = {"rig": {"light_model": "distant"},
         "simulator": {"cast_shadows": False, "subsurface_blur_mm": 0.0, "camera_blur_px": 0.0, "tremor_mm": 0.0}}


def world(simulator: dict) -> SimulatedWorld:
    return SimulatedWorld.from_config(AppConfig(**deep_merge(deep_merge(SMALL_RIG, PLAIN), {"simulator": simulator})))


@pytest.mark.parametrize("parameter_set", ["A", "B"])
def test_hk_skin_adds_single_scattering_to_lambertian(parameter_set):
    lambertian = world({"reflectance": "lambertian"})
    hk = world({"reflectance": "hk", "hk_parameter_set": parameter_set, "hk_sigma_q": 80.0})
    skin = hk.surface.mask
    led = hk.leds[2]
    added = hk._led_transport(2) - lambertian._led_transport(2)
    light = np.broadcast_to(led.direction, (int(skin.sum()), 1, 3))
    expected = render(hk.surface.normals[skin], np.zeros(skin.sum()), np.full(skin.sum(), 80.0), light,
                      params=PARAMETER_SETS[parameter_set], model=1)[:, 0]
    np.testing.assert_allclose(added[skin], expected, rtol=1e-5, atol=1e-6)  # float32 transport
    lit = skin & (lambertian._led_transport(2) > 0)
    assert np.median(added[lit] / lambertian._led_transport(2)[lit]) > 0.05  # a visible part of skin light
    np.testing.assert_array_equal(added[~skin], 0.0)  # the background is not skin


def test_hk_with_specular_adds_the_oil_lobe():
    matte = world({"reflectance": "hk"})._led_transport(0)
    glossy = world({"reflectance": "hk+specular", "specular_strength": 0.6})._led_transport(0)
    assert np.all(glossy >= matte - 1e-6) and glossy.max() > 1.2 * matte.max()
