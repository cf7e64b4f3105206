"""The C allocator of a server process: keep the memory of large answers for the next request.

Offers:

- `keep_large_allocations(mmap_threshold, trim_threshold)`: raise glibc malloc's
  ``M_MMAP_THRESHOLD`` and ``M_TRIM_THRESHOLD`` (``mallopt``) so that blocks of a few
  megabytes (an estimate's (P, n) answer, the body of a request) come from the heap and
  return to it, instead of being mapped fresh from the kernel and unmapped after each
  request. Returns whether it applied (False off glibc, e.g. musl or macOS).

Why: glibc maps a block above its threshold (128 KiB at start, raised by frees of mapped
blocks, so it depends on the process's allocation history) and every page of a fresh
mapping costs a page fault when it is first written. A 10,000-pixel ``.npy`` estimate
answers 3.6 MB: with both its arrays mapped fresh, a request took about 1,700 minor
faults and half the worker's CPU time in the kernel (``python -m benchmarks.bench_http``;
server CPU per request 20 ms against 10 ms with the heap kept, on the shared 2-core
machine), and which of the two a worker got changed from one start to the next. A fixed
threshold makes it the same every time. The cost is memory: up to ``trim_threshold`` of
freed heap stays with each of the allocator's arenas instead of going back to the system.
`service.app.get_app` (the server's factory, run in each worker) calls it; tests and
embedding applications keep the allocator as they found it.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging

__all__ = ["DEFAULT_MMAP_THRESHOLD", "DEFAULT_TRIM_THRESHOLD", "keep_large_allocations"]

logger = logging.getLogger("service.allocator")

#: glibc's ceiling of M_MMAP_THRESHOLD on 64-bit systems (HEAP_MAX_SIZE / 2).
DEFAULT_MMAP_THRESHOLD = 32 * 1024 * 1024
#: Freed heap kept at the top of an arena before it is given back.
DEFAULT_TRIM_THRESHOLD = 128 * 1024 * 1024

# <malloc.h>
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3


def _libc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        libc = ctypes.CDLL(name)
    except OSError:
        return None
    # gnu_get_libc_version is glibc's own: musl and others also have mallopt-less libcs
    if not hasattr(libc, "gnu_get_libc_version") or not hasattr(libc, "mallopt"):
        return None
    libc.mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    libc.mallopt.restype = ctypes.c_int
    return libc


def keep_large_allocations(
    mmap_threshold: int = DEFAULT_MMAP_THRESHOLD, trim_threshold: int = DEFAULT_TRIM_THRESHOLD
) -> bool:
    """Serve blocks below ``mmap_threshold`` from the heap and keep ``trim_threshold`` free.

    Parameters
    ----------
    mmap_threshold : int
        Blocks at least this large are mapped from the kernel (at most 32 MiB on glibc).
    trim_threshold : int
        Free memory at the top of the heap kept for later allocations.

    Returns
    -------
    bool
        True if glibc accepted both settings; False where there is no glibc ``mallopt``
        or it refused a value (the allocator is then left as it was, or half set, which
        is harmless).
    """
    libc = _libc()
    if libc is None:
        logger.info("not glibc: the allocator's thresholds are left as they are")
        return False
    applied = bool(libc.mallopt(_M_MMAP_THRESHOLD, mmap_threshold)) and bool(
        libc.mallopt(_M_TRIM_THRESHOLD, trim_threshold)
    )
    if not applied:
        logger.warning(
            "glibc refused the allocator thresholds (mmap %d, trim %d bytes)",
            mmap_threshold,
            trim_threshold,
        )
    return applied
