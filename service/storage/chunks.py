"""Chunked arrays of stored objects: Zarr v3 groups under one root, every key checksummed.

An object's pixels (its normalised stack and the pyramid of its reduced levels) are too
large for database rows. They live as a Zarr v3 group per object under a chunk root that
is a local directory (default ``DATA_DIR/objects``) or any fsspec URL (``file://``,
``s3://``, ``memory://`` ...), so replicas can share it; the store row
(`service.storage.base.StoredObject`) points at the group and keeps the checksum (BLAKE3,
`digest_of`; SHA-256 in rows written before) of every key written (metadata documents and chunks).

- `ChunkStore(root)`: the root. ``write(location, arrays)`` writes one group and returns
  the checksums; ``open(location, checksums, owner)`` gives read-only Zarr arrays whose
  every read is verified against them (a mismatch, a missing chunk or an unexpected key
  raises `IntegrityError` naming the object and the key); ``delete(location)`` removes
  a group; ``locations()`` lists the groups under the root (for `sweep`).
- `chunk_digests(array, chunks)`: the checksum of every chunk as `write` stores it, on
  threads, so an upload hashes its pixels once (its id and its row's checksums);
  `chunk_grid`, `chunk_bytes`: the chunks and their bytes (Zarr v3, uncompressed: the
  chunks are written as those bytes, their documents by Zarr).
- `new_location(object_id)`: a location unique to one upload (``<id>-<token>``): two
  concurrent uploads of the same content never write into one group, and the one whose
  row is not stored deletes its own.

Visibility is the row's: a group is written completely before its row is stored, so a
crash mid-upload leaves at most a group no row points at (never a visible, partial
object); `ChunkStore.sweep` removes such orphans once they are older than a grace period.
Chunks are stored uncompressed (float photographs barely compress, and a relit tile must
be served in milliseconds).
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import os
import secrets
import time
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import blake3
import fsspec
import numpy as np
import zarr
from fsspec.implementations.local import LocalFileSystem
from zarr.abc.store import ByteRequest, Store
from zarr.core.buffer import Buffer, BufferPrototype
from zarr.storage import FsspecStore, LocalStore, WrapperStore

from service.storage.base import IntegrityError, StorageError

__all__ = ["ChunkStore", "chunk_bytes", "chunk_digests", "chunk_grid", "new_location"]

_LOCATION_CHARS = frozenset("0123456789abcdefghijklmnopqrstuvwxyz-")
_DELETE_ATTEMPTS = 10
"""Removals of one group raced by another process's before `ChunkStore.delete` gives up."""


def new_location(object_id: str) -> str:
    """A group location unique to one upload of ``object_id``."""
    return f"{object_id}-{secrets.token_hex(8)}"


def _check_location(location: str) -> str:
    if not location or not set(location) <= _LOCATION_CHARS:
        raise StorageError(f"object location {location!r} is not one this store writes")
    return location


#: The prefix of a BLAKE3 checksum; a bare 64-digit one is a SHA-256 (rows of before).
BLAKE3_PREFIX = "blake3:"


def digest_of(data: Any) -> str:
    """The checksum of a key's bytes: BLAKE3 (SIMD, ten times SHA-256's rate on a core
    without SHA instructions), as ``blake3:`` and 64 hex digits."""
    return BLAKE3_PREFIX + blake3.blake3(memoryview(data).cast("B")).hexdigest()


def _matches(data: Any, expected: str) -> bool:
    """Whether bytes have a recorded checksum (BLAKE3, or SHA-256 for rows of before)."""
    if expected.startswith(BLAKE3_PREFIX):
        return digest_of(data) == expected
    return hashlib.sha256(data).hexdigest() == expected


