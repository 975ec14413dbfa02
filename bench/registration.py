"""A trembling finger, its frames registered or not: accuracy, the shifts found, and time.

Run from the repository root::

    .venv/bin/python -m bench.registration                      # 0.3 and 1.3 MP
    .venv/bin/python -m bench.registration --tremors 0,0.02 --sizes 1.3

For every scene, size and tremor (``simulator.tremor_mm``: the standard deviation of the
finger's sideways offset along each image axis, drawn afresh for every frame) it renders
one capture on the calibrated rig of ``bench.reconstruct`` and reconstructs it twice, with
``pipeline.register_frames`` off and on, judged against the simulator's truth where the
capture had the finger (the mean of its LED frames' offsets). It prints the normals' mean
error on the skin sloping under 60°, the depth's RMS error there, the registration's
error against the true shifts (RMS over the frames and both axes, pixels; the true shifts
taken about their mean, as the registration's are), its rounds, whether it converged (and
whether only after a pass on the frames' shading, ``register.frame_shifts``), whether the shifts were
applied (all under 0.1 px: not), and the registration's and the whole reconstruction's
seconds (one run each, so only a rough
guide; ``bench.reconstruct`` times every stage against a baseline measured in the same
run).
"""

from __future__ import annotations

import argparse
import copy
import time

import numpy as np

from appliance.pipeline.evaluate import MODERATE_SLOPE_DEG, angular_error_deg, depth_error, slope_deg
from appliance.pipeline.reconstruct import ReconstructionSettings, reconstruct
from bench.calibrated_rig import add_argument as add_rig_argument
from bench.reconstruct import SCENES, render


def run(scene_name: str, size: str, tremor_mm: float, rig: str) -> list[dict]:
    scene = copy.deepcopy(SCENES[scene_name])
    scene["simulator"]["tremor_mm"] = tremor_mm
    _, world, inputs = render(scene, size, rig)
    truth = world.ground_truth()
    true = world.capture_shifts_px()
    true -= true.mean(axis=0)  # about their mean, as the registration's are
    slope = slope_deg(world.surface.smooth_normals)
    rows = []
    for register in (False, True):
        started = time.perf_counter()
        result = reconstruct(inputs.frames, inputs.lights, bit_depth=10, ambient=inputs.ambient, gains=inputs.gains,
                             pixel_pitch_mm=inputs.pixel_pitch_mm,
                             settings=ReconstructionSettings(register_frames=register))
        elapsed = time.perf_counter() - started
        moderate = result.mask & truth["mask"] & (slope < MODERATE_SLOPE_DEG)
        registration = result.figures.get("registration")
        found = np.array(registration["frame_shifts_px"]) if registration else np.zeros_like(true)
        rows.append({
            "scene": scene_name, "size": size, "tremor_mm": tremor_mm, "registered": register,
            "mean_deg": float(angular_error_deg(result.normals, truth["normals"], moderate).mean()),
            "depth_um": float(1000 * np.sqrt(np.mean(depth_error(result.depth, truth["depth"], moderate) ** 2))),
            "true_rms_px": float(np.sqrt(np.mean(true**2))),
            "shift_error_px": float(np.sqrt(np.mean((found - true) ** 2))),
            "rounds": registration["rounds"] if registration else 0,
            "converged": bool(registration and registration["converged"]),
            "from_shading": bool(registration and registration["from_shading"]),
            "applied": bool(registration and registration["applied"]),
            "registration_s": result.timings_s.get("registration", 0.0),
            "total_s": elapsed,
        })
    return rows


def print_table(rows: list[dict]) -> None:
    header = (f"{'scene':<12}{'MP':>5}{'tremor mm':>11}{'registered':>12}{'mean deg':>10}{'depth um':>10}"
              f"{'shifts px':>11}{'error px':>10}{'rounds':>8}{'converged':>11}{'applied':>9}{'reg s':>8}{'total s':>9}")
    print(header)
    print("-" * len(header))
    for r in rows:
        print(f"{r['scene']:<12}{r['size']:>5}{r['tremor_mm']:>11.3f}{'yes' if r['registered'] else 'no':>12}"
              f"{r['mean_deg']:>10.2f}{r['depth_um']:>10.1f}{r['true_rms_px']:>11.2f}{r['shift_error_px']:>10.3f}"
              f"{r['rounds']:>8}{converged(r):>11}{'yes' if r['applied'] else 'no':>9}{r['registration_s']:>8.3f}"
              f"{r['total_s']:>9.3f}")
    print("(shifts px: the frames' true shifts about their mean, RMS; error px: the registration's, against them;"
          "\n unregistered, the error is the shifts themselves; converged: 'shading' where the ridges' pass alone"
          "\n did not and the shifts were told first from the blurred frames)")


def converged(row: dict) -> str:
    if not row["registered"]:
        return "-"
    return ("shading" if row["from_shading"] else "yes") if row["converged"] else "no"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="0.3,1.3", help="comma-separated megapixel sizes: 0.3, 1.3, 5")
    parser.add_argument("--scenes", default="lambertian,specular", help="comma-separated scene names")
    parser.add_argument("--tremors", default="0,0.01,0.02", help="comma-separated tremors, mm")
    add_rig_argument(parser)
    args = parser.parse_args(argv)
    rows = []
    for size in args.sizes.split(","):
        for scene in args.scenes.split(","):
            for tremor in args.tremors.split(","):
                rows += run(scene, size, float(tremor), args.rig)
                print(f"done: {scene} at {size} MP, tremor {tremor} mm", flush=True)
    print_table(rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
