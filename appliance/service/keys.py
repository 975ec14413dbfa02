"""API keys: stored hashed in a JSON file, checked in constant time, two roles.

A key is ``apk_<id>_<secret>``; the file keeps the id, a name, the role and the SHA-256
of the whole key. Keys are 256-bit random, so a fast hash is enough (there is nothing to
brute-force), and the secret itself is never stored or logged.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import hmac
import json
import re
import os
import secrets
import threading
from pathlib import Path
from typing import Any, Literal

from appliance.errors import BadInput, ConfigError, NotFound
from appliance.validation import read_limited

Role = Literal["reader", "operator"]
ROLES: tuple[Role, ...] = ("reader", "operator")


# Compared with hmac.compare_digest, which refuses (TypeError) a non-ASCII string.
SHA256_HEX = re.compile(r"[0-9a-f]{64}")


def _digest(key: str) -> str:
    return hashlib.sha256(key.encode("utf-8", "surrogateescape")).hexdigest()


# About 200 bytes a key: room for thousands.
MAX_KEY_FILE_BYTES = 1024 * 1024


def _read_entries(path: Path) -> list[dict[str, Any]]:
    try:
        data = json.loads(read_limited(path, limit=MAX_KEY_FILE_BYTES).decode("utf-8"))
    except FileNotFoundError:
        return []
    except OSError as exc:
        raise ConfigError(f"cannot read API keys {path}: {exc.strerror}") from None
    except ValueError as exc:  # not UTF-8, or not JSON
        raise ConfigError(f"cannot read API keys {path}: {exc}") from None
    entries = data.get("keys") if isinstance(data, dict) else None
    if not isinstance(entries, list):
        raise ConfigError(f"API keys {path}: expected {{'keys': [{{id, name, role, sha256}}, ...]}}")
    for index, entry in enumerate(entries):
        problem = _entry_problem(entry)
        if problem is not None:
            raise ConfigError(f"API keys {path}: entry {index} {problem}")
    return entries


def _entry_problem(entry: Any) -> str | None:
    """What makes a key-file entry unusable, or None; every reader of entries relies on these keys."""
    if not isinstance(entry, dict):
        return "must be an object {id, name, role, sha256}"
    if not isinstance(entry.get("id"), str) or not entry["id"]:
        return "needs a string 'id'"
    if entry.get("role") not in ROLES:
        return f"needs a 'role' of {' or '.join(ROLES)}"
    if not isinstance(entry.get("sha256"), str) or not SHA256_HEX.fullmatch(entry["sha256"]):
        return "needs a 'sha256' of 64 lowercase hex digits (what `appliance keys add` writes)"
    return None


class KeyFile:
    """The key file as the ``appliance keys`` command edits it."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)

    def entries(self) -> list[dict[str, Any]]:
        return _read_entries(self.path)

    def _write(self, entries: list[dict[str, Any]]) -> None:
        """Replace the file atomically, keeping its mode and group (the daemon's group reads it)."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        temporary = self.path.with_name(f".{self.path.name}.{secrets.token_hex(4)}")
        descriptor = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o640)
        with os.fdopen(descriptor, "w", encoding="utf-8") as handle:
            json.dump({"keys": entries}, handle, indent=2)
            handle.flush()
            if self.path.exists():
                existing = self.path.stat()
                os.fchmod(handle.fileno(), existing.st_mode & 0o777)
                os.fchown(handle.fileno(), -1, existing.st_gid)
            os.fsync(handle.fileno())
        os.replace(temporary, self.path)

    def add(self, name: str, role: Role) -> tuple[str, dict[str, Any]]:
        """Create a key; returns the key (shown once, never stored) and its entry."""
        if role not in ROLES:
            raise BadInput(f"role must be one of {', '.join(ROLES)}")
        entries = self.entries()
        key_id = secrets.token_hex(4)
        key = f"apk_{key_id}_{secrets.token_urlsafe(32)}"
        entry = {"id": key_id, "name": name, "role": role, "sha256": _digest(key),
                 "created": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")}
        self._write([*entries, entry])
        return key, entry

    def revoke(self, key_id: str) -> dict[str, Any]:
        entries = self.entries()
        kept = [e for e in entries if e.get("id") != key_id]
        if len(kept) == len(entries):
            raise NotFound(f"no API key with id {key_id!r}")
        self._write(kept)
        return next(e for e in entries if e.get("id") == key_id)


class KeyRing:
    """The keys the daemon checks against; reloads the file when it changes."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._lock = threading.Lock()
        self._stamp: tuple[int, int] | None = None
        self._entries: list[dict[str, Any]] = []
        self.reload()

    def _file_stamp(self) -> tuple[int, int] | None:
        try:
            stat = self.path.stat()
        except FileNotFoundError:
            return None
        return stat.st_mtime_ns, stat.st_size

    def reload(self) -> None:
        """Read the file again; a broken file keeps the keys loaded before (and raises)."""
        stamp = self._file_stamp()
        entries = _read_entries(self.path)
        with self._lock:
            self._entries, self._stamp = entries, stamp

    def _refresh(self) -> None:
        if self._file_stamp() != self._stamp:
            try:
                self.reload()
            except ConfigError:
                pass  # keep serving with the last good keys; SIGHUP reports the error

    @property
    def enabled(self) -> bool:
        self._refresh()
        return bool(self._entries)

    def entry(self, key_id: str) -> dict[str, Any] | None:
        """The entry with id ``key_id`` (a browser session's key), None once revoked."""
        self._refresh()
        with self._lock:
            return next((e for e in self._entries if e["id"] == key_id), None)

    def match(self, key: str) -> dict[str, Any] | None:
        """The entry of ``key``, comparing against every entry in constant time."""
        self._refresh()
        digest = _digest(key)
        found = None
        with self._lock:
            for entry in self._entries:
                if hmac.compare_digest(entry["sha256"], digest):
                    found = entry
        return found