class _ChecksummedStore(WrapperStore[Store]):
    """A Zarr store that records the checksum of every key written, or verifies every read.

    Writing: ``checksums`` is filled. Reading (``verify=True``): a key present in
    ``checksums`` must be present with the same digest; a key absent from it must be
    absent (Zarr asks for optional documents such as ``.zattrs``).
    """

    def __init__(self, store: Store, checksums: dict[str, str], owner: str, verify: bool) -> None:
        super().__init__(store)
        self._checksums = checksums
        self._owner = owner
        self._verify = verify

    def with_read_only(self, read_only: bool = False) -> _ChecksummedStore:
        return _ChecksummedStore(
            self._store.with_read_only(read_only), self._checksums, self._owner, self._verify
        )

    async def set(self, key: str, value: Buffer) -> None:
        # on a thread: Zarr writes documents concurrently, and hashing releases the GIL
        digest = await asyncio.to_thread(digest_of, value.as_numpy_array())
        self._checksums[key] = digest
        await self._store.set(key, value)

    async def get(
        self, key: str, prototype: BufferPrototype, byte_range: ByteRequest | None = None
    ) -> Buffer | None:
        if self._verify and byte_range is not None:
            raise IntegrityError("object", self._owner, key, "partial reads are not verifiable")
        value = await self._store.get(key, prototype, byte_range)
        if self._verify:
            expected = self._checksums.get(key)
            if value is None:
                if expected is not None:
                    raise IntegrityError("object", self._owner, key, "the chunk is missing")
                return None
            if expected is None:
                raise IntegrityError(
                    "object", self._owner, key, "a key that was never written is present"
                )
            if not _matches(value.as_numpy_array(), expected):
                kind = "BLAKE3" if expected.startswith(BLAKE3_PREFIX) else "SHA-256"
                raise IntegrityError(
                    "object", self._owner, key, f"its {kind} checksum does not match the stored one"
                )
        return value


