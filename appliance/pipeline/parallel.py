"""Independent pieces of the pipeline's work (blocks of pixels, bands of rows) on threads.

numpy releases the GIL inside its loops over arrays of more than a few hundred elements,
so blocks handed to separate threads run on separate cores: on a 2-core board that is
what wall time has left to gain. The threads are started once per process and kept (a
thread's start costs about as much as a small block's work); the calling thread works
through the pieces too. How many threads a call may use is set per reconstruction
(``pipeline.threads``, 0 for one per core this process may run on); with one, every
piece runs on the calling thread, in order. A piece running on a pool thread that asks
for parallel work of its own gets it on its own thread: pools are never nested.
"""

from __future__ import annotations

import contextlib
import contextvars
import os
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

Item = TypeVar("Item")
Result = TypeVar("Result")

# Threads a call may use; None: one per available core.
_requested: contextvars.ContextVar[int | None] = contextvars.ContextVar("pipeline_threads", default=None)
_on_pool_thread = threading.local()
_pool: ThreadPoolExecutor | None = None
_pool_size = 0
_pool_lock = threading.Lock()


def available_cores() -> int:
    """Cores this process may run on (its CPU affinity, which a container or a systemd
    ``CPUAffinity=`` narrows; the machine's count where affinity is unknown)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def thread_count() -> int:
    """Threads the current call may use: 1 on a pool thread, else as set by ``threads``."""
    if getattr(_on_pool_thread, "active", False):
        return 1
    requested = _requested.get()
    return available_cores() if not requested else requested


@contextlib.contextmanager
def threads(count: int) -> Iterator[None]:
    """Within the block, parallel work uses ``count`` threads (0: one per available core)."""
    if count < 0:
        raise ValueError(f"thread count must be 0 (one per core) or positive, got {count}")
    token = _requested.set(count or None)
    try:
        yield
    finally:
        _requested.reset(token)


def _executor(helpers: int) -> ThreadPoolExecutor:
    """The process's pool, with room for at least ``helpers`` threads (grown if need be)."""
    global _pool, _pool_size
    with _pool_lock:
        if _pool is None or _pool_size < helpers:
            if _pool is not None:
                _pool.shutdown(wait=False)
            _pool, _pool_size = ThreadPoolExecutor(max_workers=helpers, thread_name_prefix="pipeline"), helpers
        return _pool


def _forget_pool() -> None:
    """In a forked child the parent's threads do not exist: start afresh."""
    global _pool, _pool_size, _pool_lock
    _pool, _pool_size, _pool_lock = None, 0, threading.Lock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_pool)


# Elements below which a piece of element-wise work is not worth a thread's hand-over.
LEAST_SPAN = 65536


def spans(length: int, *, least: int | None = None) -> list[slice]:
    """``range(length)`` cut into one slice a thread (each at least ``least`` long, default
    ``LEAST_SPAN``; the last may be shorter): for independent elements that cost alike."""
    count = max(1, min(thread_count(), length // (LEAST_SPAN if least is None else least)))
    size = -(-length // count)
    return [slice(start, start + size) for start in range(0, length, size)] or [slice(0, 0)]


def map_pieces(function: Callable[[Item], Result], items: Sequence[Item]) -> list[Result]:
    """``[function(item) for item in items]``, the items shared out among ``thread_count()``
    threads (the caller's included), each taking the next one as it finishes its last.

    ``function`` must be safe to run on several items at once (writing to disjoint parts
    of shared arrays is). The first exception any piece raises is raised here, once every
    running piece has finished; pieces not yet started are then skipped.
    """
    count = min(thread_count(), len(items))
    if count <= 1:
        return [function(item) for item in items]
    results: list = [None] * len(items)
    claim = threading.Lock()
    position = [0]
    failed = threading.Event()

    def work_through(on_pool: bool) -> None:
        _on_pool_thread.active = True
        try:
            while not failed.is_set():
                with claim:
                    index = position[0]
                    position[0] += 1
                if index >= len(items):
                    return
                try:
                    results[index] = function(items[index])
                except BaseException:
                    failed.set()
                    raise
        finally:
            _on_pool_thread.active = on_pool

    helpers = [_executor(count - 1).submit(work_through, True) for _ in range(count - 1)]
    try:
        work_through(False)
    finally:
        errors = [helper.exception() for helper in helpers]
    for error in errors:
        if error is not None:
            raise error
    return results


def together(*calls: Callable[[], Result]) -> list[Result]:
    """The results of independent calls, made on the pipeline's threads (longest first
    is best: each thread takes the next call as it finishes its last)."""
    return map_pieces(lambda call: call(), calls)
