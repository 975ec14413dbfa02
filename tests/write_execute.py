"""Run a Python command with writable-then-executable memory denied, as the systemd unit's
``MemoryDenyWriteExecute=yes`` runs the daemon.

systemd applies that setting with the kernel's ``PR_SET_MDWE`` (Linux 6.3 and newer; a
seccomp filter on older kernels): no mapping may become executable once writable, for the
process and every child it starts. ``python -m tests.write_execute ARGS`` sets it and then
becomes ``python ARGS``.
"""

from __future__ import annotations

import ctypes
import os
import sys

PR_SET_MDWE = 65
PR_GET_MDWE = 66
PR_MDWE_REFUSE_EXEC_GAIN = 1


def _prctl(option: int, argument: int = 0) -> int:
    libc = ctypes.CDLL(None, use_errno=True)
    result = libc.prctl(ctypes.c_int(option), *(ctypes.c_ulong(a) for a in (argument, 0, 0, 0)))
    if result < 0:
        raise OSError(ctypes.get_errno(), os.strerror(ctypes.get_errno()))
    return result


def deny_write_execute() -> None:
    """Deny this process and its children memory that becomes executable once writable.

    Raises OSError (EINVAL) on a kernel without ``PR_SET_MDWE``."""
    _prctl(PR_SET_MDWE, PR_MDWE_REFUSE_EXEC_GAIN)
    if not _prctl(PR_GET_MDWE) & PR_MDWE_REFUSE_EXEC_GAIN:
        raise OSError("PR_SET_MDWE was accepted but is not in force")


if __name__ == "__main__":
    deny_write_execute()
    os.execv(sys.executable, [sys.executable, *sys.argv[1:]])
