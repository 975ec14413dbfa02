"""Reconstruction accuracy, speed and memory on simulated fingers, in one run.

Run from the repository root::

    .venv/bin/python -m bench.reconstruct                 # 0.3, 1.3 and 5 MP
    .venv/bin/python -m bench.reconstruct --sizes 0.3     # quicker

For every scene and size it prints the mean and median angular error of the normals
against the simulator's truth and the depth error (RMS after removing the constant, in
micrometres) on the skin sloping under 60° (all of which every mask holds, so that a
wider mask is judged on the same pixels), the same mean over all the skin the mask holds
("all mean"), the share of the skin sloping 60-80° that the mask holds and its mean error,
the ridge-spacing error in the 500 ppi print (median and worst usable
block), per-stage times (medians over repeats; "samples" is the gather of the masked
pixels' values, which the baseline below takes untimed) and the peak memory of one
reconstruction (tracemalloc, numpy's allocations included). The baseline, measured in
the same run on the same frames, mask and light geometry, is plain least squares on
every value with no rejection; it is timed after every repeat of the pipeline, and a
third table gives each stage's median time as a multiple of the baseline's median, so
that the figures hold on a busy machine too, and the whole reconstruction's CPU seconds
(the process's, FFT threads included) as a multiple of the baseline's. The pipeline runs
on ``--threads`` threads (default: one per core, as the appliance does); the baseline is
one single-threaded solve (BLAS on one thread), as it always was.

The rig is built with errors and calibrated before any finger is seen (``--rig as-built``,
the default; ``bench/calibrated_rig.py``): the pipeline knows the LEDs only from the
product's own calibration procedure, run on the simulated rig, as a real one would.
``--scene KEY=VALUE`` changes a simulator setting of every scene, ``--pipeline KEY=VALUE``
a pipeline setting (``config.yaml``'s ``pipeline`` section), e.g. ``register_frames=false``.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
import tracemalloc

import numpy as np
from threadpoolctl import threadpool_limits

from appliance.config import AppConfig
from appliance.hardware.simulated import SimulatedWorld
from appliance.pipeline.evaluate import (
    MODERATE_SLOPE_DEG,
    STEEP_SLOPE_DEG,
    angular_error_deg,
    depth_error,
    slope_deg,
    spacing_errors,
)
from appliance.pipeline.lambertian import plain_least_squares
from appliance.pipeline.quality import block_figures
from appliance.camera_frame import pixel_grid_mm
from appliance.pipeline.reconstruct import (
    ReconstructionSettings,
    lights_at,
    make_samples,
    reconstruct,
)
from appliance.pipeline.ridges import PPI_500_MM
from bench.calibrated_rig import PipelineInputs, pipeline_inputs, simulator_settings
from bench.settings import add_arguments as add_setting_arguments
from bench.settings import overrides, pipeline_settings
from bench.calibrated_rig import add_argument as add_rig_argument

# Megapixels -> (width, height, pixel pitch mm) of common sensors: the same finger at every
# size, but the 1.3 MP sensor's 5:4 frame sees 1.3 mm more of its length than the 4:3 ones.
SIZES = {
    "0.3": (640, 480, 0.04),
    "1.3": (1280, 1024, 0.02),
    "5": (2592, 1944, 0.01),
}
# lambertian: matte skin, distant LEDs; specular: + an oily lobe twice the default's
# strength and an exposure that clips it (attached and cast shadows throughout);
# near: the same skin under near LEDs (inverse-square falloff, per-pixel directions).
SCENES = {
    "lambertian": {"rig": {"light_model": "distant"}, "simulator": {"reflectance": "lambertian"}},
    "specular": {
        "rig": {"light_model": "distant"},
        "simulator": {"specular_strength": 0.5, "exposure_gain": 1.1},
    },
    "near": {
        "rig": {"light_model": "near"},
        "simulator": {"specular_strength": 0.5, "exposure_gain": 1.1},
    },
}


def render(scene: dict, size: str, rig: str, simulator: dict | None = None) -> tuple[AppConfig, SimulatedWorld, PipelineInputs]:
    """The scene's capture on ``rig`` (``calibrated_rig.RIGS``), as the pipeline takes it;
    ``simulator`` settings over the scene's."""
    width, height, pitch = SIZES[size]
    config = AppConfig(
        camera={"backend": "simulated", "width": width, "height": height, "bit_depth": 10},
        rig={**scene["rig"], "pixel_pitch_mm": pitch},
        simulator={**scene["simulator"], **simulator_settings(rig), **(simulator or {})},
    )
    world = SimulatedWorld.from_config(config)
    ambient, frames = world.render_sequence()
    return config, world, pipeline_inputs(config, rig, frames, ambient)


