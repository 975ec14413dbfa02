"""The capture store: one folder per capture, written atomically, ids validated.

Layout under the state directory::

    <id>/capture/    the capture folder (capture.json, frames, truth/)
    <id>/results/    the results folder
    <id>/job.json    the job record (state, timings)

A capture appears under its id only once every file is written and synced; leftovers of
an interrupted write (``.incomplete-*``) are removed when the store opens.
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import re
import secrets
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from appliance.errors import BadInput, NotFound
from appliance.storage.atomic import TEMP_PREFIX, atomic_folder

log = logging.getLogger(__name__)

CAPTURE_ID = re.compile(r"^[0-9]{8}T[0-9]{6}Z-[0-9a-f]{8}$")


def new_capture_id(now: dt.datetime | None = None) -> str:
    """A sortable, unguessable id: UTC time then 32 random bits."""
    now = now or dt.datetime.now(dt.timezone.utc)
    return f"{now:%Y%m%dT%H%M%S}Z-{secrets.token_hex(4)}"


def check_capture_id(capture_id: str) -> str:
    if not CAPTURE_ID.match(capture_id):
        raise NotFound(f"no capture {capture_id!r}: capture ids look like 20260101T120000Z-0123abcd")
    return capture_id


class CaptureStore:
    def __init__(self, root: Path, *, keep_captures: int = 200) -> None:
        self.root = Path(root)
        self.keep_captures = keep_captures
        self.root.mkdir(parents=True, exist_ok=True)
        self.removed_leftovers = self._remove_leftovers()

    def _remove_leftovers(self) -> list[str]:
        leftovers = sorted(p.name for p in self.root.glob(f"{TEMP_PREFIX}*"))
        for name in leftovers:
            shutil.rmtree(self.root / name, ignore_errors=True)
            log.warning("removed %s, left by an interrupted write", name)
        return leftovers

    def path(self, capture_id: str) -> Path:
        folder = self.root / check_capture_id(capture_id)
        if not folder.is_dir():
            raise NotFound(f"no capture {capture_id}")
        return folder

    def save(self, capture_id: str, write: Callable[[Path], dict[str, Any]]) -> dict[str, Any]:
        """Create capture ``capture_id`` by calling ``write(folder)`` on its temporary folder.

        ``write`` returns the job record, stored as ``job.json`` and returned. Nothing is
        visible until it returns; on any error nothing is left behind.
        """
        final = self.root / check_capture_id(capture_id)
        with atomic_folder(final) as temporary:
            record = write(temporary)
            (temporary / "job.json").write_text(json.dumps(record, indent=2), encoding="utf-8")
        self.apply_retention()
        return record

    def ids(self) -> list[str]:
        """Every complete capture, newest first."""
        return sorted((p.name for p in self.root.iterdir() if CAPTURE_ID.match(p.name) and p.is_dir()), reverse=True)

    def records(self) -> Iterator[dict[str, Any]]:
        for capture_id in self.ids():
            try:
                yield self.record(capture_id)
            except (NotFound, BadInput):
                continue

    def record(self, capture_id: str) -> dict[str, Any]:
        path = self.path(capture_id) / "job.json"
        try:
            return json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            raise NotFound(f"capture {capture_id} has no readable record") from None

    def delete(self, capture_id: str) -> None:
        shutil.rmtree(self.path(capture_id))

    def apply_retention(self) -> None:
        for capture_id in self.ids()[self.keep_captures:]:
            shutil.rmtree(self.root / capture_id, ignore_errors=True)

    def usage_bytes(self) -> int:
        return sum(p.stat().st_size for p in self.root.rglob("*") if p.is_file())
