"""Argument types shared by several sub-commands."""

from __future__ import annotations

import argparse

from appliance.errors import BadInput
from appliance.storage.capture_folder import CaptureData, read_input_folder


def parse_led_list(text: str) -> list[int]:
    """``"1,3,5"`` -> ``[1, 3, 5]``; LEDs are numbered from 1."""
    try:
        numbers = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"LED list must be numbers separated by commas, got {text!r}") from None
    if any(n < 1 for n in numbers):
        raise argparse.ArgumentTypeError(f"LEDs are numbered from 1, got {text!r}")
    if len(set(numbers)) < 3:
        raise argparse.ArgumentTypeError(f"at least 3 distinct LEDs are needed, got {text!r}")
    return numbers


def read_capture_argument(args: argparse.Namespace) -> CaptureData:
    """The input folder of a command that writes a new ``--out`` folder.

    Checks ``--pitch-mm`` and that ``--out`` is new, reads the capture (or DiLiGenT)
    folder, and keeps only ``--leds`` when given.
    """
    if args.pitch_mm is not None and not args.pitch_mm > 0:
        raise BadInput(f"--pitch-mm must be positive, got {args.pitch_mm}")
    if args.out.exists():
        raise BadInput(f"{args.out} exists already; choose a new folder")
    data = read_input_folder(args.folder, pixel_pitch_mm=args.pitch_mm)
    return data.select_leds(args.leds) if args.leds else data
