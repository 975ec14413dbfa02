"""The capture store: one folder per capture, written atomically, ids validated.

Layout under the state directory::

    <id>/capture/    the capture folder (capture.json, frames, truth/)
    <id>/results/    the results folder
    <id>/job.json    the job record (state, timings)
    pending-jobs/<id>.json   the record of a job not finished yet (queued or running)

A capture appears under its id only once every file is written and synced; leftovers of
an interrupted write (``.incomplete-*``) or deletion (``.deleting-*``) are removed, and
reported, when the store opens. A job's record is pending from the moment it is queued
until its outcome is stored, so a daemon that dies leaves a record of every job it had
promised. A deletion renames the folder away first, so a crash in
the middle of one never leaves a half capture listed.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import json
import logging
import os
import re
import secrets
import shutil
import threading
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

from appliance.errors import NotFound, StorageFull, StorageUnavailable
from appliance.storage.atomic import TEMP_PREFIX, atomic_folder, write_file_atomically
from appliance.storage.encryption import FileCipher

log = logging.getLogger(__name__)

CAPTURE_ID = re.compile(r"[0-9]{8}T[0-9]{6}Z-[0-9a-f]{8}")  # fullmatch only: "$" would admit a trailing newline
DELETING_PREFIX = ".deleting-"
RECORD_FILE = "job.json"
PENDING_FOLDER = "pending-jobs"


# The id's 32 bits after the second: its millisecond, then random bits.
MILLISECOND_BITS = 10
RANDOM_BITS = 32 - MILLISECOND_BITS


def new_capture_id(now: dt.datetime | None = None) -> str:
    """A sortable, unguessable id: the UTC second, then 32 bits that start with the
    millisecond (captures listed newest first stay in order within a second: with 32
    random bits, two captures of one second were listed in either order) and end with
    22 random bits."""
    now = now or dt.datetime.now(dt.timezone.utc)
    tail = (now.microsecond // 1000) << RANDOM_BITS | secrets.randbits(RANDOM_BITS)
    return f"{now:%Y%m%dT%H%M%S}Z-{tail:08x}"


def check_capture_id(capture_id: str) -> str:
    """``capture_id`` if it is well formed; anything else (``..``, slashes) is NotFound."""
    if not isinstance(capture_id, str) or not CAPTURE_ID.fullmatch(capture_id):
        raise NotFound(f"no capture {capture_id!r}: capture ids look like 20260101T120000Z-0123abcd")
    return capture_id


def capture_time(capture_id: str) -> dt.datetime:
    return dt.datetime.strptime(capture_id[:16], "%Y%m%dT%H%M%SZ").replace(tzinfo=dt.timezone.utc)


@dataclasses.dataclass
class Retention:
    """What the store keeps: at most ``keep_captures``, ``max_bytes`` and ``max_age_hours``."""

    keep_captures: int = 200
    max_bytes: int = 2 * 1024**3
    max_age_hours: float = 24.0
    min_free_bytes: int = 0


def _folder_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


class CaptureStore:
    def __init__(self, root: Path, *, retention: Retention | None = None, cipher: FileCipher | None = None) -> None:
        self.root = Path(root)
        self.retention = retention or Retention()
        self.cipher = cipher
        self.root.mkdir(parents=True, exist_ok=True)
        self.pending = self.root / PENDING_FOLDER  # made by the first job
        self._lock = threading.Lock()
        self.removed_leftovers = self._remove_leftovers()
        self._sizes: dict[str, int] = {capture_id: _folder_bytes(self.root / capture_id) for capture_id in self.ids()}
        self.apply_retention()

    def _remove_leftovers(self) -> list[str]:
        leftovers = sorted(
            p.relative_to(self.root).as_posix() for folder in (self.root, self.pending) if folder.is_dir()
            for p in folder.iterdir() if p.name.startswith((TEMP_PREFIX, DELETING_PREFIX))
        )
        for name in leftovers:
            path = self.root / name
            if path.is_dir():
                shutil.rmtree(path, ignore_errors=True)
            else:
                path.unlink(missing_ok=True)
            log.warning("removed %s, left by an interrupted write or deletion", name)
        return leftovers

    # -- reading ----------------------------------------------------------------
    def path(self, capture_id: str) -> Path:
        folder = self.root / check_capture_id(capture_id)
        if not folder.is_dir():
            raise NotFound(f"no capture {capture_id}")
        return folder

    def read_bytes(self, capture_id: str, name: str) -> bytes:
        """The content of file ``name`` (e.g. ``results/depth.npy``) of a capture, decrypted."""
        path = self.path(capture_id) / name
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            raise NotFound(f"capture {capture_id} has no {name}") from None
        return self.cipher.decrypt(data, name) if self.cipher else data

    def files(self, capture_id: str) -> list[str]:
        """Every file of a capture, as paths relative to its folder."""
        folder = self.path(capture_id)
        return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file())

    def ids(self) -> list[str]:
        """Every complete capture, newest first."""
        try:
            names = [p.name for p in self.root.iterdir() if CAPTURE_ID.fullmatch(p.name) and p.is_dir()]
        except OSError as exc:  # the store's folder gone or unreadable
            raise StorageUnavailable(f"the store {self.root} cannot be listed: {exc.strerror or exc}") from None
        return sorted(names, reverse=True)

    def record(self, capture_id: str) -> dict[str, Any]:
        try:
            return json.loads(self.read_bytes(capture_id, RECORD_FILE))
        except (ValueError, OSError):
            raise NotFound(f"capture {capture_id} has no readable record") from None

    def pending_records(self) -> list[dict[str, Any]]:
        """The records of jobs whose outcome is not stored (left by a daemon that died), oldest first.

        An unreadable one is logged and removed: it can say nothing about its job.
        """
        records = []
        for path in sorted(self.pending.glob("*.json")):
            name = path.relative_to(self.root).as_posix()
            try:
                data = path.read_bytes()
                record = json.loads(self.cipher.decrypt(data, name) if self.cipher else data)
                check_capture_id(record["id"])
            except (OSError, ValueError, TypeError, KeyError, NotFound) as exc:
                log.warning("removed unreadable job record %s: %s", name, exc)
                path.unlink(missing_ok=True)
                continue
            records.append(record)
        return records

    def usage(self) -> dict[str, int]:
        with self._lock:
            return {"captures": len(self._sizes), "bytes": sum(self._sizes.values())}

    # -- writing ----------------------------------------------------------------
    def _check_free_space(self, capture_id: str) -> None:
        try:
            free = shutil.disk_usage(self.root).free
        except OSError as exc:
            raise StorageUnavailable(f"the store {self.root} is not there: {exc.strerror or exc}") from None
        if free < self.retention.min_free_bytes:
            raise StorageFull(
                f"only {free // 1024**2} MiB free under the store, under the "
                f"{self.retention.min_free_bytes // 1024**2} MiB kept free (store.min_free_bytes); "
                f"{capture_id} was not stored"
            )

    def save(self, capture_id: str, write: Callable[[Path], dict[str, Any]]) -> dict[str, Any]:
        """Create capture ``capture_id`` by calling ``write(folder)`` on its temporary folder.

        ``write`` returns the job record, stored as ``job.json`` and returned. Nothing is
        visible until it returns; on any error (a full disk raises ``StorageFull``)
        nothing is left behind and every earlier capture is untouched.
        """
        final = self.root / check_capture_id(capture_id)
        self._check_free_space(capture_id)
        with atomic_folder(final) as temporary:
            record = write(temporary)
            (temporary / RECORD_FILE).write_text(json.dumps(record, indent=2), encoding="utf-8")
            if self.cipher:
                self.cipher.encrypt_tree(temporary)
        with self._lock:
            self._sizes[capture_id] = _folder_bytes(final)
        try:
            self.apply_retention()
        except StorageUnavailable as exc:  # the capture is stored; retention runs again later
            log.warning("retention after storing %s failed: %s", capture_id, exc.detail)
        return record

    def _pending_path(self, capture_id: str) -> Path:
        return self.pending / f"{check_capture_id(capture_id)}.json"

    def write_pending(self, record: dict[str, Any]) -> None:
        """Keep the record of a job not finished yet, replacing its previous one atomically.

        A full disk raises ``StorageFull``.
        """
        path = self._pending_path(record["id"])
        try:
            self.pending.mkdir(exist_ok=True)
        except OSError as exc:
            raise StorageUnavailable(f"cannot keep job records in {self.pending}: {exc.strerror or exc}") from None
        data = json.dumps(record).encode("utf-8")
        if self.cipher:
            data = self.cipher.encrypt(data, path.relative_to(self.root).as_posix())
        write_file_atomically(path, data)

    def drop_pending(self, capture_id: str) -> None:
        """Forget the pending record of a job whose outcome is stored."""
        try:
            self._pending_path(capture_id).unlink(missing_ok=True)
        except OSError as exc:
            raise StorageUnavailable(f"cannot remove the job record of {capture_id}: {exc.strerror or exc}") from None

    def delete(self, capture_id: str) -> None:
        """Remove every file of a capture; it stops being listed at once."""
        folder = self.path(capture_id)
        doomed = self.root / f"{DELETING_PREFIX}{capture_id}-{uuid.uuid4().hex[:8]}"
        try:
            os.rename(folder, doomed)
        except FileNotFoundError:
            raise NotFound(f"capture {capture_id} not found") from None
        except OSError as exc:
            raise StorageUnavailable(f"cannot remove capture {capture_id}: {exc.strerror or exc}") from None
        with self._lock:
            self._sizes.pop(capture_id, None)
        shutil.rmtree(doomed)

    def apply_retention(self, now: dt.datetime | None = None) -> list[str]:
        """Delete the oldest captures beyond the count, byte and age limits; return their ids."""
        now = now or dt.datetime.now(dt.timezone.utc)
        max_age = dt.timedelta(hours=self.retention.max_age_hours)
        kept_bytes, expired = 0, []
        for index, capture_id in enumerate(self.ids()):  # newest first
            with self._lock:
                size = self._sizes.get(capture_id, 0)
            too_many = index >= self.retention.keep_captures
            too_big = kept_bytes + size > self.retention.max_bytes
            too_old = now - capture_time(capture_id) > max_age
            if too_many or too_big or too_old:
                expired.append(capture_id)
            else:
                kept_bytes += size
        for capture_id in expired:
            try:
                self.delete(capture_id)
                log.info("retention removed capture %s", capture_id)
            except (NotFound, StorageUnavailable, OSError) as exc:
                log.warning("retention could not remove %s: %s", capture_id, getattr(exc, "detail", exc))
        return expired
