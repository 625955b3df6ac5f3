"""Reuse freed memory inside the process while a QA run works (glibc's malloc only).

QA makes and drops many large numpy arrays (100-300 MB each at 36k frames x 10 birds).
glibc serves every block above its mmap threshold (at most 32 MB) with a fresh ``mmap``
and gives it back with ``munmap`` when numpy frees it, so the next large array is new
memory again: each of its pages is faulted in and zeroed by the kernel, and on a virtual
machine that reports free pages to its host (free page reporting) the host backs it
afresh. ``perf`` put 18-25 % of ``pop3d qa``'s samples there (``init_pages_in_batches``).

:func:`reuse_freed_memory` raises the mmap and trim thresholds for the duration of a run,
so large blocks come from malloc's heap and freed ones are handed out again without a
fault; afterwards the thresholds go back to where glibc's own dynamic adjustment takes
them in a process that has freed large blocks (32 MB and 64 MB), and ``malloc_trim``
returns the unused heap to the system. It changes where memory comes from, never a
value: every output is byte for byte the same. The cost is heap fragmentation: the peak
RSS of ``pop3d qa`` at 36k frames x 10 birds grows by about 0.15-0.2 GiB (1.50-1.53 ->
1.64-1.74 GiB, 1.76-1.87 GB).

Without glibc (macOS, Windows, musl) it does nothing, and it leaves the thresholds alone
where the user set them (``MALLOC_MMAP_THRESHOLD_``, ``MALLOC_TRIM_THRESHOLD_``, or
``glibc.malloc`` tunables in ``GLIBC_TUNABLES``).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import threading

__all__ = ["reuse_freed_memory", "one_malloc_arena", "HOLD_BYTES"]

#: mmap and trim threshold while a run holds the context: blocks up to 1 GiB come from the heap
HOLD_BYTES = 1 << 30
#: (mmap, trim) thresholds restored afterwards: glibc's dynamic maxima (DEFAULT_MMAP_THRESHOLD_MAX
#: on 64-bit, and twice it), where its adjustment stands once a block that large was freed
RESTORED_BYTES = (32 << 20, 64 << 20)

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_M_ARENA_MAX = -8

_lock = threading.Lock()
_holders = 0


def _user_tuned(variables=("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_"), tunable="glibc.malloc.") -> bool:
    """True when the environment sets these malloc settings (then they are the user's to keep):
    one of the ``variables``, or a ``GLIBC_TUNABLES`` entry starting with ``tunable``
    (default: the thresholds, or any malloc tunable)."""
    return any(v in os.environ for v in variables) or tunable in os.environ.get("GLIBC_TUNABLES", "")


def one_malloc_arena() -> bool:
    """Make every thread of this process allocate from glibc's main arena (``M_ARENA_MAX`` 1);
    True when it was set.

    A QA run works on three threads (the caller and two workers). With an arena per thread,
    what one thread frees under :func:`reuse_freed_memory` stays in that thread's arena and
    serves only it; with one arena every thread reuses it: the peak RSS of ``pop3d qa`` at 36k
    frames x 10 birds is 1.68-1.69 GiB instead of 1.72-1.85 GiB (its work on a side thread
    beside the detector-3D test), in the same time. glibc keeps the limit for the rest of the
    process (``mallopt`` cannot restore "one per core"), so this is for a process that runs QA
    as its whole work (the ``pop3d qa`` command calls it first), not for the app. Does nothing
    without glibc, or where the environment sets the limit (``MALLOC_ARENA_MAX``,
    ``glibc.malloc.arena_max``).
    """
    if _user_tuned(("MALLOC_ARENA_MAX",), "glibc.malloc.arena_max"):
        return False
    libc = _glibc()
    return libc is not None and bool(libc.mallopt(_M_ARENA_MAX, ctypes.c_int(1)))


def _glibc():
    """The C library when it is glibc with ``mallopt`` and ``malloc_trim``, else None."""
    try:
        if not os.confstr("CS_GNU_LIBC_VERSION").startswith("glibc"):
            return None
    except (AttributeError, ValueError, OSError):  # no confstr, or a C library that is not glibc
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:
        return None
    if not (hasattr(libc, "mallopt") and hasattr(libc, "malloc_trim")):
        return None
    return libc


def _set(libc, mmap_bytes: int, trim_bytes: int) -> None:
    libc.mallopt(_M_MMAP_THRESHOLD, ctypes.c_int(mmap_bytes))
    libc.mallopt(_M_TRIM_THRESHOLD, ctypes.c_int(trim_bytes))


@contextlib.contextmanager
def reuse_freed_memory():
    """Context in which freed large blocks stay in the process for reuse (see the module docstring).

    Nested and concurrent uses are counted: the thresholds are restored and the heap
    trimmed when the last one leaves.
    """
    global _holders
    libc = None if _user_tuned() else _glibc()
    if libc is None:
        yield
        return
    with _lock:
        if _holders == 0:
            _set(libc, HOLD_BYTES, HOLD_BYTES)
        _holders += 1
    try:
        yield
    finally:
        with _lock:
            _holders -= 1
            if _holders == 0:
                _set(libc, *RESTORED_BYTES)
                libc.malloc_trim(ctypes.c_size_t(0))
