"""The embedded store: SQLite in the data directory.

- `SQLiteStore(path, ...)`: the `Store` on one SQLite file (usually ``DATA_DIR/brdf.sqlite3``).
- `SCHEMA_VERSION`, `MIGRATIONS`: the schema and how each version is reached.

How it keeps its promises:

- WAL journal (readers never block the writer), ``foreign_keys`` on, a busy timeout, and
  ``BEGIN IMMEDIATE`` for every write so that a write takes the lock before it reads:
  each write is one transaction, so a crash mid-write leaves nothing half visible.
- ``put_*`` run ``INSERT ... ON CONFLICT(id) DO NOTHING`` and then read the row back in the
  same transaction: of concurrent puts of one id (threads or processes) exactly one
  creates it and all return the same stored value.
- Arrays are ``.npy`` bytes with their SHA-256 (`service.storage.codec`), verified on
  every load; a mismatch raises `IntegrityError` naming the object and the array.
- Reads run in a deferred transaction: a row and its arrays come from one snapshot.
- Thread-safe through a small pool of connections (FastAPI runs sync endpoints in a
  thread pool); a connection is used by one thread at a time.
- The schema version is ``PRAGMA user_version``; `MIGRATIONS` lists the statements that
  lead from each version to the next and run in one transaction at open. A database
  from a newer schema is refused with `SchemaVersionError`.
"""

from __future__ import annotations

import os
import sqlite3
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

import numpy as np

from service.storage.base import (
    HasEstimatorsError,
    HasObjectsError,
    IntegrityError,
    NotFoundError,
    SchemaVersionError,
    StorageError,
    StorageUnavailableError,
    StoredEstimator,
    StoredObject,
    StoredRig,
    normalize_timestamp,
)
from service.storage.codec import EncodedArray, decode_array, encode_array
from service.storage.rows import check_id, check_page, dump_json, frozen_copy, load_json

__all__ = ["MIGRATIONS", "SCHEMA_VERSION", "SQLiteStore"]

MIGRATIONS: tuple[tuple[str, ...], ...] = (
    # version 0 -> 1: the initial schema.
    (
        """
        CREATE TABLE rigs (
            id TEXT PRIMARY KEY NOT NULL,
            label TEXT,
            definition TEXT NOT NULL,
            created_at TEXT NOT NULL
        )
        """,
        "CREATE INDEX rigs_by_created ON rigs (created_at, id)",
        """
        CREATE TABLE rig_arrays (
            rig_id TEXT NOT NULL REFERENCES rigs (id) ON DELETE CASCADE,
            name TEXT NOT NULL,
            npy BLOB NOT NULL,
            sha256 TEXT NOT NULL CHECK (length(sha256) = 64),
            PRIMARY KEY (rig_id, name)
        )
        """,
        """
        CREATE TABLE estimators (
            id TEXT PRIMARY KEY NOT NULL,
            rig_id TEXT NOT NULL REFERENCES rigs (id) ON DELETE RESTRICT,
            request TEXT NOT NULL,
            metadata TEXT NOT NULL,
            created_at TEXT NOT NULL
        )
        """,
        "CREATE INDEX estimators_by_rig ON estimators (rig_id, created_at, id)",
        """
        CREATE TABLE estimator_arrays (
            estimator_id TEXT NOT NULL REFERENCES estimators (id) ON DELETE CASCADE,
            name TEXT NOT NULL,
            npy BLOB NOT NULL,
            sha256 TEXT NOT NULL CHECK (length(sha256) = 64),
            PRIMARY KEY (estimator_id, name)
        )
        """,
    ),
    # version 1 -> 2: stored objects (captures). Their pixels are chunked arrays outside
    # the database; the row points at them and holds every chunk's SHA-256.
    (
        """
        CREATE TABLE objects (
            id TEXT PRIMARY KEY NOT NULL,
            estimator_id TEXT NOT NULL REFERENCES estimators (id) ON DELETE RESTRICT,
            rig_id TEXT NOT NULL,
            label TEXT,
            location TEXT NOT NULL,
            metadata TEXT NOT NULL,
            checksums TEXT NOT NULL,
            created_at TEXT NOT NULL
        )
        """,
        "CREATE INDEX objects_by_created ON objects (created_at, id)",
        "CREATE INDEX objects_by_estimator ON objects (estimator_id)",
    ),
    # version 2 -> 3: a counter of deletions, bumped by triggers in the deleting
    # transaction itself, so that every process (uvicorn worker) sees a delete before it
    # serves a cached copy (Store.deletions).
    (
        """
        CREATE TABLE deletions (
            id INTEGER PRIMARY KEY CHECK (id = 1),
            count INTEGER NOT NULL
        )
        """,
        "INSERT INTO deletions (id, count) VALUES (1, 0)",
        *(
            f"""
            CREATE TRIGGER {table}_deleted AFTER DELETE ON {table}
            BEGIN UPDATE deletions SET count = count + 1 WHERE id = 1; END
            """
            for table in ("rigs", "estimators", "objects")
        ),
    ),
)
"""``MIGRATIONS[k]`` holds the statements that migrate schema version ``k`` to ``k + 1``."""

