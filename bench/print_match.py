"""Do the prints match? Simulated fingers through the whole pipeline, scored by NIST's tools.

Run from the repository root::

    python -m bench.print_match                         # 20 fingers at 0.3 and 1.3 MP
    python -m bench.print_match --fingers 5 --sizes 0.3 # quicker
    python -m bench.print_match --surface truth         # unroll the true surface: geometry alone
    python -m bench.print_match --fingers 20 --truths-only  # the truth prints against each other
    python -m bench.print_match --ids 6,17 --sizes 1.3  # chosen fingers (impostors among them only)
    python -m bench.print_match --ids 2,6 --nfiq2-detail  # why NFIQ 2 of print and truth differ
    python -m bench.print_match --ids 11 --scene subsurface_blur_mm=0  # the same fingers in another scene

Every finger has its own identity (ridge pattern), size, skin (albedo 0.30-0.65 and its
mottling, an oil film 0.15-0.6 of the diffuse, ridges 30-60 µm peak to valley) and pose
(roll, pitch, position and height), all drawn from its id. Each is rendered at each size on the default rig (near LEDs,
speculars, shadows, noise), built with errors and calibrated as a real one
(``bench/calibrated_rig.py``), reconstructed, and its 500 ppi print compared with the
finger's rolled truth print: MINDTCT minutiae, the Bozorth3 genuine score against the
truth and the truth's score against itself, impostor scores against every other finger's
truth print, NFIQ 2 of print and truth, usable area (half-overlapping 64 px blocks with
coherent ridges) against the truth's ("area/truth"; above 1 where the camera sees more of
the finger than the truth print holds), the share of the truth's usable area that the
print's usable blocks cover once registered ("covers", the issue's area figure), and the
ridge-spacing error of every usable block against the same block of the truth (with
``--per-finger``, also where its worst block lies: mm below the print's top edge, the
tip, and across the print from -1, its left edge, to +1). Needs ``nbis-py`` (x86-64).

``--nfiq2-detail`` adds what lies behind NFIQ 2's drops: every print and truth print scored
again after changes no eye would see (moved by half a pixel, turned by 1° either way),
the noise floor of any one score; the same for print and truth cut to one outline (the
skin both show), which leaves the ridges' part of a drop and of the minutiae count; and
NFIQ 2's native quality measures (the random forest's inputs) that differ most between
print and truth, per finger past the target and on average over all prints.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import cv2
import numpy as np

from appliance.config import AppConfig
from appliance.hardware.simulated import SimulatedWorld
from appliance.interchange import nbis_engine
from appliance.pipeline.evaluate import block_spacing_errors, on_truth_grid, register_print, truth_coverage
from appliance.pipeline.quality import print_quality
from appliance.pipeline.reconstruct import ReconstructionSettings, reconstruct
from appliance.pipeline.ridges import PPI_500_MM, edge_fade
from appliance.pipeline.unroll import rolled_print
from bench.calibrated_rig import add_argument as add_rig_argument
from bench.calibrated_rig import pipeline_inputs, simulator_settings
from bench.reconstruct import SIZES
from bench.settings import add_arguments as add_setting_arguments
from bench.settings import overrides, pipeline_settings


def finger_of(finger_id: int) -> dict[str, float]:
    """The finger itself, different for every id: its pattern, size and skin (pale to dark,
    dry to oily, sharp to worn ridges); its truth print is of this finger."""
    rng = np.random.default_rng([finger_id, 98])
    return {
        "finger_id": finger_id,
        "finger_width_mm": float(rng.uniform(13.5, 17.5)),
        "finger_height_mm": float(rng.uniform(5.0, 7.0)),
        "albedo": float(rng.uniform(0.3, 0.65)),
        "albedo_variation": float(rng.uniform(0.1, 0.3)),
        "specular_strength": float(rng.uniform(0.15, 0.6)),
        "ridge_amplitude_mm": float(rng.uniform(0.015, 0.03)),
    }


def pose_of(finger_id: int) -> dict[str, float]:
    """A plausible placement, different for every finger: within what a kiosk's guidance allows."""
    rng = np.random.default_rng([finger_id, 99])
    return {
        "roll_deg": float(rng.uniform(-10, 10)),
        "pitch_deg": float(rng.uniform(-5, 5)),
        "centre_x_mm": float(rng.uniform(-1, 1)),
        "tip_offset_mm": float(rng.uniform(3.0, 4.5)),
        "apex_height_mm": float(rng.uniform(1.5, 2.5)),
    }


