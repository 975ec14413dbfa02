"""``appliance calibrate pitch|sphere|white|reset``: measure the rig into a calibration folder.

Run them in that order: the pitch puts the sphere's highlights in mm, and the sphere's LED
positions are the light model the white target's gain maps are relative to. Each step
merges its results into the record already in ``--out`` (default: the installed
calibration in the store's state directory, replaced atomically as ``PUT /v1/calibration``
does). A record that would make captures fail is refused, not written. With
``--simulate`` the configured simulated rig renders the target, so the whole procedure
runs without hardware. ``reset`` removes the installed calibration.

Image folders hold ``led1.png`` .. ``led{K}.png`` (K the configured LED count) and
optionally ``ambient.png`` (every LED off). A sphere folder also holds ``placement.json``,
``{"centre_z_mm": 4.0}``, the height of the sphere's centre above the reference plane,
and optionally ``short/led1.png`` .. ``short/led{K}.png``: the same LEDs at an exposure
short enough that the highlights do not clip, where they are measured (clipped, they are
known only to the pixel grid).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from appliance.calibration import flatfield, lens, sphere, triangulate
from appliance.calibration.apply import apply_calibration
from appliance.calibration.record import (
    CalibrationRecord,
    LedCalibration,
    merge,
    read_record_if_present,
    record_json,
    utc_now,
    write_record,
)
from appliance.config import AppConfig
from appliance.errors import BadInput, NotFound
from appliance.hardware.simulated import rig_leds
from appliance.reconstruction.inputs import CALIBRATION_FOLDER, check_calibration, rig_lights
from appliance.storage.calibration import CalibrationStore
from appliance.simulation import targets
from appliance.simulation.render import expose
from appliance.storage.capture_folder import read_image, read_images
from appliance.validation import MAX_DOCUMENT_BYTES, read_limited


def parse_corners(text: str) -> tuple[int, int]:
    """``"10x7"`` -> ``(10, 7)``: inner corners across and down."""
    try:
        across, down = (int(part) for part in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"corners must look like 10x7, got {text!r}") from None
    if across < 3 or down < 3:
        raise argparse.ArgumentTypeError(f"a board needs at least 3x3 inner corners, got {text!r}")
    return across, down


def configure(parser: argparse.ArgumentParser) -> None:
    steps = parser.add_subparsers(dest="step", required=True, parser_class=type(parser))
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--out", type=Path, help="calibration folder to update (default: <store>/calibration)")
    common.add_argument("--simulate", action="store_true", help="render the target with the simulated rig")

    pitch = steps.add_parser("pitch", parents=[common], help="pixel pitch and lens distortion from a checkerboard")
    pitch.add_argument("image", nargs="?", type=Path, help="image of the checkerboard on the reference plane")
    pitch.add_argument(
        "--square-mm", type=float, help="side of one square, mm (simulated: the board fills the frame)"
    )
    pitch.add_argument("--corners", type=parse_corners, default=(10, 7), help="inner corners, e.g. 10x7")
    pitch.add_argument("--simulate-k1", type=float, default=0.0, help="radial distortion k1 of the simulated lens")
    pitch.add_argument("--simulate-k2", type=float, default=0.0, help="radial distortion k2 of the simulated lens")
    pitch.set_defaults(handler=run_pitch)

    spheres = steps.add_parser("sphere", parents=[common], help="LED directions and positions from a chrome sphere")
    spheres.add_argument("folders", nargs="*", type=Path,
                         help="one image folder per sphere placement (led*.png, placement.json, optional short/)")
    spheres.add_argument("--radius-mm", type=float, help="sphere radius, mm (simulated: a fifth of the frame height)")
    spheres.set_defaults(handler=run_sphere)

    white = steps.add_parser("white", parents=[common], help="flat-field gain maps from a matte white plane")
    white.add_argument("folder", nargs="?", type=Path, help="image folder of the white plane")
    white.add_argument("--height-mm", type=float, default=0.0, help="height of the plane above z = 0, mm")
    white.add_argument("--simulate-vignetting", type=float, default=0.0, help="light lost in the simulated corners")
    white.set_defaults(handler=run_white)

    reset = steps.add_parser("reset", help="remove the installed calibration (captures use the configured rig)")
    reset.set_defaults(handler=run_reset)


# --- inputs -------------------------------------------------------------------------------


def _check_inputs(args: argparse.Namespace, given: bool) -> None:
    if args.simulate == given:
        raise BadInput("give image input or --simulate, not both" if given else "give image input or --simulate")


def read_led_folder(folder: Path, led_count: int, bit_depth: int,
                    what: str | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """``led1.png`` .. ``led{K}.png`` as ``(K, H, W)`` and ``ambient.png`` if present;
    ``what`` names the folder in errors (default its name)."""
    if not folder.is_dir():
        raise BadInput(f"{folder} is not a folder")
    what = what or folder.name
    names = [f"led{n}.png" for n in range(1, led_count + 1)]
    images = read_images([(folder / name, what) for name in names])
    ambient = read_image(folder / "ambient.png", what=what) if (folder / "ambient.png").exists() else None
    for name, image in zip(names + ["ambient.png"], images + [ambient]):
        if image is None:
            continue
        if image.shape != images[0].shape:
            raise BadInput(f"{what}: {name} is {image.shape[1]}x{image.shape[0]}, led1.png is "
                           f"{images[0].shape[1]}x{images[0].shape[0]}")
        if image.max() > 2**bit_depth - 1:
            raise BadInput(f"{what}: {name} has values above the camera's {bit_depth}-bit maximum")
    return np.stack(images), ambient


# A sphere folder's subfolder with the same LEDs at an exposure that leaves the highlights unclipped.
SHORT_EXPOSURE_FOLDER = "short"


def read_placement_height(folder: Path) -> float:
    path = folder / "placement.json"
    try:
        meta = json.loads(read_limited(path, limit=MAX_DOCUMENT_BYTES).decode("utf-8"))
        height = meta["centre_z_mm"]
    except FileNotFoundError:
        raise BadInput(f"{folder.name}: placement.json is missing (it gives centre_z_mm)") from None
    except OSError as exc:
        raise BadInput(f"{folder.name}: cannot read placement.json: {exc.strerror}") from None
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError):
        raise BadInput(f"{folder.name}: placement.json must be an object with a number centre_z_mm") from None
    if isinstance(height, bool) or not isinstance(height, (int, float)) or not np.isfinite(height):
        raise BadInput(f"{folder.name}: centre_z_mm must be a number, got {height!r}")
    return float(height)


def simulated_camera(config: AppConfig):
    """``take(radiance) -> raw frame`` with the configured sensor, fresh noise each frame."""
    rng = np.random.default_rng(config.simulator.seed + 2)

    def take(radiance: np.ndarray) -> np.ndarray:
        return expose(radiance, bit_depth=config.camera.bit_depth, scene=config.simulator, rng=rng)

    return take


def frame_shape(config: AppConfig) -> tuple[int, int]:
    return config.camera.height, config.camera.width


# --- the record ---------------------------------------------------------------------------


def output_folder(args: argparse.Namespace, config: AppConfig) -> Path:
    return args.out if args.out is not None else Path(config.store.path) / CALIBRATION_FOLDER


def save(folder: Path, earlier: CalibrationRecord | None, later: CalibrationRecord, summary: dict,
         config: AppConfig) -> int:
    """Merge ``later`` into the record in ``folder``: install it there when ``folder`` is the
    store's calibration, else write it as a plain record folder. Refused (exit 2) when the
    result would make captures fail."""
    if earlier is not None and earlier.image_shape and later.image_shape and earlier.image_shape != later.image_shape:
        raise BadInput(
            f"the images are {later.image_shape}, the calibration in {folder} was made at {earlier.image_shape}"
        )
    merged = merge(earlier, later)
    check_calibration(merged, config)
    state_dir = Path(config.store.path)
    if folder.absolute() == (state_dir / CALIBRATION_FOLDER).absolute():
        gains = {f"gain_led{n}": led.gain for n, led in merged.leds.items() if led.gain is not None}
        CalibrationStore(state_dir).install(record_json(merged), gains)
    else:
        write_record(folder, merged, replace=True)
    print(json.dumps({"out": str(folder), **summary}, indent=2))
    return 0


def run_reset(args: argparse.Namespace, config_loader) -> int:
    state_dir = Path(config_loader().store.path)
    try:
        CalibrationStore(state_dir).remove()
    except NotFound:
        print(f"no calibration is installed in {state_dir}")
        return 0
    print(f"removed the calibration installed in {state_dir}; captures use the configured rig")
    return 0


# --- the steps ----------------------------------------------------------------------------


def run_pitch(args: argparse.Namespace, config_loader) -> int:
    config = config_loader()
    _check_inputs(args, args.image is not None)
    if args.simulate:
        shape = frame_shape(config)
        squares = (args.corners[0] + 1, args.corners[1] + 1)
        # The largest board that leaves a one-square white margin all round.
        frame_mm = (shape[1] * config.rig.pixel_pitch_mm, shape[0] * config.rig.pixel_pitch_mm)
        square_mm = args.square_mm or round(min(frame_mm[0] / (squares[0] + 2), frame_mm[1] / (squares[1] + 2)), 2)
        radiance = targets.checkerboard_radiance(
            shape, config.rig.pixel_pitch_mm, square_mm=square_mm, squares=squares,
            radial_distortion=(args.simulate_k1, args.simulate_k2),
        )
        image = simulated_camera(config)(radiance)
    else:
        if args.square_mm is None:
            raise BadInput("--square-mm is required with a checkerboard image")
        square_mm = args.square_mm
        image = read_image(args.image, what="checkerboard image")
    measured = lens.calibrate_lens(image, square_mm=square_mm, inner_corners=args.corners)
    folder = output_folder(args, config)
    record = CalibrationRecord(
        created_utc=utc_now(),
        image_shape=image.shape,
        pixel_pitch_mm=measured.pixel_pitch_mm,
        camera_matrix=measured.camera_matrix,
        distortion=measured.distortion,
        reprojection_rms_px=measured.reprojection_rms_px,
    )
    summary = {
        "pixel_pitch_mm": measured.pixel_pitch_mm,
        "distortion_k1_k2": measured.distortion[:2].tolist(),
        "distortion_terms": list(measured.distortion_terms),
        "reprojection_rms_px": measured.reprojection_rms_px,
    }
    return save(folder, read_record_if_present(folder), record, summary, config)


def simulated_placements(config: AppConfig, radius_mm: float) -> list[tuple[float, float, float]]:
    """Three sphere centres spread across the frame and in height, so rays cross well."""
    rows, cols = frame_shape(config)
    width, height = cols * config.rig.pixel_pitch_mm, rows * config.rig.pixel_pitch_mm
    return [
        (-0.25 * width, -0.12 * height, 0.0),
        (0.25 * width, 0.12 * height, 2.0 * radius_mm),
        (0.0, 0.0, -2.0 * radius_mm),
    ]


def run_sphere(args: argparse.Namespace, config_loader) -> int:
    config = config_loader()
    _check_inputs(args, bool(args.folders))
    folder = output_folder(args, config)
    earlier = read_record_if_present(folder)
    pitch = earlier.pixel_pitch_mm if earlier and earlier.pixel_pitch_mm else config.rig.pixel_pitch_mm
    led_numbers = list(range(1, config.rig.leds.count + 1))
    if args.simulate:
        # The world is rendered as it is (the configured pitch), measured as calibrated.
        true_pitch = config.rig.pixel_pitch_mm
        radius_mm = args.radius_mm or round(frame_shape(config)[0] * true_pitch / 5.0, 2)
        leds, take = rig_leds(config), simulated_camera(config)
        captures = []
        for centre in simulated_placements(config, radius_mm):
            surface = targets.mirror_sphere(frame_shape(config), true_pitch, centre_mm=centre, radius_mm=radius_mm)
            frames, short = targets.sphere_exposures(surface, leds, config.simulator, take)
            captures.append((f"placement at z = {centre[2]:.1f} mm", frames, None, short, centre[2]))
    else:
        if args.radius_mm is None or not args.radius_mm > 0:
            raise BadInput("--radius-mm (positive) is required with sphere image folders")
        radius_mm = args.radius_mm
        captures = []
        for path in args.folders:
            frames, ambient = read_led_folder(path, len(led_numbers), config.camera.bit_depth)
            short = None
            if (path / SHORT_EXPOSURE_FOLDER).is_dir():
                short, _ = read_led_folder(path / SHORT_EXPOSURE_FOLDER, len(led_numbers), config.camera.bit_depth,
                                           what=f"{path.name}/{SHORT_EXPOSURE_FOLDER}")
            captures.append((path.name, frames, ambient, short, read_placement_height(path)))
    placements = [
        sphere.observe_highlights(
            frames, led_numbers=led_numbers, radius_mm=radius_mm, pixel_pitch_mm=pitch,
            centre_z_mm=height, ambient=ambient, highlight_images=short, placement=name,
        )
        for name, frames, ambient, short, height in captures
    ]
    # Real LEDs are at a finite distance, whichever model the pipeline uses; only the
    # simulator's distant LEDs, infinitely far, send parallel rays that fix no point.
    infinitely_far = args.simulate and config.rig.light_model == "distant"
    triangulating = len(placements) >= 2 and not infinitely_far
    positions = triangulate.led_positions(placements) if triangulating else {}
    leds_found = {}
    for k, number in enumerate(led_numbers):
        if number in positions:
            position, rms = positions[number].position_mm, positions[number].rms_mm
            # Seen from the origin, as a distant-light model means it.
            direction = position / np.linalg.norm(position)
        else:
            position, rms = None, None
            mean = np.mean([observations[k].direction for observations in placements], axis=0)
            direction = mean / np.linalg.norm(mean)
        leds_found[number] = LedCalibration(number, direction=direction, position_mm=position, position_rms_mm=rms)
    record = CalibrationRecord(created_utc=utc_now(), image_shape=captures[0][1].shape[1:], leds=leds_found)
    summary = {
        "placements": len(placements),
        "short_exposures": sum(short is not None for _, _, _, short, _ in captures),
        "leds": {
            n: {
                "direction": np.round(led.direction, 4).tolist(),
                "position_mm": None if led.position_mm is None else np.round(led.position_mm, 3).tolist(),
                "position_rms_mm": led.position_rms_mm,
                "ray_spread_deg": positions[n].spread_deg if n in positions else None,
            }
            for n, led in leds_found.items()
        },
    }
    return save(folder, earlier, record, summary, config)


def run_white(args: argparse.Namespace, config_loader) -> int:
    config = config_loader()
    _check_inputs(args, args.folder is not None)
    folder = output_folder(args, config)
    earlier = read_record_if_present(folder)
    pitch = earlier.pixel_pitch_mm if earlier and earlier.pixel_pitch_mm else config.rig.pixel_pitch_mm
    led_numbers = list(range(1, config.rig.leds.count + 1))
    designed = rig_lights(config, led_numbers)
    lights = designed
    if earlier is not None:
        # The sphere step's geometry, but the designed intensities: this step measures them.
        calibrated = apply_calibration(designed, led_numbers, earlier)
        lights = dataclasses.replace(calibrated, intensities=designed.intensities)
    if args.simulate:
        shape = frame_shape(config)
        plane = targets.white_plane(shape, config.rig.pixel_pitch_mm, height_mm=args.height_mm)
        response = targets.sensor_gain(shape, vignetting=args.simulate_vignetting)
        radiance = np.stack([targets.target_radiance(plane, led, config.simulator, sensor_gain=response)
                             for led in rig_leds(config)])
        # The operator sets the exposure so that the brightest frame just stays unclipped.
        take = simulated_camera(config)
        frames = np.stack([take(r * (0.8 / radiance.max())) for r in radiance])
        ambient = None
    else:
        frames, ambient = read_led_folder(args.folder, len(led_numbers), config.camera.bit_depth)
    measured = flatfield.white_target_gains(
        frames, lights, plane_height_mm=args.height_mm, pixel_pitch_mm=pitch,
        bit_depth=config.camera.bit_depth, ambient=ambient, led_numbers=led_numbers,
    )
    leds_found = {
        n: LedCalibration(n, relative_intensity=float(measured.relative_intensity[k]), gain=measured.gains[k])
        for k, n in enumerate(led_numbers)
    }
    record = CalibrationRecord(created_utc=utc_now(), image_shape=frames.shape[1:], leds=leds_found)
    summary = {
        "leds": {
            n: {
                "relative_intensity": round(float(measured.relative_intensity[k]), 4),
                "gain_range": [round(float(np.percentile(measured.gains[k], p)), 4) for p in (1, 99)],
                "valid_fraction": round(float(measured.valid[k].mean()), 4),
            }
            for k, n in enumerate(led_numbers)
        }
    }
    return save(folder, earlier, record, summary, config)
