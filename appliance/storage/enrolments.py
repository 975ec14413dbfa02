"""Enrolment records: one small JSON file each under ``<store>/enrolments/``, written atomically.

Encrypted like every stored capture when the store has a key (the record names its
subject). Ids have the captures' form (UTC time, then its millisecond and random bits),
so their age is read from the id, and retention removes them after the captures'
``max_age_hours``.
"""

from __future__ import annotations

import datetime as dt
import json
import logging
from pathlib import Path
from typing import Any

from appliance.errors import NotFound
from appliance.storage.atomic import TEMP_PREFIX, write_file_atomically
from appliance.storage.encryption import FileCipher
from appliance.storage.store import CAPTURE_ID, capture_time

log = logging.getLogger(__name__)

ENROLMENTS_FOLDER = "enrolments"
SUFFIX = ".json"


def check_enrolment_id(enrolment_id: str) -> str:
    if not isinstance(enrolment_id, str) or not CAPTURE_ID.fullmatch(enrolment_id):
        raise NotFound(f"no enrolment {enrolment_id!r}: enrolment ids look like 20260101T120000Z-0123abcd")
    return enrolment_id


class EnrolmentStore:
    def __init__(self, root: Path, *, cipher: FileCipher | None = None) -> None:
        self.root = Path(root)
        self.cipher = cipher
        self.root.mkdir(parents=True, exist_ok=True)
        for leftover in self.root.glob(f"{TEMP_PREFIX}*"):
            leftover.unlink(missing_ok=True)

    def _path(self, enrolment_id: str) -> Path:
        return self.root / f"{check_enrolment_id(enrolment_id)}{SUFFIX}"

    def save(self, record: dict[str, Any]) -> None:
        path = self._path(record["id"])
        data = json.dumps(record, indent=2).encode()
        write_file_atomically(path, self.cipher.encrypt(data, path.name) if self.cipher else data)

    def load(self, enrolment_id: str) -> dict[str, Any]:
        path = self._path(enrolment_id)
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            raise NotFound(f"no enrolment {enrolment_id}") from None
        return json.loads(self.cipher.decrypt(data, path.name) if self.cipher else data)

    def delete(self, enrolment_id: str) -> None:
        try:
            self._path(enrolment_id).unlink()
        except FileNotFoundError:
            raise NotFound(f"no enrolment {enrolment_id}") from None

    def ids(self) -> list[str]:
        return sorted((p.name.removesuffix(SUFFIX) for p in self.root.glob(f"*{SUFFIX}")
                       if CAPTURE_ID.fullmatch(p.name.removesuffix(SUFFIX))), reverse=True)

    def expired(self, max_age_hours: float, now: dt.datetime | None = None) -> list[str]:
        """Ids of the enrolments older than ``max_age_hours``."""
        now = now or dt.datetime.now(dt.timezone.utc)
        limit = dt.timedelta(hours=max_age_hours)
        return [i for i in self.ids() if now - capture_time(i) > limit]