SCHEMA_VERSION = len(MIGRATIONS)
"""The schema version this program writes."""

_SYNCHRONOUS_MODES = ("OFF", "NORMAL", "FULL", "EXTRA")
# Owner kind -> (array table, owner column); table names never come from input.
_ARRAY_TABLES = {"rig": ("rig_arrays", "rig_id"), "estimator": ("estimator_arrays", "estimator_id")}


class _ConnectionPool:
    """A bounded pool of SQLite connections, each used by one thread at a time."""

    def __init__(
        self, factory: Callable[[], sqlite3.Connection], max_size: int, wait_s: float, where: str
    ) -> None:
        self._factory = factory
        self._max_size = max_size
        self._wait_s = wait_s
        self._where = where
        self._idle: list[sqlite3.Connection] = []
        self._size = 0
        self._closed = False
        self._pid = os.getpid()
        self._cond = threading.Condition()

    def _forget_after_fork(self) -> None:
        # Connections inherited through fork() belong to the parent: never use or close them.
        if os.getpid() != self._pid:
            self._pid = os.getpid()
            self._idle = []
            self._size = 0

    def _acquire(self) -> sqlite3.Connection:
        deadline = time.monotonic() + self._wait_s
        with self._cond:
            self._forget_after_fork()
            while True:
                if self._closed:
                    raise StorageUnavailableError(f"the store at {self._where} is closed")
                if self._idle:
                    return self._idle.pop()
                if self._size < self._max_size:
                    self._size += 1
                    break
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise StorageUnavailableError(
                        f"no database connection to {self._where} became free within "
                        f"{self._wait_s:g} s ({self._max_size} in use); retry later"
                    )
                self._cond.wait(remaining)
        try:
            return self._factory()
        except BaseException:
            with self._cond:
                self._size -= 1
                self._cond.notify()
            raise

    def _release(self, conn: sqlite3.Connection) -> None:
        try:
            healthy = not conn.in_transaction
        except sqlite3.Error:
            healthy = False
        with self._cond:
            if self._closed or not healthy or os.getpid() != self._pid:
                self._size = max(self._size - 1, 0)
                self._close_quietly(conn)
            else:
                self._idle.append(conn)
            self._cond.notify()

    @staticmethod
    def _close_quietly(conn: sqlite3.Connection) -> None:
        with suppress(sqlite3.Error):
            conn.close()

    @contextmanager
    def connection(self) -> Iterator[sqlite3.Connection]:
        conn = self._acquire()
        try:
            yield conn
        finally:
            self._release(conn)

    def close(self) -> None:
        with self._cond:
            self._closed = True
            idle, self._idle = self._idle, []
            self._size -= len(idle)
            self._cond.notify_all()
        for conn in idle:
            self._close_quietly(conn)


def _is_busy(exc: sqlite3.OperationalError) -> bool:
    text = str(exc)
    return "locked" in text or "busy" in text


