"""The report's study of the HK skin model against Lambertian, on simulated captures.

Renders two skins with the simulated rig (near LEDs, cast shadows, sensor noise):
Lambertian with a specular lobe, and HK skin (parameter set A), and runs
``compare-models``'s comparison on each with 4, 5 and 7 LEDs and with 7 blurred frames,
fitting both HK models with both parameter sets. Prints one markdown table: per scene,
LEDs, blur, model and parameter set, the total energy relative to Lambertian's, the
share of compared pixels with sigma_q above 1 and 100, the median angular error
against the simulator's truth and the fit time. Run from the repository root::

    .venv/bin/python -m bench.hk_study                     # 320x240, a minute or so on two cores
    .venv/bin/python -m bench.hk_study --region shadowed   # the same, over shadowed pixels only
"""

from __future__ import annotations

import argparse

from appliance.config import AppConfig
from appliance.hardware.simulated import SimulatedWorld
from appliance.hk_study.report import compare_capture, markdown_table, number, percent, split_model
from appliance.hk_study import PARAMETER_SETS
from appliance.hk_study.frame_comparison import REGIONS
from appliance.reconstruction.inputs import reconstruction_settings, rig_lights
from appliance.storage.capture_folder import CaptureData

# Reflectance models compared pixel by pixel: the finger holds still.
SCENES = {
    "lambertian+specular": {"reflectance": "lambertian+specular", "tremor_mm": 0.0},
    "hk A": {"reflectance": "hk", "hk_parameter_set": "A", "tremor_mm": 0.0},
}
# LED subsets spread around the ring of seven, and whether the frames are blurred
RUNS = [((1, 3, 5, 7), False), ((1, 2, 4, 5, 7), False), ((1, 2, 3, 4, 5, 6, 7), False),
        ((1, 2, 3, 4, 5, 6, 7), True)]
HEADER = ["scene", "LEDs", "blur (px)", "model", "set", "energy / Lambertian",
          "sigma_q > 1", "sigma_q > 100", "median error (deg)", "fit time (s)"]


def simulated_capture(scene: dict, width: int, height: int, pitch_mm: float) -> tuple[AppConfig, CaptureData]:
    """The configured rig and an in-memory capture of a simulated finger, with its truth."""
    config = AppConfig(
        camera={"backend": "simulated", "width": width, "height": height, "bit_depth": 10},
        rig={"pixel_pitch_mm": pitch_mm},
        simulator={"finger_width_mm": 12.0, "tip_offset_mm": 2.0, **scene},
    )
    world = SimulatedWorld.from_config(config)
    ambient, frames = world.render_sequence()
    leds = list(range(1, len(world.leds) + 1))
    return config, CaptureData(frames=frames, lights=rig_lights(config, leds), bit_depth=world.bit_depth,
                               led_numbers=leds, ambient=ambient, pixel_pitch_mm=pitch_mm,
                               truth=world.ground_truth())


def table_lines(scene: str, leds: tuple[int, ...], blur_px: float, rows: list[dict]) -> list[list[str]]:
    """The study's table lines of one comparison, from its region rows."""
    lambertian = rows[0]["energy_total"]
    lines = []
    for row in rows:
        shares = row["sigma_q_above_share"] or {}
        errors = row["angular_error_deg"] or {}
        lines.append([scene, str(len(leds)), f"{blur_px:g}", *split_model(row["model"]),
                      number(row["energy_total"] / lambertian if lambertian else None),
                      percent(shares.get("1.0")), percent(shares.get("100.0")),
                      number(errors.get("median")), number(row.get("fit_time_s"))])
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--width", type=int, default=320)
    parser.add_argument("--height", type=int, default=240)
    parser.add_argument("--pitch-mm", type=float, default=0.064, help="keeps a 12 mm finger in the frame")
    parser.add_argument("--blur", type=float, default=1.5, help="sigma of the blurred run, pixels")
    parser.add_argument("--region", choices=REGIONS, default="all", help="pixels the table counts")
    args = parser.parse_args()

    lines = []
    for scene, simulator in SCENES.items():
        config, data = simulated_capture(simulator, args.width, args.height, args.pitch_mm)
        for leds, blur in RUNS:
            blur_px = args.blur if blur else 0.0
            comparison = compare_capture(data.select_leds(list(leds)), parameter_sets=PARAMETER_SETS,
                                         settings=reconstruction_settings(config.pipeline), blur_px=blur_px)
            lines += table_lines(scene, leds, blur_px, comparison.figures["regions"][args.region])
    print(f"{args.width}x{args.height} px at {args.pitch_mm} mm, {args.region} compared pixels")
    print(markdown_table(HEADER, lines))


if __name__ == "__main__":
    main()
