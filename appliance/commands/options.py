"""Argument types shared by several sub-commands."""

from __future__ import annotations

import argparse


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