class SQLiteStore:
    """The `Store` on one SQLite database file.

    Parameters
    ----------
    path : str or path-like
        The database file; its directory is created if missing.
    busy_timeout_s : float, optional
        How long a statement waits for a lock held by another connection or process, and
        how long a caller waits for a free pooled connection, before
        `StorageUnavailableError`.
    pool_size : int, optional
        Most connections open at once (reads run in parallel; writes take turns).
    synchronous : {"FULL", "NORMAL", "EXTRA", "OFF"}, optional
        SQLite's ``synchronous`` pragma. ``FULL`` (default) makes each commit durable
        across power loss; ``NORMAL`` keeps the database consistent but may lose the last
        commits on power loss.

    Raises
    ------
    SchemaVersionError
        If the database was written by a newer schema than `SCHEMA_VERSION`.
    StorageUnavailableError
        If the database cannot be opened.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        busy_timeout_s: float = 10.0,
        pool_size: int = 8,
        synchronous: str = "FULL",
    ) -> None:
        if not busy_timeout_s > 0:
            raise ValueError(f"busy_timeout_s must be positive, got {busy_timeout_s!r}")
        if isinstance(pool_size, bool) or not isinstance(pool_size, int) or pool_size < 1:
            raise ValueError(f"pool_size must be an integer >= 1, got {pool_size!r}")
        if str(synchronous).upper() not in _SYNCHRONOUS_MODES:
            raise ValueError(
                f"synchronous must be one of {_SYNCHRONOUS_MODES}, got {synchronous!r}"
            )
        self._path = Path(path)
        self._busy_timeout_s = float(busy_timeout_s)
        self._synchronous = str(synchronous).upper()
        try:
            self._path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StorageUnavailableError(
                f"cannot create the data directory {self._path.parent}: {exc}"
            ) from exc
        self._pool = _ConnectionPool(self._connect, pool_size, self._busy_timeout_s, str(path))
        try:
            self._migrate()
        except BaseException:
            self._pool.close()
            raise

    # -- connections, transactions, schema ------------------------------------------------

    @property
    def path(self) -> Path:
        """The database file."""
        return self._path

    def __repr__(self) -> str:
        return f"SQLiteStore({str(self._path)!r})"

    def __enter__(self) -> SQLiteStore:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def _connect(self) -> sqlite3.Connection:
        try:
            conn = sqlite3.connect(
                self._path,
                timeout=self._busy_timeout_s,
                isolation_level=None,  # transactions are explicit: BEGIN [IMMEDIATE] / COMMIT
                check_same_thread=False,  # the pool hands a connection to one thread at a time
            )
        except sqlite3.Error as exc:
            raise StorageUnavailableError(f"cannot open the database {self._path}: {exc}") from exc
        try:
            conn.execute(f"PRAGMA busy_timeout = {int(self._busy_timeout_s * 1000)}")
            mode = self._enable_wal(conn)
            if str(mode).lower() != "wal":
                raise StorageError(
                    f"the database {self._path} cannot use the WAL journal (got {mode!r}); "
                    "put the data directory on a local file system"
                )
            conn.execute("PRAGMA foreign_keys = ON")
            conn.execute(f"PRAGMA synchronous = {self._synchronous}")
        except sqlite3.Error as exc:
            conn.close()
            raise self._translate(exc) from exc
        except BaseException:
            conn.close()
            raise
        return conn

    def _enable_wal(self, conn: sqlite3.Connection) -> str:
        # Switching a new database to WAL needs an exclusive lock and SQLite reports a
        # conflict at once instead of calling the busy handler: retry until the timeout.
        deadline = time.monotonic() + self._busy_timeout_s
        delay_s = 0.001
        while True:
            try:
                return str(conn.execute("PRAGMA journal_mode = WAL").fetchone()[0])
            except sqlite3.OperationalError as exc:
                if not _is_busy(exc) or time.monotonic() + delay_s > deadline:
                    raise
            time.sleep(delay_s)
            delay_s = min(2 * delay_s, 0.05)

    def _translate(self, exc: sqlite3.Error) -> StorageError:
        text = str(exc)
        if isinstance(exc, sqlite3.OperationalError) and _is_busy(exc):
            return StorageUnavailableError(
                f"the database {self._path} stayed locked for more than "
                f"{self._busy_timeout_s:g} s ({text}); retry later"
            )
        return StorageError(f"database error on {self._path}: {text}")

    @contextmanager
    def _session(self, write: bool) -> Iterator[sqlite3.Connection]:
        """One transaction on a pooled connection; rolled back on any exception.

        ``write=True`` starts it with ``BEGIN IMMEDIATE`` (takes the write lock first, so
        the reads inside see the state the write commits on top of).
        """
        with self._pool.connection() as conn:
            try:
                conn.execute("BEGIN IMMEDIATE" if write else "BEGIN")
                try:
                    yield conn
                except BaseException:
                    if conn.in_transaction:
                        conn.execute("ROLLBACK")
                    raise
                conn.execute("COMMIT")
            except sqlite3.Error as exc:
                raise self._translate(exc) from exc

    def _migrate(self) -> None:
        with self._pool.connection() as conn:
            try:
                found = conn.execute("PRAGMA user_version").fetchone()[0]
            except sqlite3.Error as exc:
                raise self._translate(exc) from exc
        self._check_version(found)
        if found == SCHEMA_VERSION:
            return
        with self._session(write=True) as conn:
            # Another process may have migrated between the check and the lock.
            found = conn.execute("PRAGMA user_version").fetchone()[0]
            self._check_version(found)
            for version in range(found, SCHEMA_VERSION):
                for statement in MIGRATIONS[version]:
                    conn.execute(statement)
            conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")

    def _check_version(self, found: int) -> None:
        if found > SCHEMA_VERSION:
            raise SchemaVersionError(str(self._path), found, SCHEMA_VERSION)

    # -- rows and arrays ------------------------------------------------------------------

    def _insert_arrays(
        self, conn: sqlite3.Connection, kind: str, owner_id: str, encoded: Sequence[EncodedArray]
    ) -> None:
        table, owner_column = _ARRAY_TABLES[kind]
        conn.executemany(
            f"INSERT INTO {table} ({owner_column}, name, npy, sha256) VALUES (?, ?, ?, ?)",
            [(owner_id, item.name, item.npy, item.sha256) for item in encoded],
        )

    def _read_arrays(
        self, conn: sqlite3.Connection, kind: str, owner_id: str
    ) -> dict[str, np.ndarray]:
        table, owner_column = _ARRAY_TABLES[kind]
        rows = conn.execute(
            f"SELECT name, npy, sha256 FROM {table} WHERE {owner_column} = ? ORDER BY name",
            (owner_id,),
        ).fetchall()
        return {name: decode_array(npy, sha, kind, owner_id, name) for name, npy, sha in rows}

    def _rig_from_row(self, conn: sqlite3.Connection, row: tuple[Any, ...]) -> StoredRig:
        rig_id, label, definition, created_at = row
        arrays = self._read_arrays(conn, "rig", rig_id)
        if "H" not in arrays:
            raise IntegrityError("rig", rig_id, "H", "the array is missing")
        return StoredRig(
            id=rig_id,
            label=label,
            definition=load_json(definition, "definition", "rig", rig_id),
            created_at=created_at,
            H=arrays["H"],
        )

    def _estimator_from_row(
        self, conn: sqlite3.Connection, row: tuple[Any, ...]
    ) -> StoredEstimator:
        estimator_id, rig_id, request, metadata, created_at = row
        return StoredEstimator(
            id=estimator_id,
            rig_id=rig_id,
            request=load_json(request, "request", "estimator", estimator_id),
            metadata=load_json(metadata, "metadata", "estimator", estimator_id),
            created_at=created_at,
            arrays=self._read_arrays(conn, "estimator", estimator_id),
        )

    def _read_rig(self, conn: sqlite3.Connection, rig_id: str) -> StoredRig:
        row = conn.execute(
            "SELECT id, label, definition, created_at FROM rigs WHERE id = ?", (rig_id,)
        ).fetchone()
        if row is None:
            raise NotFoundError("rig", rig_id)
        return self._rig_from_row(conn, row)

    def _read_estimator(self, conn: sqlite3.Connection, estimator_id: str) -> StoredEstimator:
        row = conn.execute(
            "SELECT id, rig_id, request, metadata, created_at FROM estimators WHERE id = ?",
            (estimator_id,),
        ).fetchone()
        if row is None:
            raise NotFoundError("estimator", estimator_id)
        return self._estimator_from_row(conn, row)

    @staticmethod
    def _require_rig(conn: sqlite3.Connection, rig_id: str) -> None:
        if conn.execute("SELECT 1 FROM rigs WHERE id = ?", (rig_id,)).fetchone() is None:
            raise NotFoundError("rig", rig_id)

    # -- the Store protocol ---------------------------------------------------------------

    def put_rig(self, rig: StoredRig) -> tuple[StoredRig, bool]:
        """Store ``rig`` unless its id is stored.

        Parameters
        ----------
        rig : StoredRig
            ``created_at`` is normalised (``""``: now); ``H`` is stored bit-exactly.

        Returns
        -------
        stored : StoredRig
            The row as stored (the first registration's label and time if it existed).
        created : bool
            True only for the call that inserted it.
        """
        rig_id = check_id(rig.id, "rig id")
        if rig.label is not None and not isinstance(rig.label, str):
            raise StorageError(f"label of rig {rig_id!r} must be a string or None")
        values = (
            rig_id,
            rig.label,
            dump_json(rig.definition, "definition", "rig", rig_id),
            normalize_timestamp(rig.created_at),
        )
        encoded = [encode_array("H", rig.H)]
        with self._session(write=True) as conn:
            cursor = conn.execute(
                "INSERT INTO rigs (id, label, definition, created_at) VALUES (?, ?, ?, ?) "
                "ON CONFLICT (id) DO NOTHING",
                values,
            )
            created = cursor.rowcount == 1
            if not created:
                return self._read_rig(conn, rig_id), False
            self._insert_arrays(conn, "rig", rig_id, encoded)
        # Just written: the row is what was given (no decoding of what was just encoded).
        stored = StoredRig(
            id=rig_id,
            label=rig.label,
            definition=load_json(values[2], "definition", "rig", rig_id),
            created_at=values[3],
            H=frozen_copy(rig.H),
        )
        return stored, True

    def get_rig(self, rig_id: str) -> StoredRig:
        """Return the stored rig (``H`` verified).

        Raises
        ------
        NotFoundError
            If no rig has this id.
        IntegrityError
            If ``H`` does not match its SHA-256.
        """
        with self._session(write=False) as conn:
            return self._read_rig(conn, rig_id)

    def list_rigs(self, limit: int, offset: int) -> tuple[list[StoredRig], int]:
        """Return rigs ``offset .. offset + limit - 1`` in (created_at, id) order, and the total.

        Parameters
        ----------
        limit, offset : int
            Non-negative page size and start.

        Returns
        -------
        page : list of StoredRig
            With ``H`` loaded and verified.
        total : int
            Number of stored rigs.
        """
        check_page(limit, offset)
        with self._session(write=False) as conn:
            total = conn.execute("SELECT count(*) FROM rigs").fetchone()[0]
            rows = conn.execute(
                "SELECT id, label, definition, created_at FROM rigs "
                "ORDER BY created_at, id LIMIT ? OFFSET ?",
                (int(limit), int(offset)),
            ).fetchall()
            return [self._rig_from_row(conn, row) for row in rows], total

    def delete_rig(self, rig_id: str, cascade: bool) -> None:
        """Delete a rig, and with ``cascade`` its estimators, in one transaction.

        Raises
        ------
        NotFoundError
            If no rig has this id.
        HasEstimatorsError
            If it has estimators and ``cascade`` is false (nothing is deleted).
        """
        with self._session(write=True) as conn:
            self._require_rig(conn, rig_id)
            count = conn.execute(
                "SELECT count(*) FROM estimators WHERE rig_id = ?", (rig_id,)
            ).fetchone()[0]
            if count and not cascade:
                raise HasEstimatorsError(rig_id, count)
            objects = conn.execute(
                "SELECT count(*) FROM objects WHERE rig_id = ?", (rig_id,)
            ).fetchone()[0]
            if objects:
                raise HasObjectsError("rig", rig_id, objects)
            conn.execute("DELETE FROM estimators WHERE rig_id = ?", (rig_id,))
            conn.execute("DELETE FROM rigs WHERE id = ?", (rig_id,))

    def put_estimator(self, est: StoredEstimator) -> tuple[StoredEstimator, bool]:
        """Store ``est`` unless its id is stored.

        Parameters
        ----------
        est : StoredEstimator
            Its rig must be stored; every array is stored bit-exactly.

        Returns
        -------
        stored : StoredEstimator
            The row as stored.
        created : bool
            True only for the call that inserted it.

        Raises
        ------
        NotFoundError
            If ``est.rig_id`` is not a stored rig.
        """
        estimator_id = check_id(est.id, "estimator id")
        rig_id = check_id(est.rig_id, "rig id")
        values = (
            estimator_id,
            rig_id,
            dump_json(est.request, "request", "estimator", estimator_id),
            dump_json(est.metadata, "metadata", "estimator", estimator_id),
            normalize_timestamp(est.created_at),
        )
        encoded = [encode_array(name, array) for name, array in est.arrays.items()]
        with self._session(write=True) as conn:
            self._require_rig(conn, rig_id)
            cursor = conn.execute(
                "INSERT INTO estimators (id, rig_id, request, metadata, created_at) "
                "VALUES (?, ?, ?, ?, ?) ON CONFLICT (id) DO NOTHING",
                values,
            )
            created = cursor.rowcount == 1
            if not created:
                return self._read_estimator(conn, estimator_id), False
            self._insert_arrays(conn, "estimator", estimator_id, encoded)
        # Just written: the row is what was given (no decoding of what was just encoded).
        stored = StoredEstimator(
            id=estimator_id,
            rig_id=rig_id,
            request=load_json(values[2], "request", "estimator", estimator_id),
            metadata=load_json(values[3], "metadata", "estimator", estimator_id),
            created_at=values[4],
            arrays={name: frozen_copy(array) for name, array in est.arrays.items()},
        )
        return stored, True

    def get_estimator(self, estimator_id: str) -> StoredEstimator:
        """Return the stored estimator (every array verified).

        Raises
        ------
        NotFoundError
            If no estimator has this id.
        IntegrityError
            If an array does not match its SHA-256 (names the estimator and the array).
        """
        with self._session(write=False) as conn:
            return self._read_estimator(conn, estimator_id)

    def list_estimators(
        self, rig_id: str, limit: int, offset: int
    ) -> tuple[list[StoredEstimator], int]:
        """Return one page of the rig's estimators in (created_at, id) order, and their total.

        Raises
        ------
        NotFoundError
            If no rig has this id.
        """
        check_page(limit, offset)
        with self._session(write=False) as conn:
            self._require_rig(conn, rig_id)
            total = conn.execute(
                "SELECT count(*) FROM estimators WHERE rig_id = ?", (rig_id,)
            ).fetchone()[0]
            rows = conn.execute(
                "SELECT id, rig_id, request, metadata, created_at FROM estimators "
                "WHERE rig_id = ? ORDER BY created_at, id LIMIT ? OFFSET ?",
                (rig_id, int(limit), int(offset)),
            ).fetchall()
            return [self._estimator_from_row(conn, row) for row in rows], total

    def delete_estimator(self, estimator_id: str) -> None:
        """Delete an estimator and its arrays.

        Raises
        ------
        NotFoundError
            If no estimator has this id.
        """
        with self._session(write=True) as conn:
            objects = conn.execute(
                "SELECT count(*) FROM objects WHERE estimator_id = ?", (estimator_id,)
            ).fetchone()[0]
            if objects:
                raise HasObjectsError("estimator", estimator_id, objects)
            cursor = conn.execute("DELETE FROM estimators WHERE id = ?", (estimator_id,))
            if cursor.rowcount == 0:
                raise NotFoundError("estimator", estimator_id)

    # -- objects (rows only: their chunks live outside the database) ----------------------

    _OBJECT_COLUMNS = "id, estimator_id, rig_id, label, location, metadata, created_at"

    def _object_from_row(
        self, conn: sqlite3.Connection, row: tuple[Any, ...], with_checksums: bool
    ) -> StoredObject:
        object_id, estimator_id, rig_id, label, location, metadata, created_at = row
        checksums: dict[str, Any] = {}
        if with_checksums:
            text = conn.execute(
                "SELECT checksums FROM objects WHERE id = ?", (object_id,)
            ).fetchone()[0]
            checksums = load_json(text, "checksums", "object", object_id)
        return StoredObject(
            id=object_id,
            estimator_id=estimator_id,
            rig_id=rig_id,
            label=label,
            location=location,
            metadata=load_json(metadata, "metadata", "object", object_id),
            checksums=checksums,
            created_at=created_at,
        )

    def _read_object(self, conn: sqlite3.Connection, object_id: str) -> StoredObject:
        row = conn.execute(
            f"SELECT {self._OBJECT_COLUMNS} FROM objects WHERE id = ?", (object_id,)
        ).fetchone()
        if row is None:
            raise NotFoundError("object", object_id)
        return self._object_from_row(conn, row, with_checksums=True)

    def put_object(self, obj: StoredObject) -> tuple[StoredObject, bool]:
        """Store an object's row unless its id is stored.

        Parameters
        ----------
        obj : StoredObject
            Its estimator must be stored; its chunks must already be written.

        Returns
        -------
        stored : StoredObject
            The row as stored (the first upload's label, location and time if it existed).
        created : bool
            True only for the call that inserted it.

        Raises
        ------
        NotFoundError
            If ``obj.estimator_id`` is not a stored estimator.
        """
        object_id = check_id(obj.id, "object id")
        estimator_id = check_id(obj.estimator_id, "estimator id")
        if obj.label is not None and not isinstance(obj.label, str):
            raise StorageError(f"label of object {object_id!r} must be a string or None")
        values = (
            object_id,
            estimator_id,
            check_id(obj.rig_id, "rig id"),
            obj.label,
            check_id(obj.location, "object location"),
            dump_json(obj.metadata, "metadata", "object", object_id),
            dump_json(obj.checksums, "checksums", "object", object_id),
            normalize_timestamp(obj.created_at),
        )
        with self._session(write=True) as conn:
            if (
                conn.execute("SELECT 1 FROM estimators WHERE id = ?", (estimator_id,)).fetchone()
                is None
            ):
                raise NotFoundError("estimator", estimator_id)
            cursor = conn.execute(
                "INSERT INTO objects (id, estimator_id, rig_id, label, location, metadata, "
                "checksums, created_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?) "
                "ON CONFLICT (id) DO NOTHING",
                values,
            )
            created = cursor.rowcount == 1
            stored = self._read_object(conn, object_id)
        return stored, created

    def get_object(self, object_id: str) -> StoredObject:
        """Return the object's row with its checksums.

        Raises
        ------
        NotFoundError
            If no object has this id.
        """
        with self._session(write=False) as conn:
            return self._read_object(conn, object_id)

    def list_objects(self, limit: int, offset: int) -> tuple[list[StoredObject], int]:
        """Return objects ``offset .. offset + limit - 1`` in (created_at, id) order (their
        checksums left empty), and the total."""
        check_page(limit, offset)
        with self._session(write=False) as conn:
            total = conn.execute("SELECT count(*) FROM objects").fetchone()[0]
            rows = conn.execute(
                f"SELECT {self._OBJECT_COLUMNS} FROM objects "
                "ORDER BY created_at, id LIMIT ? OFFSET ?",
                (int(limit), int(offset)),
            ).fetchall()
            return [self._object_from_row(conn, row, with_checksums=False) for row in rows], total

    def delete_object(self, object_id: str) -> StoredObject:
        """Delete an object's row and return it (its chunks are the caller's to remove).

        Raises
        ------
        NotFoundError
            If no object has this id.
        """
        with self._session(write=True) as conn:
            stored = self._read_object(conn, object_id)
            conn.execute("DELETE FROM objects WHERE id = ?", (object_id,))
        return stored

    def deletions(self) -> int:
        """Return the number of deletions ever committed to this database, by any process.

        One indexed read of one row: cheap enough for every request, which is how the
        caches of every worker learn that a stored value they hold was deleted.
        """
        with self._pool.connection() as conn:
            try:
                row = conn.execute("SELECT count FROM deletions WHERE id = 1").fetchone()
            except sqlite3.Error as exc:
                raise self._translate(exc) from exc
        return int(row[0])

    def ping(self) -> None:
        """Check that the database answers and still has this program's schema.

        Raises
        ------
        StorageUnavailableError
            If the store is closed, locked beyond its timeout, or its schema changed.
        """
        with self._session(write=False) as conn:
            found = conn.execute("PRAGMA user_version").fetchone()[0]
        if found != SCHEMA_VERSION:
            raise StorageUnavailableError(
                f"the database {self._path} now has schema version {found}, this program "
                f"uses {SCHEMA_VERSION}; restart with a matching version"
            )

    def close(self) -> None:
        """Close every idle connection; connections in use close when released."""
        self._pool.close()
