"""numba's ``njit`` with its on-disk cache where the installation gives it a place.

``njit(cache=True)`` keeps a kernel's machine code beside its source (``__pycache__``) or
in ``NUMBA_CACHE_DIR`` / the user's cache directory, and refuses to compile at all (a
``RuntimeError`` when the module is imported) where none of them is writable: a package
installed by root and run by a user without a home, as in the container image. There
`cached_njit` compiles the kernel without the cache instead (once per process, a few
seconds on its first call), so the kernels work wherever the code is installed.

Offers `cached_njit(**options)`: ``numba.njit(cache=True, **options)``, or without the
cache where it cannot be kept.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import numba

__all__ = ["cached_njit"]

logger = logging.getLogger(__name__)


def cached_njit(**options: Any) -> Callable[[Callable[..., Any]], Any]:
    """``numba.njit(cache=True, **options)``, without the cache where it has no place.

    Examples
    --------
    >>> @cached_njit(nogil=True)
    ... def twice(x):
    ...     return 2 * x
    >>> twice(21)
    42
    """

    def decorate(function: Callable[..., Any]) -> Any:
        try:
            return numba.njit(cache=True, **options)(function)
        except RuntimeError as exc:  # "cannot cache function ...: no locator available"
            logger.info("numba kernel %s compiled without a cache: %s", function.__name__, exc)
            return numba.njit(**options)(function)

    return decorate
