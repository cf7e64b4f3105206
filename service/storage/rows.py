"""Rows as the stores keep them: JSON columns and checked ids and pages (every backend).

- `dump_json(value, what, kind, owner_id)`: a mapping as compact JSON text (NumPy scalars
  and arrays become numbers and lists); `StorageError` if it cannot be stored.
- `load_json(text, what, kind, owner_id)`: the stored JSON back; `IntegrityError` naming the
  column if it is malformed.
- `frozen_copy(array)`: the read-only copy of an array just stored that a put returns
  (what a read would decode, without decoding it).
- `check_id(value, what)`, `check_page(limit, offset)`: the arguments every store refuses
  the same way.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import numpy as np

from brdf_client.wire import json_default
from service.storage.base import IntegrityError, StorageError

__all__ = ["check_id", "check_page", "dump_json", "frozen_copy", "load_json"]


def frozen_copy(array: Any) -> np.ndarray:
    """A read-only copy of an array being stored (what a later read decodes, bit-exact)."""
    value = np.array(array, copy=True)
    value.setflags(write=False)
    return value


def dump_json(value: Any, what: str, kind: str, owner_id: str) -> str:
    if not isinstance(value, Mapping):
        raise StorageError(f"{what} of {kind} {owner_id!r} must be a mapping, got {type(value)}")
    try:
        return json.dumps(dict(value), separators=(",", ":"), default=json_default)
    except (TypeError, ValueError) as exc:
        raise StorageError(
            f"{what} of {kind} {owner_id!r} cannot be stored as JSON: {exc}"
        ) from exc


def load_json(text: str, what: str, kind: str, owner_id: str) -> dict[str, Any]:
    try:
        return json.loads(text)
    except ValueError as exc:
        raise IntegrityError(
            kind, owner_id, what, f"malformed JSON ({exc})", what="JSON field"
        ) from exc


def check_id(value: Any, what: str) -> str:
    if not isinstance(value, str) or not value:
        raise StorageError(f"{what} must be a non-empty string, got {value!r}")
    return value


def check_page(limit: int, offset: int) -> None:
    for name, value in (("limit", limit), ("offset", offset)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
            raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