class ChunkStore:
    """The chunk root: a local directory or an fsspec URL.

    Parameters
    ----------
    root : str or path-like
        A directory (created if missing) or an fsspec URL such as ``s3://bucket/objects``.
    """

    def __init__(self, root: str | os.PathLike[str]) -> None:
        text = os.fspath(root)
        try:
            fs, path = fsspec.core.url_to_fs(text)
        except (ImportError, ValueError) as exc:
            raise StorageError(
                f"object chunk location {text!r} cannot be opened ({exc}); expected a "
                "directory or an fsspec URL whose file system is installed"
            ) from exc
        self._fs = fs
        self._local = isinstance(fs, LocalFileSystem)
        self._path = str(Path(path).resolve()) if self._local else path.rstrip("/")
        self._url = self._path if self._local else text.rstrip("/")
        try:
            fs.makedirs(self._path, exist_ok=True)
        except OSError as exc:
            raise StorageError(f"cannot create the object chunk location {text!r}: {exc}") from exc

    @property
    def root(self) -> str:
        """The root as a directory path or URL."""
        return self._url

    def __repr__(self) -> str:
        return f"ChunkStore({self._url!r})"

    def _base(self, location: str, read_only: bool) -> Store:
        _check_location(location)
        if self._local:
            return LocalStore(os.path.join(self._path, location), read_only=read_only)
        return FsspecStore.from_url(f"{self._url}/{location}", read_only=read_only)

    def write(
        self,
        location: str,
        arrays: Iterable[tuple[str, np.ndarray, tuple[int, ...]]],
        attributes: Mapping[str, Any] | Callable[[], Mapping[str, Any]] | None = None,
        digests: Mapping[str, list[str]] | None = None,
    ) -> dict[str, str]:
        """Write one group of arrays and return the checksum of every key written.

        Parameters
        ----------
        location : str
            From `new_location` (must not exist yet).
        arrays : iterable of (name, array, chunks)
            Each array with its chunk shape; consumed one at a time, so a generator can
            produce levels of a pyramid as they are written.
        attributes : mapping or callable, optional
            JSON attributes of the group (for readers of the raw Zarr group); a callable
            is asked for them once the arrays are written.
        digests : mapping of str to list of str, optional
            Array name -> `chunk_digests` of that array (hashed before, e.g. for an
            object's id): its chunks are not hashed again.

        Returns
        -------
        dict of str to str
            Key -> checksum (`digest_of`), for `open`.
        """
        checksums: dict[str, str] = {}
        store = _ChecksummedStore(self._base(location, False), checksums, location, False)
        known = attributes if isinstance(attributes, Mapping) else None
        group = zarr.open_group(store=store, mode="w-", attributes=dict(known or {}))
        _write_arrays(group, arrays, self._putter(location), checksums, digests or {})
        if callable(attributes):
            group.attrs.update(attributes())  # rewrites the group document (checksummed)
        return checksums

    def add(
        self, location: str, arrays: Iterable[tuple[str, np.ndarray, tuple[int, ...]]]
    ) -> dict[str, str]:
        """Write more arrays into a written group; the checksum of every key written.

        Readers verify against the row's checksums, so arrays added here stay invisible
        until their checksums are stored with the row (`Store.update_object`).
        """
        checksums: dict[str, str] = {}
        store = _ChecksummedStore(self._base(location, False), checksums, location, False)
        group = zarr.open_group(store=store, mode="r+")
        _write_arrays(group, arrays, self._putter(location), checksums, {})
        return checksums

    def _putter(self, location: str) -> Callable[[str, np.ndarray], None]:
        """Write the bytes of one key of a group (a chunk: `chunk_bytes`)."""
        root = f"{self._path}/{_check_location(location)}"
        if not self._local:
            return lambda key, data: self._fs.pipe_file(f"{root}/{key}", data.tobytes())

        def put(key: str, data: np.ndarray) -> None:
            path = os.path.join(root, key)
            os.makedirs(os.path.dirname(path), exist_ok=True)
            with open(path, "wb") as file:
                file.write(memoryview(data).cast("B"))

        return put

    def remove_array(self, location: str, name: str) -> None:
        """Remove one array of a group (one its row never named); nothing if absent."""
        if not name or not set(name) <= _LOCATION_CHARS | {"_"}:
            raise StorageError(f"array name {name!r} is not one this store writes")
        path = f"{self._path}/{_check_location(location)}/{name}"
        with contextlib.suppress(FileNotFoundError):
            self._fs.rm(path, recursive=True)

    def open(self, location: str, checksums: Mapping[str, str], owner: str) -> zarr.Group:
        """Open a group read-only; every key read is verified against ``checksums``.

        Parameters
        ----------
        location : str
            The group's location.
        checksums : mapping of str to str
            From `write` (kept in the store row).
        owner : str
            The object id, named by `IntegrityError`.

        Raises
        ------
        IntegrityError
            If a document read does not match (reads of chunks raise it when they happen).
        """
        store = _ChecksummedStore(self._base(location, True), dict(checksums), owner, True)
        try:
            return zarr.open_group(store=store, mode="r")
        except IntegrityError:
            raise
        except (FileNotFoundError, KeyError, ValueError) as exc:
            raise IntegrityError("object", owner, "zarr.json", f"cannot be opened ({exc})") from exc

    def delete(self, location: str) -> bool:
        """Remove a group and every chunk in it (nothing if it does not exist).

        Another process may remove the same group at the same time (every worker of a
        service sweeps the same orphans at start-up): what it removed first is not an
        error, and the group is gone when this returns. Returns whether this call
        finished removing it (False when it was not there or another process finished).
        """
        path = f"{self._path}/{_check_location(location)}"
        for _ in range(_DELETE_ATTEMPTS):
            if not self._fs.exists(path):
                return False
            try:
                self._fs.rm(path, recursive=True)
            except FileNotFoundError:
                continue  # a file listed for removal was removed by someone else
            return True
        raise StorageError(f"object group {location} could not be removed: it keeps changing")

    def locations(self) -> list[str]:
        """The groups under the root."""
        try:
            entries = self._fs.ls(self._path, detail=False)
        except FileNotFoundError:
            return []
        return sorted(os.path.basename(str(entry).rstrip("/")) for entry in entries)

    def sweep(self, referenced: set[str], older_than_s: float = 3600.0) -> list[str]:
        """Delete groups no row points at (left by a crash mid-upload) older than a grace.

        Parameters
        ----------
        referenced : set of str
            The locations of every stored object.
        older_than_s : float
            Groups modified more recently may belong to an upload still running.

        Returns
        -------
        list of str
            The locations deleted.
        """
        now = time.time()
        removed = []
        for location in self.locations():
            if location in referenced or not set(location) <= _LOCATION_CHARS:
                continue
            try:
                info = self._fs.info(f"{self._path}/{location}/zarr.json")
                modified = float(info.get("mtime") or info.get("created") or 0.0)
            except (FileNotFoundError, OSError):
                modified = 0.0  # no group document: never completed
            if hasattr(modified, "timestamp"):
                modified = modified.timestamp()
            if now - modified >= older_than_s and self.delete(location):
                removed.append(location)  # unless another worker's sweep was first
        return removed


