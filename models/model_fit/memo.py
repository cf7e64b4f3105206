"""One fit per input: the last few results of a hemisphere fit, by the pixels' content.

Every output of a hemisphere fit (the field, normals, albedo, parameters, residual, flag
and the Ward maps, `models.model_fit.hemisphere`) comes from one fit of the pixels; the
image pipeline asks for them map by map (`models.estimators.maps`, one call per map and
tile). `FitMemo` keeps the last results by a digest of the pixel vectors (their bytes,
shape, dtype and the saturation level), so the second map of the same pixels reads the
first one's fit instead of fitting again. The arrays it hands out are read-only views
shared between callers; it holds a few entries and a bounded number of bytes, so a
whole-image call passes through uncached.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["FitMemo"]

_ENTRIES = 8
"""Results kept: the maps of one tile, and a few tiles in flight on other threads."""
_BYTES = 64 << 20
"""Largest total of the results' arrays kept (a result larger than this is not kept)."""


def _read_only(array: Any) -> Any:
    if isinstance(array, np.ndarray):
        view = array.view()
        view.flags.writeable = False
        return view
    return array


class FitMemo:
    """The last results of a fit by the digest of its input, bounded in entries and bytes.

    Examples
    --------
    >>> memo, calls = FitMemo(), []
    >>> def fit(v):
    ...     calls.append(1)
    ...     return {"sum": v.sum(axis=1)}
    >>> v = np.ones((2, 3))
    >>> first = memo.get(v, None, "fit", lambda: fit(v))
    >>> again = memo.get(v.copy(), None, "fit", lambda: fit(v))
    >>> len(calls), again["sum"].tolist(), again["sum"].flags.writeable
    (1, [3.0, 3.0], False)
    """

    def __init__(self) -> None:
        self._entries: OrderedDict[tuple[Any, ...], dict[str, Any]] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()

    @staticmethod
    def key(v: np.ndarray, saturation: float | None) -> tuple[Any, ...]:
        """The digest of pixel vectors ``v`` (their bytes, shape, dtype) and the level."""
        contiguous = np.ascontiguousarray(v)
        digest = hashlib.blake2b(memoryview(contiguous).cast("B"), digest_size=16).digest()
        return digest, contiguous.shape, contiguous.dtype.str, saturation

    def get(
        self,
        v: np.ndarray,
        saturation: float | None,
        part: str,
        compute: Callable[[], dict[str, Any]],
    ) -> dict[str, Any]:
        """The arrays (read-only) of ``part`` for pixels ``v``: kept ones, else
        ``compute()``'s (a mapping of names to arrays), kept when they fit."""
        key = self.key(v, saturation)
        with self._lock:
            entry = self._entries.get(key)
            if entry is not None and part in entry:
                self._entries.move_to_end(key)
                return entry[part]
        arrays = {name: _read_only(value) for name, value in compute().items()}
        size = sum(value.nbytes for value in arrays.values() if isinstance(value, np.ndarray))
        if size > _BYTES:
            return arrays
        with self._lock:
            entry = self._entries.setdefault(key, {})
            if part not in entry:
                entry[part] = arrays
                self._bytes += size
                entry.setdefault("_bytes", 0)
                entry["_bytes"] += size
            self._entries.move_to_end(key)
            while len(self._entries) > _ENTRIES or self._bytes > _BYTES:
                _, dropped = self._entries.popitem(last=False)
                self._bytes -= dropped["_bytes"]
            return entry.get(part, arrays)