def plain_baseline(result, inputs: PipelineInputs) -> tuple[np.ndarray, float, float]:
    """Normals of plain least squares at the robust solve's geometry, its wall and CPU seconds."""
    mask, lights, ambient = result.mask, inputs.lights, inputs.ambient
    raw = inputs.frames.astype(np.float32)
    x, y = pixel_grid_mm(mask.shape, inputs.pixel_pitch_mm)
    lit = np.clip(raw - ambient, 0, None)
    if inputs.gains is not None:  # flat-fielded as the pipeline's samples are
        lit /= inputs.gains
    samples = make_samples(lit, raw >= 1e9, ambient.astype(np.float32), mask, x, y)
    with threadpool_limits(limits=1, user_api="blas"):  # as the pipeline runs
        started, cpu_started = time.perf_counter(), time.process_time()
        directions, irradiance = lights_at(samples, lights, result.depth[mask])
        solution = plain_least_squares(samples.lit / irradiance, directions)
        elapsed, cpu = time.perf_counter() - started, time.process_time() - cpu_started
    normals = np.full(mask.shape + (3,), np.nan)
    normals[mask] = solution.normals
    return normals, elapsed, cpu


def run(scene_name: str, size: str, repeats: int, rig: str = "as-built", simulator: dict | None = None,
        settings: ReconstructionSettings = ReconstructionSettings()) -> dict:
    config, world, inputs = render(SCENES[scene_name], size, rig, simulator)
    truth = world.ground_truth()
    frames = inputs.frames

    def once():
        return reconstruct(frames, inputs.lights, bit_depth=10, ambient=inputs.ambient, gains=inputs.gains,
                           pixel_pitch_mm=inputs.pixel_pitch_mm, settings=settings)

    timings, totals, baseline_times, cpu_totals, baseline_cpus = [], [], [], [], []
    for _ in range(repeats):
        started, cpu_started = time.perf_counter(), time.process_time()
        result = once()
        totals.append(time.perf_counter() - started)
        cpu_totals.append(time.process_time() - cpu_started)
        timings.append(result.timings_s)
        baseline_normals, baseline_s, baseline_cpu = plain_baseline(result, inputs)
        baseline_times.append(baseline_s)
        baseline_cpus.append(baseline_cpu)
    tracemalloc.start()
    once()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()

    # Judged by the true slope of the skin, so that masks of different extent compare
    # like with like: the steep skin a mask gains has its own, larger errors.
    common = result.mask & truth["mask"]
    slope = slope_deg(world.surface.smooth_normals)
    moderate = common & (slope < MODERATE_SLOPE_DEG)
    steep_skin = truth["mask"] & (slope >= MODERATE_SLOPE_DEG) & (slope <= STEEP_SLOPE_DEG)
    robust = angular_error_deg(result.normals, truth["normals"], moderate)
    plain = angular_error_deg(baseline_normals, truth["normals"], moderate)
    steep = angular_error_deg(result.normals, truth["normals"], common & steep_skin)
    depth_um = 1000 * np.sqrt(np.mean(depth_error(result.depth, truth["depth"], moderate) ** 2))
    blocks = block_figures(result.fingerprint, result.fingerprint < 255, pitch_mm=PPI_500_MM)
    truth_print = world.truth_print()
    spacing = np.abs(spacing_errors(result.fingerprint, result.fingerprint < 255, truth_print.image,
                                    truth_print.mask, pitch_mm=PPI_500_MM)) * 100
    stages = {name: statistics.median(t.get(name, 0.0) for t in timings) for name in timings[0]}
    return {
        "scene": scene_name,
        "size": size,
        "pixels": frames.shape[1] * frames.shape[2],
        "mask_share": float(result.mask.mean()),
        "mean_deg": float(robust.mean()),
        "median_deg": float(np.median(robust)),
        "plain_mean_deg": float(plain.mean()),
        "plain_median_deg": float(np.median(plain)),
        "all_mean_deg": float(angular_error_deg(result.normals, truth["normals"], common).mean()),
        "steep_kept": float((common & steep_skin).sum() / steep_skin.sum()),
        "steep_mean_deg": float(steep.mean()) if steep.size else float("nan"),
        "depth_rms_um": float(depth_um),
        "spacing_median_pct": float(np.median(spacing)) if spacing.size else float("nan"),
        "spacing_max_pct": float(spacing.max()) if spacing.size else float("nan"),
        "usable_area_mm2": float(blocks.usable.sum() * (32 * PPI_500_MM) ** 2),
        "total_s": statistics.median(totals),
        "stages_s": stages,
        "plain_solve_s": statistics.median(baseline_times),
        "cpu_s": statistics.median(cpu_totals),
        "plain_cpu_s": statistics.median(baseline_cpus),
        "peak_mb": peak / 2**20,
    }