def chunk_grid(shape: tuple[int, ...], chunks: tuple[int, ...]) -> list[tuple[int, ...]]:
    """The chunk indices of an array, row-major (Zarr's regular grid)."""
    counts = [-(-size // chunk) for size, chunk in zip(shape, chunks, strict=True)]
    return [tuple(int(i) for i in index) for index in np.ndindex(*counts)]


def chunk_bytes(
    array: np.ndarray,
    chunks: tuple[int, ...],
    index: tuple[int, ...],
    dtype: np.dtype[Any] | None = None,
) -> np.ndarray:
    """The bytes Zarr stores for one chunk of an uncompressed array (as ``dtype``).

    A whole chunk, C order, little-endian; an edge chunk is padded with the fill value 0
    (Zarr v3's ``bytes`` codec on a regular grid: the file of the chunk ``index`` of array
    ``name`` is ``name/c/i/j/...``).
    """
    target = np.dtype(dtype or array.dtype).newbyteorder("<")
    region = tuple(
        slice(i * chunk, min((i + 1) * chunk, size))
        for i, chunk, size in zip(index, chunks, array.shape, strict=True)
    )
    part = array[region]
    if part.shape == tuple(chunks):
        return np.ascontiguousarray(part, dtype=target)
    block = np.zeros(chunks, dtype=target)
    block[tuple(slice(0, n) for n in part.shape)] = part
    return block


def _workers() -> int:
    return max(1, min(4, os.cpu_count() or 1))


def chunk_digests(
    array: np.ndarray, chunks: tuple[int, ...], dtype: np.dtype[Any] | None = None
) -> list[str]:
    """The checksum (`digest_of`) of every chunk of ``array`` as `ChunkStore.write` stores it (as
    ``dtype``), in `chunk_grid` order, on threads (hashing and NumPy's copies release
    the GIL): what an upload hashes once for its id and for its row's checksums."""
    grid = chunk_grid(array.shape, chunks)

    def digest(index: tuple[int, ...]) -> str:
        return digest_of(chunk_bytes(array, chunks, index, dtype))

    with ThreadPoolExecutor(_workers(), thread_name_prefix="chunk-hash") as pool:
        return list(pool.map(digest, grid))


def _chunk_key(name: str, index: tuple[int, ...]) -> str:
    return "/".join((name, "c", *(str(i) for i in index)))


def _write_arrays(
    group: zarr.Group,
    arrays: Iterable[tuple[str, np.ndarray, tuple[int, ...]]],
    put: Callable[[str, np.ndarray], None],
    checksums: dict[str, str],
    digests: Mapping[str, list[str]],
) -> None:
    """Create each array's document through Zarr, then write its chunks' bytes with
    ``put`` on threads; a chunk's checksum is taken from ``digests`` (computed from the
    same bytes, `chunk_digests`) or computed."""
    for name, array, chunks in arrays:
        group.create_array(
            name,
            shape=array.shape,
            dtype=array.dtype,
            chunks=chunks,
            compressors=None,
            fill_value=0,
            config={"write_empty_chunks": True},
        )
        checksums.update(_write_chunks(name, array, chunks, put, digests.get(name)))


def _write_chunks(
    name: str,
    array: np.ndarray,
    chunks: tuple[int, ...],
    put: Callable[[str, np.ndarray], None],
    known: list[str] | None,
) -> list[tuple[str, str]]:
    """Write every chunk of one array on threads; (key, checksum) of each."""
    grid = chunk_grid(array.shape, chunks)
    if known is not None and len(known) != len(grid):
        raise StorageError(f"{len(known)} digests for the {len(grid)} chunks of {name}")

    def write(position: int) -> tuple[str, str]:
        data = chunk_bytes(array, chunks, grid[position])
        key = _chunk_key(name, grid[position])
        put(key, data)
        return key, known[position] if known is not None else digest_of(data)

    with ThreadPoolExecutor(_workers(), thread_name_prefix="chunk-write") as pool:
        return list(pool.map(write, range(len(grid))))
