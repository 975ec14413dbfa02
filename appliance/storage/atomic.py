"""Write a folder or a file completely or not at all: build it under a temporary name, then rename."""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import tempfile
import uuid
from collections.abc import Iterator
from pathlib import Path

from appliance.errors import BadInput, StorageFull, StorageUnavailable

TEMP_PREFIX = ".incomplete-"


def _fsync_folder(folder: Path) -> None:
    descriptor = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(descriptor)
    finally:
        os.close(descriptor)


def _fsync_file(path: Path) -> None:
    with open(path, "rb") as handle:
        os.fsync(handle.fileno())


# Files synced at once: the filesystem commits their data together rather than one journal
# commit after another (a results folder's dozen files in half the time).
SYNC_THREADS = 4


def sync_files(root: Path) -> None:
    """fsync every file under ``root``, at once: their data are on the disk when it returns.

    ``atomic_folder`` does it before it publishes a folder; a writer that waits for
    something else before its last file can call it meanwhile, and the final sync then
    finds those files clean.
    """
    from concurrent.futures import ThreadPoolExecutor  # only whole folders need it

    files = [path for path in sorted(Path(root).rglob("*")) if path.is_file()]
    with ThreadPoolExecutor(max_workers=SYNC_THREADS) as pool:
        list(pool.map(_fsync_file, files))  # the first error, once every sync has ended


def _fsync_tree(root: Path) -> None:
    sync_files(root)
    _fsync_folder(root)


# Free space below which a write error with no errno is taken for a full filesystem.
NEARLY_FULL_BYTES = 1024 * 1024


def _out_of_space(exc: OSError, folder: Path) -> bool:
    """Whether ``exc``, raised writing into ``folder``, means the filesystem is full.

    numpy (``tofile``: "N requested and M written") and OpenCV (``imwrite`` returns False)
    report a short write without an errno; then the free space says why. Call it before
    removing what the write left, which frees the space again.
    """
    if exc.errno is not None:
        return exc.errno in (errno.ENOSPC, errno.EDQUOT)
    try:
        usage = os.statvfs(folder)
    except OSError:
        return False
    return usage.f_bavail * usage.f_frsize < NEARLY_FULL_BYTES


def check_can_create(final: Path, *, what: str) -> None:
    """``BadInput`` unless ``final`` is new and a folder can be made where it goes.

    Checked before the work that fills it: a folder under ``/proc`` or ``/sys``, or
    beneath a regular file, is refused with a message instead of failing at the end.
    """
    final = Path(final)
    if final.exists() or final.is_symlink():
        raise BadInput(f"{final} exists already; choose a new folder")
    check_writable_folder(final.absolute().parent, what=f"{what} {final}:")


def check_writable_folder(folder: Path, *, what: str, error: type[BadInput] = BadInput) -> None:
    """``error`` unless files can be written in ``folder``, or it can be created.

    Probes by making (and removing) a folder in ``folder`` or in its nearest existing
    ancestor: permissions, read-only mounts and pseudo filesystems (``/proc``, ``/sys``)
    all answer truthfully only to a real attempt. A full disk (ENOSPC, EDQUOT) passes.
    """
    existing = Path(folder).absolute()
    while not existing.exists() and not existing.is_symlink():
        existing = existing.parent
    if not existing.is_dir():
        raise error(f"{what} {existing} is a file, not a folder")
    try:
        os.rmdir(tempfile.mkdtemp(prefix=TEMP_PREFIX, dir=existing))
    except OSError as exc:
        # A full disk is writable once space is freed: the daemon must start and answer
        # 507 (storage_full), not exit as if misconfigured and stay down under systemd.
        if exc.errno in (errno.ENOSPC, errno.EDQUOT):
            return
        raise error(f"{what} cannot write in {existing} ({exc.strerror})") from None


@contextlib.contextmanager
def atomic_folder(final: Path) -> Iterator[Path]:
    """Yield a temporary folder beside ``final``; on success it becomes ``final``.

    On any error the temporary folder is removed and ``final`` is untouched (it must not
    exist yet). A full disk raises ``StorageFull``.
    """
    final = Path(final)
    if final.exists():
        raise FileExistsError(f"{final} exists already")
    temporary = final.parent / f"{TEMP_PREFIX}{final.name}-{uuid.uuid4().hex[:8]}"
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        temporary.mkdir()
    except OSError as exc:
        raise storage_error(exc, final.parent, final.name) from exc
    try:
        yield temporary
        _fsync_tree(temporary)
        os.rename(temporary, final)
    except OSError as exc:
        error = storage_error(exc, final.parent, final.name)
        shutil.rmtree(temporary, ignore_errors=True)
        raise error from exc
    except BaseException:
        shutil.rmtree(temporary, ignore_errors=True)
        raise


def write_file_atomically(path: Path, data: bytes) -> None:
    """Replace ``path`` by a file holding ``data``, synced: readers see the old file or the new.

    A full disk raises ``StorageFull`` and leaves the old file as it was.
    """
    path = Path(path)
    temporary = path.parent / f"{TEMP_PREFIX}{path.name}-{uuid.uuid4().hex[:8]}"
    try:
        with open(temporary, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, path)
        _fsync_folder(path.parent)
    except OSError as exc:
        error = storage_error(exc, path.parent, path.name)
        with contextlib.suppress(OSError):
            temporary.unlink(missing_ok=True)
        raise error from exc


def storage_error(
    exc: OSError, folder: Path, name: str, *, doing: str = "store"
) -> StorageFull | StorageUnavailable:
    """What a failed write of ``name`` into ``folder`` (``doing`` it: store, make, remove)
    tells a client: a full disk, or a store that cannot be written (read-only, no
    permission, gone), with the OS's reason. Called before the write's leftovers are
    removed (see ``_out_of_space``)."""
    if _out_of_space(exc, folder):
        return StorageFull(f"no space left to {doing} {name}")
    return StorageUnavailable(f"cannot {doing} {name} in {folder}: {exc.strerror or exc}")