def capture_print(finger_id: int, size: str, surface: str = "reconstructed", rig: str = "as-built",
                  scene: dict | None = None,
                  settings: ReconstructionSettings = ReconstructionSettings()) -> tuple[np.ndarray | None, dict, SimulatedWorld]:
    """The finger's print from a rendered and reconstructed capture on ``rig``
    (``calibrated_rig.RIGS``), or (``surface="truth"``) from the simulator's own normals
    and depth, which leaves the unrolling's error alone; ``scene`` overrides simulator
    settings (``SceneConfig``) of every finger, ``settings`` are the pipeline's."""
    width, height, pitch = SIZES[size]
    config = AppConfig(
        camera={"backend": "simulated", "width": width, "height": height, "bit_depth": 10},
        rig={"pixel_pitch_mm": pitch},
        simulator={**finger_of(finger_id), "seed": finger_id, **pose_of(finger_id), **simulator_settings(rig),
                   **(scene or {})},
    )
    world = SimulatedWorld.from_config(config)
    if surface == "truth":
        truth = world.ground_truth()
        rolled = rolled_print(truth["normals"], truth["depth"], truth["mask"], pixel_pitch_mm=pitch)
        return rolled.image, rolled.figures, world
    ambient, frames = world.render_sequence()
    inputs = pipeline_inputs(config, rig, frames, ambient)
    result = reconstruct(inputs.frames, inputs.lights, bit_depth=10, ambient=inputs.ambient, gains=inputs.gains,
                         pixel_pitch_mm=inputs.pixel_pitch_mm, settings=settings)
    return result.fingerprint, result.figures["print"], world


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--fingers", type=int, default=20, help="how many simulated fingers (ids 1..N)")
    parser.add_argument("--sizes", default="0.3,1.3", help="comma-separated megapixel sizes: 0.3, 1.3, 5")
    parser.add_argument("--surface", choices=("reconstructed", "truth"), default="reconstructed",
                        help="print the reconstruction (default) or the simulator's true surface")
    parser.add_argument("--ids", help="comma-separated finger ids to run instead of 1..--fingers (e.g. 6,17,8,19)")
    parser.add_argument("--truths-only", action="store_true",
                        help="only the truth prints against each other (no rendering): the simulator's own impostors")
    parser.add_argument("--per-finger", action="store_true", help="also print one row per finger and size")
    parser.add_argument("--nfiq2-detail", action="store_true",
                        help="NFIQ 2 under imperceptible changes and its native measures, print against truth")
    parser.add_argument("--figure", metavar="PNG", help="write finger 1's print (largest size) beside its truth print")
    add_setting_arguments(parser)
    add_rig_argument(parser)
    args = parser.parse_args(argv)
    try:
        scene = scene_overrides(args.scene)
        settings = pipeline_settings(args.pipeline)
    except ValueError as error:
        print(error, file=sys.stderr)
        return 2
    if not nbis_engine.AVAILABLE:
        print(nbis_engine.UNAVAILABLE_REASON, file=sys.stderr)
        return 2
    sizes = [s.strip() for s in args.sizes.split(",") if s.strip()]
    unknown = [s for s in sizes if s not in SIZES]
    if unknown or args.fingers < 2:
        print(f"sizes must be among {', '.join(SIZES)} and --fingers at least 2", file=sys.stderr)
        return 2
    started = time.perf_counter()
    ids = [int(part) for part in args.ids.split(",")] if args.ids else list(range(1, args.fingers + 1))
    truths, truth_minutiae = truth_prints(ids, scene)
    if args.truths_only:
        print_truth_impostors(truth_minutiae, per_pair=args.per_finger)
        return 0
    rows = score_prints(ids, sizes, truths, truth_minutiae, surface=args.surface, detail=args.nfiq2_detail,
                        figure=args.figure, rig=args.rig, scene=scene, settings=settings)
    print_tables(rows, sizes, per_finger=args.per_finger, fingers=len(ids))
    if args.nfiq2_detail:
        print_nfiq2_detail(rows, sizes)
    print_truth_impostors(truth_minutiae, per_pair=False)
    print(f"\n{len(rows)} prints in {time.perf_counter() - started:.0f} s")
    return 0


# Each finger's own: its id names it (and its truth print), and seeds its sensor noise.
FINGER_KEYS = ("finger_id", "seed")


