"""Start-up without garbage collection: what a command makes before its work lives as long as
its process.

Importing a command's modules and loading the configuration make tens of thousands of
objects (modules, classes, pydantic's validators) that live until the process ends, and the
collector scans each of them while they are made and again at exit: about 0.1 s of
``reconstruct``'s CPU. Inside ``permanent()`` it does not run; at the end every object alive
is moved to the permanent generation (``gc.freeze``), which no collection looks at again.
Cycles made inside are never collected, so start-up belongs inside, the work does not.

At the end, the same objects need not be freed one by one either: a command whose files are
written and synced ends its process at once (``exit_at_once``).

Only a process that is the CLI's own does this (``own_process``): a caller of ``cli.main``
in a longer-lived process (a test run) keeps its collector as it was, and its life.
"""

from __future__ import annotations

import contextlib
import gc
import logging
import os
import sys
from collections.abc import Iterator

_own_process = False


def own_process() -> None:
    """Called by the CLI when it is the process's program: ``permanent()`` takes effect."""
    global _own_process
    _own_process = True


def is_own_process() -> bool:
    """Whether the CLI is the process's program (``own_process``): what a command sets up for
    its whole process (the collector, the environment) is then its own to set."""
    return _own_process


@contextlib.contextmanager
def permanent() -> Iterator[None]:
    """No garbage collection inside; everything alive at the end is frozen (``gc.freeze``)."""
    if not _own_process:
        yield
        return
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        gc.freeze()
        if enabled:
            gc.enable()


def exit_at_once(code: int) -> None:
    """End the CLI's own process now with ``code``, its output flushed, without the
    interpreter's teardown; elsewhere (``cli.main`` inside a longer-lived process) return.

    The teardown frees every module, class and array one by one (0.02 s after
    ``reconstruct``), and runs the exit handlers, which have nothing left to do once a
    command has closed its files and ended its threads: call it only then.
    """
    if not _own_process:
        return
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
