"""One daemon per store: an exclusive lock on the store's folder, held for the daemon's life.

A second daemon on the same store reported the first one's running job as interrupted,
deleted its half-written capture and then made it fail to store. The lock is the kernel's
``flock`` on the folder itself, so it needs no file (a full disk cannot refuse it) and
ends with the process, however that ends.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path

from appliance.errors import ConfigError
from appliance.storage.atomic import storage_error


@contextlib.contextmanager
def exclusive_store(folder: Path) -> Iterator[None]:
    """Hold ``folder`` (made if missing) for this process; ``ConfigError`` if another holds
    it, ``StorageFull`` or ``StorageUnavailable`` if it cannot be made or opened."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        descriptor = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    except OSError as exc:
        raise storage_error(exc, folder.parent, "the store's folder", doing="make") from None
    try:
        try:
            fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ConfigError(f"store.path {folder} is in use by another appliance daemon: stop it, "
                              "or give this one a store of its own") from None
        yield
    finally:
        os.close(descriptor)
