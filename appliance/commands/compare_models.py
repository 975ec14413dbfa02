"""``appliance compare-models CAPTURE --out DIR``: HK skin model against Lambertian.

Reproduces the report's comparison offline on one capture (or DiLiGenT folder): the
Lambertian pipeline, then both HK models fitted per pixel from its solution. ``--leds``
repeats it with 4, 5 or 7 images, ``--blur`` on blurred images.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import cv2
import numpy as np

from appliance import __version__
from appliance.commands.options import parse_led_list
from appliance.errors import BadInput
from appliance.pipeline.hk import PARAMETER_SETS
from appliance.pipeline.hk_comparison import HK_MIN_LIGHTS, compare_models_on_frames
from appliance.processing import reconstruction_settings
from appliance.storage.atomic import atomic_folder
from appliance.storage.capture_folder import read_input_folder


def parse_thresholds(text: str) -> list[float]:
    """``"1,100"`` -> ``[1.0, 100.0]``."""
    try:
        return [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"thresholds must be numbers separated by commas, got {text!r}") from None


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("compare-models", help="compare the HK skin model with Lambertian on a capture")
    parser.add_argument("folder", type=Path, help="capture folder (capture.json) or DiLiGenT-layout folder")
    parser.add_argument("--out", required=True, type=Path, help="folder to create for the comparison (must not exist)")
    parser.add_argument("--leds", type=parse_led_list, help="use only these LEDs, e.g. 1,3,5,7 (at least 4)")
    parser.add_argument("--blur", type=float, default=0.0, metavar="SIGMA",
                        help="Gaussian blur of every image first, sigma in pixels (default 0: none)")
    parser.add_argument("--parameter-set", choices=sorted(PARAMETER_SETS), default="A",
                        help="HK skin parameters (default A)")
    parser.add_argument("--fresnel", choices=("report", "physical"), default="report",
                        help="T12*T21 of Model 2: the report's (1-R^2)(1-R^2) or the physical (1-R)(1-R)")
    parser.add_argument("--sigma-q-thresholds", type=parse_thresholds, default=[1.0, 100.0], metavar="T1,T2",
                        help="count pixels with sigma_q above these (default 1,100)")
    parser.add_argument("--pitch-mm", type=float, help="pixel pitch in mm (overrides capture.json)")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace, config_loader) -> int:
    if not args.blur >= 0:
        raise BadInput(f"--blur must be 0 or more pixels, got {args.blur}")
    if args.pitch_mm is not None and not args.pitch_mm > 0:
        raise BadInput(f"--pitch-mm must be positive, got {args.pitch_mm}")
    if args.out.exists():
        raise BadInput(f"{args.out} exists already; choose a new folder")
    config = config_loader()
    data = read_input_folder(args.folder, pixel_pitch_mm=args.pitch_mm)
    if args.leds:
        data = data.select_leds(args.leds)
    if len(data.led_numbers) < HK_MIN_LIGHTS:
        raise BadInput(f"the HK model has 4 unknowns per pixel and needs at least 4 LEDs, got {data.led_numbers}")
    frames, ambient = data.frames, data.ambient
    if args.blur > 0:
        frames = np.stack([blurred(frame, args.blur) for frame in frames])
        ambient = None if ambient is None else blurred(ambient, args.blur)
    truth = data.truth or {}
    comparison = compare_models_on_frames(
        frames,
        data.lights,
        bit_depth=data.bit_depth,
        params=PARAMETER_SETS[args.parameter_set],
        fresnel=args.fresnel,
        ambient=ambient,
        pixel_pitch_mm=data.pixel_pitch_mm,
        mask=data.mask,
        settings=reconstruction_settings(config.pipeline),
        sigma_q_thresholds=args.sigma_q_thresholds,
        truth_normals=truth.get("normals"),
    )
    summary = {
        "software": f"fingerprint-appliance {__version__}",
        "method": "hk-vs-lambertian",
        "capture": str(args.folder),
        "leds": data.led_numbers,
        "blur_sigma_px": args.blur,
        "parameter_set": args.parameter_set,
        "light_model": "near" if data.lights.any_near else "distant",
        "pipeline": dataclasses.asdict(reconstruction_settings(config.pipeline)),
        "figures": comparison.figures,
    }
    with atomic_folder(args.out) as folder:
        for name, image in comparison.maps.items():
            np.save(folder / f"{name}.npy", image)
        (folder / "comparison.json").write_text(json.dumps(summary, indent=2), encoding="utf-8")
    print(json.dumps(headline(comparison.figures, args.out), indent=2))
    return 0


def blurred(image: np.ndarray, sigma_px: float) -> np.ndarray:
    """Gaussian blur in float32; the values keep their bit depth's scale."""
    return cv2.GaussianBlur(image.astype(np.float32), (0, 0), sigma_px)


def headline(figures: dict, out: Path) -> dict:
    """The figures a person reads first: energies, sigma_q counts, fitted pixels."""
    models = ("lambertian", "hk_model_1", "hk_model_2")
    report = {
        "out": str(out),
        "compared_pixels": figures["compared_pixels"],
        "energy_total": {name: figures[name]["energy_total"] for name in models},
        "fitted_pixels": {name: figures[name]["fitted_pixels"] for name in models[1:]},
        "sigma_q_above": {name: figures[name]["sigma_q_above"] for name in models[1:]},
    }
    if "angular_error_deg" in figures:
        report["median_angular_error_deg"] = {
            name: (errors or {}).get("median") for name, errors in figures["angular_error_deg"].items()
        }
    return report
