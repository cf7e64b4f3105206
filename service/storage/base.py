"""The storage interface of the service: stored values, the `Store` protocol and its errors.

The service keeps two kinds of objects, both immutable and content-addressed (their id is
a hash of their canonical definition, computed by `service.identity`):

- `StoredRig`: a registered rig, its canonical definition and its system matrix ``H``.
- `StoredEstimator`: a trained estimator of a rig, its canonical training request, its
  JSON metadata and its arrays (``W``, ``b``, ``error_covariance``, ...).
- `StoredObject`: a stored capture (an object's normalised image stack and the estimator
  that looks at it): its row only; the pixels live as chunked Zarr arrays outside the
  store (`service.storage.chunks`), at the row's ``location``, with the SHA-256 of every
  chunk in the row.

`Store` is the protocol every backend implements (`service.storage.sqlite.SQLiteStore` is
the embedded default; a PostgreSQL backend for several workers fits behind the same
protocol). Errors, all `StorageError`:

- `NotFoundError(kind, id)`: no such rig or estimator (HTTP 404).
- `HasEstimatorsError(rig_id, count)`: a rig still has estimators and the delete does not
  cascade (HTTP 409).
- `HasObjectsError(kind, id, count)`: stored objects still use the estimator (or the
  rig's estimators): they are never deleted implicitly (HTTP 409).
- `IntegrityError(kind, id, array_name)`: a stored array does not match its SHA-256 (or
  cannot be decoded): the store never returns wrong numbers (HTTP 500, logged).
- `SchemaVersionError(found, supported)`: the database was written by a newer schema.
- `StorageUnavailableError`: the store is closed, busy beyond its timeout, or cannot be
  reached (HTTP 503).

Also `utc_now()`: the current time in the ISO 8601 UTC form the stores use for
``created_at``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = [
    "HasEstimatorsError",
    "HasObjectsError",
    "IntegrityError",
    "NotFoundError",
    "SchemaVersionError",
    "StorageError",
    "StorageUnavailableError",
    "Store",
    "StoredEstimator",
    "StoredObject",
    "StoredRig",
    "normalize_timestamp",
    "utc_now",
]

_TIMESTAMP_FORMAT = "%Y-%m-%dT%H:%M:%S.%fZ"


def utc_now() -> str:
    """Return the current time as ISO 8601 UTC with microseconds.

    The form is ``2026-01-02T03:04:05.000006Z``.

    Returns
    -------
    str
        The timestamp; all such strings sort in time order.
    """
    return datetime.now(UTC).strftime(_TIMESTAMP_FORMAT)


def normalize_timestamp(value: str) -> str:
    """Return ``value`` in the fixed ISO 8601 UTC form of `utc_now` (an empty string: now).

    Stores keep timestamps in one spelling so that ordering by the string is ordering in
    time (pagination sorts by ``created_at`` then ``id``).

    Parameters
    ----------
    value : str
        An ISO 8601 timestamp with a time zone (``Z`` or an offset), or ``""``.

    Returns
    -------
    str
        The same instant as ``YYYY-MM-DDTHH:MM:SS.ffffffZ``.

    Raises
    ------
    ValueError
        If ``value`` is not ISO 8601 or has no time zone.
    """
    if value == "":
        return utc_now()
    try:
        instant = datetime.fromisoformat(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(
            f"created_at {value!r} is not an ISO 8601 timestamp; expected e.g. "
            "'2026-01-02T03:04:05Z'"
        ) from exc
    if instant.tzinfo is None:
        raise ValueError(
            f"created_at {value!r} has no time zone; expected UTC, e.g. '2026-01-02T03:04:05Z'"
        )
    return instant.astimezone(UTC).strftime(_TIMESTAMP_FORMAT)


def _arrays_equal(a: np.ndarray, b: np.ndarray) -> bool:
    """Bit-level equality of two arrays: same dtype, shape and values (NaN equals NaN)."""
    a = np.asarray(a)
    b = np.asarray(b)
    if a.dtype != b.dtype or a.shape != b.shape:
        return False
    return np.ascontiguousarray(a).tobytes() == np.ascontiguousarray(b).tobytes()


@dataclass(frozen=True, eq=False)
class StoredRig:
    """A registered rig as the store keeps it.

    Attributes
    ----------
    id : str
        Content hash of the canonical definition (`service.identity`).
    label : str or None
        Free label of the first registration (not part of the identity).
    definition : dict
        The canonical rig JSON (view, grid, sensitivity, illuminations).
    created_at : str
        ISO 8601 UTC time of the first registration. Stores normalise it to the form of
        `utc_now`; ``""`` lets the store set it.
    H : (m, n) ndarray
        The system matrix, stored bit-exactly (dtype and values).

    Notes
    -----
    Equality compares arrays bit-exactly (dtype, shape, bytes).
    """

    id: str
    label: str | None
    definition: dict[str, Any]
    created_at: str
    H: np.ndarray

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, StoredRig):
            return NotImplemented
        return (
            self.id == other.id
            and self.label == other.label
            and self.definition == other.definition
            and self.created_at == other.created_at
            and _arrays_equal(self.H, other.H)
        )


@dataclass(frozen=True, eq=False)
class StoredEstimator:
    """A trained estimator as the store keeps it.

    Attributes
    ----------
    id : str
        Content hash of the rig id and the canonical training request.
    rig_id : str
        The rig it was trained for (must be stored).
    request : dict
        The canonical training request.
    metadata : dict
        JSON-able metadata from ``to_stored()`` (``kind``, ``method``, noise spec,
        ``summary``, ``angles_deg``, ...).
    created_at : str
        ISO 8601 UTC time of the first training (normalised; ``""`` lets the store set it).
    arrays : dict of str to ndarray
        The estimator's arrays from ``to_stored()`` (``W`` (n, m), ``b`` (n,),
        ``error_covariance`` (n, n), ...), each stored bit-exactly.

    Notes
    -----
    Equality compares arrays bit-exactly (dtype, shape, bytes).
    """

    id: str
    rig_id: str
    request: dict[str, Any]
    metadata: dict[str, Any]
    created_at: str
    arrays: Mapping[str, np.ndarray] = field(default_factory=dict)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, StoredEstimator):
            return NotImplemented
        return (
            self.id == other.id
            and self.rig_id == other.rig_id
            and self.request == other.request
            and self.metadata == other.metadata
            and self.created_at == other.created_at
            and set(self.arrays) == set(other.arrays)
            and all(_arrays_equal(self.arrays[k], other.arrays[k]) for k in self.arrays)
        )


@dataclass(frozen=True)
class StoredObject:
    """A stored capture as the store keeps its row (its pixels are chunked arrays).

    Attributes
    ----------
    id : str
        Content hash of the estimator id and the normalised stack (`service.identity`).
    estimator_id : str
        The estimator that looks at it (must be stored; it cannot be deleted while the
        object exists).
    rig_id : str
        The estimator's rig.
    label : str or None
        Free label of the first upload (not part of the identity).
    location : str
        Where its Zarr group lives, relative to the chunk root
        (`service.storage.chunks.ChunkStore`); unique per upload.
    metadata : dict
        JSON-able description: ``width``, ``height``, ``channels``, ``m``, ``dtype``,
        ``levels``, ``tile_size``, what the upload held (dark, white), ...
    checksums : mapping of str to str
        SHA-256 (hex) of every key of the Zarr group (metadata documents and chunks),
        verified on every read. `Store.list_objects` leaves it empty.
    created_at : str
        ISO 8601 UTC time of the first upload (normalised; ``""`` lets the store set it).
    """

    id: str
    estimator_id: str
    rig_id: str
    label: str | None
    location: str
    metadata: dict[str, Any]
    checksums: Mapping[str, str]
    created_at: str


class StorageError(Exception):
    """Base class of every error a store raises."""


class NotFoundError(StorageError):
    """No stored object of this kind has this id.

    Parameters
    ----------
    kind : str
        ``"rig"`` or ``"estimator"``.
    id : str
        The id that was asked for.
    """

    def __init__(self, kind: str, id: str) -> None:
        self.kind = kind
        self.id = id
        super().__init__(f"no {kind} with id {id!r} is stored")


class HasEstimatorsError(StorageError):
    """A rig cannot be deleted because estimators still refer to it.

    Parameters
    ----------
    rig_id : str
        The rig.
    count : int
        How many estimators it still has.
    """

    def __init__(self, rig_id: str, count: int) -> None:
        self.rig_id = rig_id
        self.count = count
        super().__init__(
            f"rig {rig_id!r} still has {count} estimator(s); delete them first or delete "
            "the rig with cascade"
        )


class HasObjectsError(StorageError):
    """An estimator (or a rig's estimators) cannot be deleted: stored objects use it.

    Parameters
    ----------
    kind : str
        ``"rig"`` or ``"estimator"``.
    id : str
        The rig or estimator.
    count : int
        How many objects use it.
    """

    def __init__(self, kind: str, id: str, count: int) -> None:
        self.kind = kind
        self.id = id
        self.count = count
        whose = "its estimators are" if kind == "rig" else "it is"
        super().__init__(
            f"{kind} {id!r} cannot be deleted: {whose} used by {count} stored object(s); "
            "delete them first (DELETE /v1/objects/{object_id})"
        )


class IntegrityError(StorageError):
    """A stored array does not match its recorded SHA-256 or cannot be decoded.

    Parameters
    ----------
    kind : str
        ``"rig"`` or ``"estimator"``.
    id : str
        The object that owns the array.
    array_name : str
        The array (``"H"``, ``"W"``, ...).
    reason : str, optional
        What exactly failed.
    what : str, optional
        What the damaged part is: ``"array"`` (default) or, for a JSON column such as
        ``"metadata"``, ``"JSON field"``.
    """

    def __init__(
        self, kind: str, id: str, array_name: str, reason: str = "", what: str = "array"
    ) -> None:
        self.kind = kind
        self.id = id
        self.array_name = array_name
        message = (
            f"stored {what} {array_name!r} of {kind} {id!r} is corrupted"
            + (f": {reason}" if reason else "")
            + "; it was not used. Restore the database from a backup or re-register the object"
        )
        super().__init__(message)


class SchemaVersionError(StorageError):
    """The database has a schema this program does not know (written by a newer version).

    Parameters
    ----------
    location : str
        The database.
    found : int
        Its schema version.
    supported : int
        The newest schema version this program supports.
    """

    def __init__(self, location: str, found: int, supported: int) -> None:
        self.location = location
        self.found = found
        self.supported = supported
        super().__init__(
            f"database {location} has schema version {found} but this program supports up "
            f"to version {supported}; run a newer version of the service (it was written by "
            "one), or use another data directory"
        )


class StorageUnavailableError(StorageError):
    """The store is closed, busy beyond its timeout, or cannot be reached (retry later)."""


@runtime_checkable
class Store(Protocol):
    """The storage interface of the service (thread-safe; every write is one transaction).

    ``put_*`` are idempotent by id and race-safe: of several concurrent puts of one id,
    exactly one returns ``created=True`` and all return the same stored value (the first
    write wins; its ``label`` and ``created_at`` are kept). ``list_*`` order by
    ``created_at`` then ``id`` and return ``(page, total)``. Every array returned by
    ``get_*``/``list_*`` was verified against its SHA-256 and is read-only.
    """

    def put_rig(self, rig: StoredRig) -> tuple[StoredRig, bool]:
        """Store ``rig`` unless its id is stored; return ``(stored rig, created)``."""
        ...

    def get_rig(self, rig_id: str) -> StoredRig:
        """Return the rig; `NotFoundError` if absent, `IntegrityError` if corrupted."""
        ...

    def list_rigs(self, limit: int, offset: int) -> tuple[list[StoredRig], int]:
        """Return one page of rigs (with ``H``) and the total number of rigs."""
        ...

    def delete_rig(self, rig_id: str, cascade: bool) -> None:
        """Delete the rig (and its estimators if ``cascade``); `HasEstimatorsError` else,
        `HasObjectsError` while objects use one of its estimators."""
        ...

    def put_estimator(self, est: StoredEstimator) -> tuple[StoredEstimator, bool]:
        """Store ``est`` unless its id is stored; `NotFoundError` if its rig is absent."""
        ...

    def get_estimator(self, estimator_id: str) -> StoredEstimator:
        """Return the estimator with verified arrays; `NotFoundError`, `IntegrityError`."""
        ...

    def list_estimators(
        self, rig_id: str, limit: int, offset: int
    ) -> tuple[list[StoredEstimator], int]:
        """Return one page of the rig's estimators and their total; `NotFoundError` if no rig."""
        ...

    def delete_estimator(self, estimator_id: str) -> None:
        """Delete the estimator; `NotFoundError` if absent, `HasObjectsError` if in use."""
        ...

    def put_object(self, obj: StoredObject) -> tuple[StoredObject, bool]:
        """Store the row of ``obj`` unless its id is stored; `NotFoundError` if its
        estimator is absent. The caller writes the chunks first (the row makes it visible)
        and removes its own chunks when ``created`` is False."""
        ...

    def get_object(self, object_id: str) -> StoredObject:
        """Return the object's row with its checksums; `NotFoundError` if absent."""
        ...

    def update_object(
        self,
        object_id: str,
        expected: Mapping[str, Any],
        metadata: Mapping[str, Any],
        checksums: Mapping[str, str],
    ) -> bool:
        """Replace the row's metadata and checksums if its metadata is still ``expected``
        (the levels of its pyramid built after the upload); whether it was changed."""
        ...

    def list_objects(self, limit: int, offset: int) -> tuple[list[StoredObject], int]:
        """Return one page of objects (checksums left empty) and the total."""
        ...

    def delete_object(self, object_id: str) -> StoredObject:
        """Delete the row and return it (the caller removes its chunks); `NotFoundError`."""
        ...

    def deletions(self) -> int:
        """Return a counter that grows with every committed deletion, by any process.

        The in-memory caches of stored values (one per worker process) read it before
        they serve a cached value; when it has changed since they last looked, they drop
        what they hold, so a delete answered by one worker holds in all of them. It must
        be cheap (one small read); a store shared by several machines keeps it in the
        shared database (a row bumped in the deleting transaction).
        """
        ...

    def ping(self) -> None:
        """Check the store can serve requests; `StorageUnavailableError` if not."""
        ...

    def close(self) -> None:
        """Release every connection; later calls raise `StorageUnavailableError`."""
        ...
