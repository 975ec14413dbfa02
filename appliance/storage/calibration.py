"""The installed calibration: a calibration record folder, swapped in atomically.

Lives under the state directory as ``calibration`` -> ``calibrations/<stamp>/``, a
symbolic link replaced in one ``rename``, so a reader sees the old calibration or the new
one, never a mixture. Each version folder is a calibration record
(``appliance.calibration.record``): ``calibration.json`` (with ``installed`` added) and
the gain maps it names, ``<name>.npy``. A version is validated by reading it back as a
record before the link moves, so a record the pipeline cannot use is never installed.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import io
import json
import logging
import os
import re
import shutil
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from appliance.calibration.record import CalibrationRecord, read_record
from appliance.errors import BadInput, InvalidCalibration, NotFound
from appliance.storage.atomic import TEMP_PREFIX, atomic_folder, storage_error

log = logging.getLogger(__name__)

GAIN_MAP_NAME = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
DOCUMENT = "calibration.json"
LINK_PREFIX = ".calibration-link-"  # the new link, before it replaces the old one
# A version on its way out (replaced or removed): never installed again, removed at start.
REPLACED_PREFIX = "replaced-"


def parse_gain_map(name: str, data: bytes, shape: tuple[int, int]) -> np.ndarray:
    """A gain map from ``.npy`` bytes, or ``InvalidCalibration`` saying what is wrong."""
    if not GAIN_MAP_NAME.match(name):
        raise InvalidCalibration(f"gain map name {name!r} must be 1-64 letters, digits, '_' or '-'")
    try:
        array = np.load(io.BytesIO(data), allow_pickle=False)
    except (ValueError, OSError, EOFError):
        raise InvalidCalibration(f"gain map {name} is not an .npy array") from None
    if not isinstance(array, np.ndarray):  # np.load opens an .npz archive as well
        raise InvalidCalibration(f"gain map {name} is an .npz archive, not an .npy array")
    if array.shape != shape:
        raise InvalidCalibration(f"gain map {name} is {array.shape}; the camera gives {shape}")
    if not np.issubdtype(array.dtype, np.floating) or not np.all(np.isfinite(array)) or not np.all(array > 0):
        raise InvalidCalibration(f"gain map {name} must hold finite positive floats")
    return array.astype(np.float32)


def parse_stamp(stamp: Any) -> dt.datetime:
    """The ``installed`` instant of a document; one without a time zone is UTC, as we write it."""
    try:
        instant = dt.datetime.fromisoformat(stamp)
    except (TypeError, ValueError):
        raise InvalidCalibration(f"the installed {DOCUMENT} has 'installed': {stamp!r}, not an ISO 8601 "
                                 "instant; install a calibration again") from None
    return instant if instant.tzinfo is not None else instant.replace(tzinfo=dt.timezone.utc)


def check_document(document: Any) -> dict[str, Any]:
    if not isinstance(document, dict):
        raise InvalidCalibration("the calibration document must be a JSON object")
    return document


def new_version_stamp() -> str:
    """A version folder's name: its creation instant, then a random suffix."""
    return f"{dt.datetime.now(dt.timezone.utc):%Y%m%dT%H%M%S%fZ}-{uuid.uuid4().hex[:6]}"