def scene_overrides(settings: list[str]) -> dict:
    """``KEY=VALUE`` simulator settings (``overrides``); a finger's identity and seed
    (``FINGER_KEYS``) are its own, not the scene's."""
    for key in (setting.partition("=")[0].strip() for setting in settings):
        if key in FINGER_KEYS:
            raise ValueError(f"--scene {key}: every finger has its own (choose fingers with --ids)")
    return overrides("--scene", settings, "simulator")


def truth_prints(ids: list[int], scene: dict | None = None) -> tuple[dict, dict]:
    """Each finger's rolled truth print (it depends on the finger, not on its pose) and its
    MINDTCT minutiae, by finger id, in the scene of its captures (``scene``, which may
    change the finger: its size, its ridges): all made before any print is scored, so that
    every print meets every other finger's truth print whatever the order of the fingers."""
    truths = {finger_id: SimulatedWorld.from_config(
                  AppConfig(simulator={**finger_of(finger_id), **(scene or {})})).truth_print()
              for finger_id in ids}
    return truths, {finger_id: nbis_engine.minutiae(truth.image) for finger_id, truth in truths.items()}


def score_prints(ids: list[int], sizes: list[str], truths: dict, truth_minutiae: dict, *, surface: str,
                 detail: bool, figure: str | None = None, rig: str = "as-built", scene: dict | None = None,
                 settings: ReconstructionSettings = ReconstructionSettings()) -> list[dict]:
    """Every finger's print at every size, captured and scored (``score``): one row each.
    With ``figure``, the first finger's print at the last size is written there beside its
    truth print."""
    rows = []
    for size in sizes:
        for finger_id in ids:
            image, figures, world = capture_print(finger_id, size, surface, rig, scene, settings)
            rows.append(score(finger_id, size, image, figures, truths, truth_minutiae, detail=detail))
            if figure and finger_id == ids[0] and size == sizes[-1] and image is not None:
                cv2.imwrite(figure, side_by_side(image, truths[finger_id]), [cv2.IMWRITE_PNG_COMPRESSION, 9])
            print(f"done: finger {finger_id} ({world.surface.pattern.pattern_class}) at {size} MP", file=sys.stderr)
    return rows


def print_truth_impostors(truth_minutiae: dict, *, per_pair: bool) -> None:
    """Bozorth3 between the truth prints of different fingers: what the simulator's own
    identities score as impostors, before any capture (real fingers rarely reach 40)."""
    pairs = {(a, b): nbis_engine.bozorth3(truth_minutiae[a], truth_minutiae[b])
             for a in truth_minutiae for b in truth_minutiae if a < b}
    if per_pair:
        for (a, b), value in sorted(pairs.items(), key=lambda item: -item[1]):
            print(f"truth {a:>3} against truth {b:>3}: {value}")
    scores = list(pairs.values())
    if scores:
        print(f"\nTruth prints against each other ({len(scores)} pairs): max {max(scores)}, "
              f"median {statistics.median(scores):.0f}, above 40: {sum(v > 40 for v in scores)}")


def side_by_side(image: np.ndarray, truth) -> np.ndarray:
    """The print registered onto its truth print's grid, left, and the truth print, right."""
    offset = register_print(image, image < 255, truth.image, truth.mask)
    placed = on_truth_grid(image, image < 255, truth.image.shape, offset)
    gap = np.full((truth.image.shape[0], 16), 255, np.uint8)
    return np.hstack([np.nan_to_num(placed, nan=255).astype(np.uint8), gap, truth.image])


def imperceptible_changes(image: np.ndarray) -> list[np.ndarray]:
    """``image`` moved by half a pixel down and right, and turned by 1° either way about its
    centre (bilinear, white beyond): what no examiner would notice and no matcher should mind."""
    rows, cols = image.shape
    moves = [np.float32([[1, 0, 0.5], [0, 1, 0.5]])]
    moves += [cv2.getRotationMatrix2D((cols / 2, rows / 2), angle, 1.0) for angle in (1.0, -1.0)]
    return [cv2.warpAffine(image, move, (cols, rows), flags=cv2.INTER_LINEAR, borderValue=255) for move in moves]


