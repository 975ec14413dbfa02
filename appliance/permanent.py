"""Start-up without garbage collection: what a command makes before its work lives as long as
its process.

Importing a command's modules and loading the configuration make tens of thousands of
objects (modules, classes, pydantic's validators) that live until the process ends, and the
collector scans each of them while they are made and again at exit: about 0.1 s of
``reconstruct``'s CPU. Inside ``permanent()`` it does not run; at the end every object alive
is moved to the permanent generation (``gc.freeze``), which no collection looks at again.
Cycles made inside are never collected, so start-up belongs inside, the work does not.

Only a process that is the CLI's own does this (``own_process``): a caller of ``cli.main``
in a longer-lived process (a test run) keeps its collector as it was.
"""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Iterator

_own_process = False


def own_process() -> None:
    """Called by the CLI when it is the process's program: ``permanent()`` takes effect."""
    global _own_process
    _own_process = True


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
