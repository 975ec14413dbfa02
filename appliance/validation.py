"""Checks for numbers read from files we did not write (capture folders, calibration records)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from appliance.errors import BadInput


def number(value: Any, *, what: str, positive: bool = False, minimum: float | None = None) -> float:
    """``value`` as a float, or ``BadInput`` naming ``what`` and the offending value."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise BadInput(f"{what} must be a number, got {value!r}")
    if positive and value <= 0:
        raise BadInput(f"{what} must be positive, got {value!r}")
    if minimum is not None and value < minimum:
        raise BadInput(f"{what} must be at least {minimum}, got {value!r}")
    return float(value)


def versioned_document(folder: Path, name: str, *, format_name: str, version: int) -> dict[str, Any]:
    """The JSON object ``folder/name`` of the given format and version, or ``BadInput``.

    Names what is wrong: a missing file, invalid JSON, not an object, another format or an
    unsupported version.
    """
    path = Path(folder) / name
    if not path.is_file():
        raise BadInput(f"{folder} has no {name}")
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise BadInput(f"{name} is not valid JSON: {exc}") from None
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