class CalibrationStore:
    def __init__(self, state_dir: Path) -> None:
        self.link = Path(state_dir) / "calibration"
        self.versions = Path(state_dir) / "calibrations"
        try:
            self.versions.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise storage_error(exc, self.versions.parent, "the calibrations folder", doing="make") from exc
        self._remove_unused()
        self._installed = self._read_installed()  # cached: status reads it on the event loop

    def _read_installed(self) -> dt.datetime | None:
        try:
            return parse_stamp(self.current()["installed"])
        except NotFound:
            return None
        except InvalidCalibration as exc:  # reported by GET /v1/calibration; the daemon still starts
            log.warning("%s", exc.detail)
            return None

    def _remove_unused(self) -> None:
        """Versions the link does not point to are leftovers of an earlier install.

        Without any link, an install stopped after moving ``appliance calibrate``'s folder
        aside and before placing its link (or before placing the first link): its version
        is complete and checked, so the install is finished, not both calibrations lost.
        """
        if self.link.is_symlink() and not self.link.exists():
            # A removal stopped after its version was marked replaced: nothing is installed.
            self.link.unlink()
        current = self.link.resolve().name if self.link.is_symlink() else None
        if not self.link.is_symlink() and not self.link.exists():
            installs = sorted(folder.name for folder in self.versions.iterdir()
                              if not folder.name.startswith((REPLACED_PREFIX, TEMP_PREFIX)))
            if installs:
                current = installs[-1]
                self._point_link_to(current)
                log.warning("finished an interrupted calibration install: %s", current)
        for folder in self.versions.iterdir():
            if folder.name != current:
                shutil.rmtree(folder, ignore_errors=True)
        for stray in self.link.parent.glob(f"{LINK_PREFIX}*"):
            stray.unlink(missing_ok=True)

    def current(self) -> dict[str, Any]:
        """The installed document, with ``installed``, ``age_s`` and ``gain_maps`` names."""
        path = self.link / DOCUMENT
        try:
            document = check_document(json.loads(path.read_text(encoding="utf-8")))
        except FileNotFoundError:
            raise NotFound("no calibration is installed") from None
        except (ValueError, InvalidCalibration) as exc:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
            raise InvalidCalibration(
                f"the installed {DOCUMENT} is damaged ({exc}); install a calibration again") from None
        # ``appliance calibrate`` writes the record in place, without an ``installed`` stamp.
        stamp = document.get("installed") or dt.datetime.fromtimestamp(
            path.stat().st_mtime, dt.timezone.utc).isoformat()
        age_s = (dt.datetime.now(dt.timezone.utc) - parse_stamp(stamp)).total_seconds()
        gain_maps = sorted(p.stem for p in self.link.glob("*.npy"))
        return {"document": document, "installed": stamp, "age_s": round(age_s, 3), "gain_maps": gain_maps}

    def age_s(self) -> float | None:
        if self._installed is None:
            return None
        return round((dt.datetime.now(dt.timezone.utc) - self._installed).total_seconds(), 3)

    def install(
        self,
        document: Any,
        gain_maps: dict[str, np.ndarray],
        *,
        check: Callable[[CalibrationRecord], None] | None = None,
    ) -> dict[str, Any]:
        """Install a checked document and gain maps atomically; the previous one is removed.

        ``check`` sees the record as the pipeline will read it and raises
        ``InvalidCalibration`` when it would make captures fail; nothing is installed then.
        """
        document = {**check_document(document), "installed": dt.datetime.now(dt.timezone.utc).isoformat()}
        stamp = new_version_stamp()
        with atomic_folder(self.versions / stamp) as folder:
            (folder / DOCUMENT).write_text(json.dumps(document, indent=2), encoding="utf-8")
            for name, array in gain_maps.items():
                np.save(folder / f"{name}.npy", array)
            try:
                record = read_record(folder)
            except BadInput as exc:
                raise InvalidCalibration(exc.detail) from None
            if check is not None:
                check(record)
        previous = self._swap_link_to(stamp)
        if previous is not None:
            shutil.rmtree(previous, ignore_errors=True)
        self._installed = parse_stamp(document["installed"])
        return self.current()

    def _new_link_to(self, version: str) -> Path:
        temporary_link = self.link.parent / f"{LINK_PREFIX}{uuid.uuid4().hex[:8]}"
        os.symlink(Path("calibrations") / version, temporary_link)
        return temporary_link

    def _point_link_to(self, version: str) -> None:
        os.replace(self._new_link_to(version), self.link)

    def _swap_link_to(self, version: str) -> Path | None:
        """Point the link at a new version; the version it pointed to, to remove.

        The new link is made before anything is moved, so a failure (a full disk, a
        read-only state directory) leaves the installed calibration as it was."""
        temporary_link: Path | None = None
        aside: Path | None = None
        try:
            temporary_link = self._new_link_to(version)
            previous, aside = self._previous_version()
            os.replace(temporary_link, self.link)
            return previous
        except OSError as exc:
            error = storage_error(exc, self.link.parent, "the calibration")
            if temporary_link is not None:
                with contextlib.suppress(OSError):
                    temporary_link.unlink(missing_ok=True)
            try:
                if aside is not None:  # put ``appliance calibrate``'s folder back where it was
                    os.rename(aside, self.link)
            except OSError:
                # Neither is in place: the new version stays, for the next start to install.
                log.error("the calibration folder moved aside to %s could not be put back", aside)
            else:
                shutil.rmtree(self.versions / version, ignore_errors=True)
            raise error from exc

    def remove(self) -> None:
        """Remove the installed calibration: captures use the configured rig again.

        The version is marked replaced before the link goes, so that an interruption at
        any step leaves no calibration rather than bring this one back at the next start."""
        try:
            previous, _ = self._previous_version()
            if previous is None:
                raise NotFound("no calibration is installed")
            if self.link.is_symlink():
                marked = previous.with_name(REPLACED_PREFIX + previous.name)
                if previous.exists():
                    os.rename(previous, marked)
                self.link.unlink()
                previous = marked
        except OSError as exc:
            raise storage_error(exc, self.link.parent, "the calibration", doing="remove") from exc
        shutil.rmtree(previous, ignore_errors=True)
        self._installed = None

    def version_key(self) -> tuple[str, int] | None:
        """Changes whenever another calibration is installed (by the daemon or by
        ``appliance calibrate``); None when none is."""
        try:
            return str(self.link.resolve()), (self.link / DOCUMENT).stat().st_mtime_ns
        except OSError:
            return None

    def _previous_version(self) -> tuple[Path | None, Path | None]:
        """The version folder the link points to, to remove once the new one is installed,
        and, when it had to be moved, where it went.

        ``appliance calibrate`` writes a real folder where the link goes; a link cannot
        replace a folder in one rename, so that folder is first moved among the versions.
        """
        if self.link.is_symlink():
            return self.link.resolve(), None
        if self.link.is_dir():
            aside = self.versions / f"{REPLACED_PREFIX}{new_version_stamp()}"
            os.rename(self.link, aside)
            return aside, aside
        return None, None