def print_tables(rows: list[dict]) -> None:
    print("\nAccuracy against the simulator's ground truth (robust pipeline vs plain least squares)")
    print("(mean, median, plain, depth: skin sloping under 60°; all mean: all the skin in the mask;"
          " 60-80°: the share of that skin in the mask, and its mean error)")
    header = (f"{'scene':<12}{'MP':>5}{'mean deg':>10}{'median':>8}{'plain mean':>12}{'plain med':>11}"
              f"{'ratio':>7}{'all mean':>10}{'60-80 kept':>12}{'60-80 deg':>11}{'depth um':>10}"
              f"{'spacing med %':>15}{'max %':>7}{'usable mm2':>12}")
    print(header)
    print("-" * len(header))
    for r in rows:
        print(f"{r['scene']:<12}{r['size']:>5}{r['mean_deg']:>10.2f}{r['median_deg']:>8.2f}{r['plain_mean_deg']:>12.2f}"
              f"{r['plain_median_deg']:>11.2f}{r['mean_deg'] / r['plain_mean_deg']:>7.2f}{r['all_mean_deg']:>10.2f}"
              f"{r['steep_kept']:>12.2f}{r['steep_mean_deg']:>11.2f}{r['depth_rms_um']:>10.1f}"
              f"{r['spacing_median_pct']:>15.2f}{r['spacing_max_pct']:>7.2f}{r['usable_area_mm2']:>12.0f}")
    stage_names = sorted({name for r in rows for name in r["stages_s"]},
                         key=["mask", "near_light", "registration", "samples", "normals", "integration", "ridges"].index)
    print("\nTime (median seconds over repeats) and peak memory of one reconstruction")
    header = f"{'scene':<12}{'MP':>5}{'total s':>9}" + "".join(f"{n:>14}" for n in stage_names) + \
        f"{'plain LS s':>12}{'peak MB':>9}"
    print(header)
    print("-" * len(header))
    for r in rows:
        print(f"{r['scene']:<12}{r['size']:>5}{r['total_s']:>9.3f}"
              + "".join(f"{r['stages_s'].get(n, 0.0):>14.3f}" for n in stage_names)
              + f"{r['plain_solve_s']:>12.3f}{r['peak_mb']:>9.0f}")
    print("\nEach stage's median time as a multiple of plain least squares' (timed in the same run)")
    header = f"{'scene':<12}{'MP':>5}{'total x':>9}" + "".join(f"{n + ' x':>16}" for n in stage_names) + \
        f"{'total CPU x':>13}{'CPU s':>8}{'plain CPU s':>13}"
    print(header)
    print("-" * len(header))
    for r in rows:
        base = r["plain_solve_s"]
        print(f"{r['scene']:<12}{r['size']:>5}{r['total_s'] / base:>9.1f}"
              + "".join(f"{r['stages_s'].get(n, 0.0) / base:>16.2f}" for n in stage_names)
              + f"{r['cpu_s'] / r['plain_cpu_s']:>13.1f}{r['cpu_s']:>8.3f}{r['plain_cpu_s']:>13.3f}")
    print("(total CPU x: the process's CPU seconds for one reconstruction over those of the baseline;\n"
          " waiting for a core does not count, so it holds on a loaded machine better than wall time)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="0.3,1.3,5", help="comma-separated megapixel sizes: 0.3, 1.3, 5")
    parser.add_argument("--scenes", default=",".join(SCENES), help="comma-separated scene names")
    parser.add_argument("--repeats", type=int, default=3, help="timed repeats per case (5 MP: at most 2)")
    parser.add_argument("--threads", type=int,
                        help="the pipeline's threads (pipeline.threads, which --pipeline may set too; default 0: one "
                             "per core); the baseline uses one")
    add_rig_argument(parser)
    add_setting_arguments(parser)
    args = parser.parse_args(argv)
    try:
        simulator = overrides("--scene", args.scene, "simulator")
        settings = pipeline_settings(args.pipeline)
    except ValueError as error:
        print(error, file=sys.stderr)
        return 2
    if args.threads is not None:
        settings = dataclasses.replace(settings, threads=args.threads)
    rows = []
    for size in args.sizes.split(","):
        for scene in args.scenes.split(","):
            repeats = min(args.repeats, 2) if size == "5" else args.repeats
            rows.append(run(scene, size, repeats, args.rig, simulator, settings))
            print(f"done: {scene} at {size} MP", flush=True)
    print_tables(rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
