"""Argument types shared by several sub-commands."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from appliance.storage.atomic import check_can_create
from appliance.validation import PITCH_RANGE_MM, in_range

if TYPE_CHECKING:
    from appliance.storage.capture_folder import CaptureData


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


def read_capture_argument(args: argparse.Namespace, *, max_leds: int) -> CaptureData:
    """The input folder of a command that writes a new ``--out`` folder.

    Checks ``--pitch-mm`` and that ``--out`` can be created, reads the capture (or
    DiLiGenT) folder of at most ``max_leds`` LED images, and keeps only ``--leds`` when
    given.
    """
    # numpy and OpenCV load only once a command reads (not for its --help).
    from appliance.storage.capture_folder import read_input_folder

    pitch_mm = None if args.pitch_mm is None else in_range(args.pitch_mm, PITCH_RANGE_MM, what="--pitch-mm")
    check_can_create(args.out, what="--out")
    data = read_input_folder(args.folder, pixel_pitch_mm=pitch_mm, max_leds=max_leds)
    return data.select_leds(args.leds) if args.leds else data


def progress_printer(command: str) -> Callable[[str], None]:
    """Report a long command's stages on stderr (stdout keeps its JSON), each with the
    seconds since the command started, so that a person sees it is working."""
    started = time.perf_counter()

    def report(message: str) -> None:
        print(f"{command}: {message} ({time.perf_counter() - started:.1f} s)", file=sys.stderr, flush=True)

    return report