def nfiq2_under_changes(image: np.ndarray) -> list[int]:
    """NFIQ 2 of ``image`` as it is and after each of ``imperceptible_changes``; a version
    NFIQ 2 cannot score is left out and said on stderr (the medians are then of fewer)."""
    scores = [nbis_engine.nfiq2(version).score for version in [image, *imperceptible_changes(image)]]
    if None in scores:
        print(f"NFIQ 2 scored {len(scores) - scores.count(None)} of {len(scores)} versions of a print", file=sys.stderr)
    return [value for value in scores if value is not None]


def on_common_outline(image: np.ndarray, truth) -> tuple[np.ndarray, np.ndarray]:
    """The print (laid on its truth print's grid) and the truth print, both cut to the skin
    that each shows unfaded (at least ``EDGE_FADE_MM`` inside its own edge) and faded alike
    over their common outline's last millimetre: one outline, each one's own ridges."""
    offset = register_print(image, image < 255, truth.image, truth.mask)
    placed = on_truth_grid(image, image < 255, truth.image.shape, offset)
    core = (edge_fade(truth.mask, pitch_mm=PPI_500_MM) >= 1.0) & (edge_fade(np.isfinite(placed), pitch_mm=PPI_500_MM) >= 1.0)
    fade = edge_fade(core, pitch_mm=PPI_500_MM)

    def refaded(grey: np.ndarray) -> np.ndarray:
        return np.where(core, np.clip(255.0 - fade * (255.0 - grey), 0, 255), 255).astype(np.uint8)

    return refaded(np.nan_to_num(placed, nan=255.0)), refaded(truth.image.astype(np.float64))


def score(finger_id: int, size: str, image: np.ndarray | None, figures: dict, truths: dict, truth_minutiae: dict,
          *, detail: bool = False) -> dict:
    truth = truths[finger_id]
    reference = truth_minutiae[finger_id]
    truth_quality = print_quality(truth.image, truth.mask, pitch_mm=PPI_500_MM)
    truth_nfiq2 = nbis_engine.nfiq2(truth.image)
    row = {
        "finger": finger_id,
        "size": size,
        "made": image is not None,
        "reason": figures.get("reason"),
        "self": nbis_engine.bozorth3(reference, reference),
        "truth_minutiae": nbis_engine.minutiae_count(reference),
        "truth_nfiq2": truth_nfiq2.score,
        "truth_nfiq2_features": truth_nfiq2.features,
    }
    if detail:
        row["truth_nfiq2_changed"] = nfiq2_under_changes(truth.image)
    if image is None:
        # A failure to acquire counts in every median and worst figure as the worst print
        # there is (as ISO/IEC 19795-1 counts it against a system's rates), not left out.
        row.update(minutiae=0, genuine=0, genuine_share=0.0, impostors=[], nfiq2=0, area_ratio=0.0, coverage=0.0,
                   spacing_max_pct=float("nan"), spacing_median_pct=float("nan"), worst_block=None)
        return row
    probe = nbis_engine.minutiae(image)
    usable = image < 255
    errors, centres = block_spacing_errors(image, usable, truth.image, truth.mask, pitch_mm=PPI_500_MM)
    errors = np.abs(errors) * 100
    quality = print_quality(image, usable, pitch_mm=PPI_500_MM)
    print_nfiq2 = nbis_engine.nfiq2(image)
    if detail:
        row["nfiq2_changed"] = nfiq2_under_changes(image)
        outlined = on_common_outline(image, truth)
        row["outline_nfiq2_changed"], row["outline_truth_nfiq2_changed"] = map(nfiq2_under_changes, outlined)
        row["outline_minutiae"], row["outline_truth_minutiae"] = (nbis_engine.minutiae_count(nbis_engine.minutiae(version))
                                                                  for version in outlined)
    row.update(
        minutiae=nbis_engine.minutiae_count(probe),
        genuine=nbis_engine.bozorth3(probe, reference),
        impostors=[nbis_engine.bozorth3(probe, truth_minutiae[other]) for other in truth_minutiae if other != finger_id],
        nfiq2=print_nfiq2.score,
        nfiq2_features=print_nfiq2.features,
        area_ratio=quality.get("usable_area_mm2", 0.0) / max(truth_quality.get("usable_area_mm2", 0.0), 1e-9),
        coverage=truth_coverage(image, usable, truth.image, truth.mask, pitch_mm=PPI_500_MM),
        spacing_max_pct=float(errors.max()) if errors.size else float("nan"),
        spacing_median_pct=float(np.median(errors)) if errors.size else float("nan"),
        worst_block=place_on_print(centres[int(np.argmax(errors))], usable) if errors.size else None,
    )
    row["genuine_share"] = row["genuine"] / max(row["self"], 1)
    return row


