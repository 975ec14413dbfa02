"""Checks for numbers read from files we did not write (capture folders, calibration records)."""

from __future__ import annotations

import errno
import json
import math
import os
import re
import stat
from pathlib import Path
from typing import Any

from appliance.errors import BadInput

MAX_DOCUMENT_BYTES = 16 * 1024 * 1024  # a capture.json of the largest allowed ring is ~10 kB
# One pixel on the reference plane, mm: 1 um to 0.25 mm (100 ppi; the 500 ppi print of a
# coarser pitch is mostly interpolation, and at 10 mm its arrays would take 40 GB).
PITCH_RANGE_MM = (1e-3, 0.25)
# Text without C0 control characters or DEL, as a pattern (for pydantic's ``pattern=``):
# what ANSI/NIST-ITL fields can hold, their separators being 0x1C-0x1F.
NO_CONTROL_CHARACTERS = r"^[^\x00-\x1f\x7f]*$"


def read_limited(path: str | os.PathLike[str], *, limit: int) -> bytes:
    """The bytes of the regular file at ``path``, at most ``limit`` of them.

    Raises ``OSError`` (its ``strerror`` says what is wrong) for a file that cannot be
    opened, is not a regular file, or holds more than ``limit`` bytes: a path an operator
    points at ``/dev/zero`` or a FIFO would otherwise be read for ever, or block.
    """
    # Non-blocking, so that opening a FIFO without a writer returns at once (to be refused).
    descriptor = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    if not stat.S_ISREG(os.fstat(descriptor).st_mode):
        os.close(descriptor)
        raise OSError(errno.EINVAL, "not a regular file")
    with os.fdopen(descriptor, "rb") as handle:
        data = handle.read(limit + 1)
    if len(data) > limit:
        raise OSError(errno.EFBIG, f"larger than the {limit} bytes such a file may hold")
    return data


# How pydantic names a union's member in an error's location ("function-before[...,
# constrained-int]", "literal['a','b']", "str"): none is a key of ours.
_UNION_MEMBER = re.compile(r"[a-z-]+\[.*\]|int|str|float|bool|none|constrained-[a-z]+", re.DOTALL)


def error_location(location: tuple | list) -> tuple:
    """A validation error's location without the union members pydantic names in it."""
    return tuple(part for part in location if not (isinstance(part, str) and _UNION_MEMBER.fullmatch(part)))


def has_control_characters(text: str) -> bool:
    return re.fullmatch(NO_CONTROL_CHARACTERS, text) is None


def _finite(value: int | float) -> bool:
    try:
        return math.isfinite(value)
    except OverflowError:  # an integer past any float (JSON allows 10**400)
        return False


def number(
    value: Any, *, what: str, positive: bool = False, minimum: float | None = None, maximum: float | None = None
) -> float:
    """``value`` as a float, or ``BadInput`` naming ``what`` and the offending value."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not _finite(value):
        raise BadInput(f"{what} must be a number, got {value!r:.40}")
    if positive and value <= 0:
        raise BadInput(f"{what} must be positive, got {value!r}")
    if minimum is not None and value < minimum:
        raise BadInput(f"{what} must be at least {minimum}, got {value!r}")
    if maximum is not None and value > maximum:
        raise BadInput(f"{what} must be at most {maximum}, got {value!r}")
    return float(value)


def in_range(value: Any, bounds: tuple[float, float], *, what: str) -> float:
    """``value`` as a float within ``bounds`` (inclusive), or ``BadInput``."""
    return number(value, what=what, minimum=bounds[0], maximum=bounds[1])


def versioned_document(folder: Path, name: str, *, format_name: str, version: int) -> dict[str, Any]:
    """The JSON object ``folder/name`` of the given format and version, or ``BadInput``.

    Names what is wrong: a missing file, invalid JSON, not an object, another format or an
    unsupported version.
    """
    path = Path(folder) / name
    if not path.is_file():
        raise BadInput(f"{folder} has no {name}")
    try:
        document = json.loads(read_limited(path, limit=MAX_DOCUMENT_BYTES).decode("utf-8"))
    except OSError as exc:
        raise BadInput(f"cannot read {name} as a {format_name} document: {exc.strerror}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise BadInput(f"{name} is not valid JSON: {exc}") from None
    except RecursionError:
        raise BadInput(f"{name} is nested too deeply to be a {format_name} document") from None
    if not isinstance(document, dict):
        raise BadInput(f"{name} must hold a JSON object")
    for key in ("format", "version"):
        if key not in document:
            raise BadInput(f"{name} lacks the required key {key!r}")
    if document["format"] != format_name:
        raise BadInput(f"{name} format is {document['format']!r}, expected {format_name!r}")
    if document["version"] != version:
        raise BadInput(f"{name} version {document['version']!r} is not supported (only {version})")
    return document