def place_on_print(centre_px: np.ndarray, usable: np.ndarray) -> tuple[float, float]:
    """Where a block centred at ``centre_px`` (row, column) lies on a print with skin at
    ``usable``: mm below the print's top edge (the tip), and across it from -1 (its left
    edge) to +1."""
    rows, cols = np.flatnonzero(usable.any(axis=1)), np.flatnonzero(usable.any(axis=0))
    half_width = max((cols[-1] - cols[0]) / 2.0, 1.0)
    return (float((centre_px[0] - rows[0]) * PPI_500_MM),
            float((centre_px[1] - (cols[0] + cols[-1]) / 2.0) / half_width))


def print_tables(rows: list[dict], sizes: list[str], *, per_finger: bool, fingers: int) -> None:
    if per_finger:
        header = (f"{'finger':>6}{'MP':>5}{'minutiae':>10}{'truth':>7}{'genuine':>9}{'self':>6}{'share':>7}"
                  f"{'max imp':>9}{'NFIQ2':>7}{'truth':>7}{'area':>7}{'covers':>8}{'spacing max %':>15}"
                  f"{'at mm, across':>15}")
        print(header)
        print("-" * len(header))
        for r in rows:
            if not r["made"]:
                print(f"{r['finger']:>6}{r['size']:>5}  no print: {r['reason']}")
                continue
            print(f"{r['finger']:>6}{r['size']:>5}{r['minutiae']:>10}{r['truth_minutiae']:>7}{r['genuine']:>9}"
                  f"{r['self']:>6}{r['genuine_share']:>7.2f}{max(r['impostors'], default=0):>9}{_int(r['nfiq2']):>7}"
                  f"{_int(r['truth_nfiq2']):>7}{r['area_ratio']:>7.2f}{r['coverage']:>8.2f}{r['spacing_max_pct']:>15.2f}"
                  f"{_place(r['worst_block']):>15}")
        print()
    print(f"Prints of {fingers} simulated fingers against their rolled truth prints (medians over fingers; "
          "worst where it says so)")
    header = (f"{'MP':>5}{'prints':>8}{'minutiae':>10}{'truth':>7}{'genuine/self':>14}{'worst':>7}"
              f"{'max impostor':>14}{'NFIQ2':>7}{'truth':>7}{'worst drop':>12}{'area/truth':>12}{'covers':>8}{'worst':>7}"
              f"{'spacing med %':>15}{'worst %':>9}")
    print(header)
    print("-" * len(header))
    for size in sizes:
        of_size = [r for r in rows if r["size"] == size]  # a finger without a print counts as its worst
        spaced = [r for r in of_size if r["made"]] or [{"spacing_median_pct": float("nan"), "spacing_max_pct": float("nan")}]
        drops = [r["truth_nfiq2"] - r["nfiq2"] for r in of_size if r["nfiq2"] is not None and r["truth_nfiq2"] is not None]
        print(f"{size:>5}{sum(r['made'] for r in of_size):>8}{_median(of_size, 'minutiae'):>10.0f}"
              f"{_median(of_size, 'truth_minutiae'):>7.0f}"
              f"{_median(of_size, 'genuine_share'):>14.2f}{min(r['genuine_share'] for r in of_size):>7.2f}"
              f"{max(max(r['impostors'], default=0) for r in of_size):>14}"
              f"{_median(of_size, 'nfiq2'):>7.0f}{_median(of_size, 'truth_nfiq2'):>7.0f}"
              f"{(max(drops) if drops else float('nan')):>12.0f}"
              f"{_median(of_size, 'area_ratio'):>12.2f}{_median(of_size, 'coverage'):>8.2f}"
              f"{min(r['coverage'] for r in of_size):>7.2f}"
              f"{_median(spaced, 'spacing_median_pct'):>15.2f}{max(r['spacing_max_pct'] for r in spaced):>9.2f}")


def print_nfiq2_detail(rows: list[dict], sizes: list[str], *, top: int = 5) -> None:
    """NFIQ 2's noise floor (its spread under ``imperceptible_changes``) and the native
    measures that set print and truth apart, each difference in units of that measure's
    spread over all prints and truth prints (so counts, ratios and grey levels compare)."""
    made = [r for r in rows if r["made"] and r["nfiq2"] is not None and r["truth_nfiq2"] is not None]
    if not made:
        return
    print("\nNFIQ 2 under imperceptible changes (half a pixel moved, 1° turned either way)")
    print("(medians over the four versions; 'one outline': print and truth cut to the skin both show, faded alike)")
    print(f"{'finger':>6}{'MP':>5}{'print':>7}{'range':>9}{'truth':>7}{'range':>9}{'drop':>6}{'drop of medians':>17}"
          f"{'one outline: print':>20}{'truth':>7}{'drop':>6}{'minutiae':>10}{'truth':>7}")
    for r in made:
        own, truth = r["nfiq2_changed"], r["truth_nfiq2_changed"]
        print(f"{r['finger']:>6}{r['size']:>5}{r['nfiq2']:>7}{min(own):>5}-{max(own):<3}{r['truth_nfiq2']:>7}"
              f"{min(truth):>5}-{max(truth):<3}{r['truth_nfiq2'] - r['nfiq2']:>6}"
              f"{_median_drop(r, ''):>17.1f}{statistics.median(r['outline_nfiq2_changed']):>20.1f}"
              f"{statistics.median(r['outline_truth_nfiq2_changed']):>7.1f}{_median_drop(r, 'outline_'):>6.1f}"
              f"{r['outline_minutiae']:>10}{r['outline_truth_minutiae']:>7}")
    truth_ranges = {r["finger"]: max(r["truth_nfiq2_changed"]) - min(r["truth_nfiq2_changed"]) for r in made}
    print(f"truth prints' own range: median {statistics.median(truth_ranges.values()):.0f}, "
          f"widest {max(truth_ranges.values())}")
    for size in sizes:
        of_size = [r for r in made if r["size"] == size]
        if of_size:
            drops = [_median_drop(r, "") for r in of_size]
            outline = [_median_drop(r, "outline_") for r in of_size]
            print(f"{size} MP: worst drop {max(r['truth_nfiq2'] - r['nfiq2'] for r in of_size)}; of medians: worst "
                  f"{max(drops):.1f}, median {statistics.median(drops):.1f}; on one outline: worst {max(outline):.1f}, "
                  f"median {statistics.median(outline):.1f}; minutiae on one outline: print "
                  f"{_median(of_size, 'outline_minutiae'):.0f}, truth {_median(of_size, 'outline_truth_minutiae'):.0f}")
    names = list(made[0]["truth_nfiq2_features"])
    measured = list({r["finger"]: r["truth_nfiq2_features"] for r in made}.values()) + [r["nfiq2_features"] for r in made]
    spread = {n: float(np.std([m[n] for m in measured])) for n in names}
    names = [n for n in names if spread[n] > 0]

    def apart(r: dict, name: str) -> float:
        return (r["nfiq2_features"][name] - r["truth_nfiq2_features"][name]) / spread[name]

    def listed(r: dict, chosen: list[str]) -> str:
        return ", ".join(f"{n} {r['nfiq2_features'][n]:.3g} ({r['truth_nfiq2_features'][n]:.3g})" for n in chosen)

    print("\nNative measures furthest apart, print (truth), in units of their spread over all prints:")
    for r in made:
        if r["truth_nfiq2"] - r["nfiq2"] > 5:
            chosen = sorted(names, key=lambda n: -abs(apart(r, n)))[:top]
            print(f"finger {r['finger']} at {r['size']} MP, drop {r['truth_nfiq2'] - r['nfiq2']}: {listed(r, chosen)}")
    mean_apart = {n: statistics.mean(apart(r, n) for r in made) for n in names}
    chosen = sorted(names, key=lambda n: -abs(mean_apart[n]))[:top]
    print("every print, on average: " + ", ".join(f"{n} {mean_apart[n]:+.1f}" for n in chosen))


def _median_drop(row: dict, prefix: str) -> float:
    """Median NFIQ 2 of the truth print less the print's, over ``imperceptible_changes``."""
    return statistics.median(row[f"{prefix}truth_nfiq2_changed"]) - statistics.median(row[f"{prefix}nfiq2_changed"])


def _median(rows: list[dict], key: str) -> float:
    values = [r[key] for r in rows if r.get(key) is not None]
    return statistics.median(values) if values else float("nan")


def _place(place: tuple[float, float] | None) -> str:
    return "-" if place is None else f"{place[0]:.1f}, {place[1]:+.2f}"


def _int(value) -> str:
    return "-" if value is None else str(value)


if __name__ == "__main__":
    sys.exit(main())
