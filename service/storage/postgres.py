"""The shared store: PostgreSQL, for several service replicas on one database.

- `PostgresStore(url, ...)`: the `Store` on a PostgreSQL database (psycopg 3 with a
  `psycopg_pool.ConnectionPool`).
- `SCHEMA_VERSION`, `MIGRATIONS`: the schema and how each version is reached.
- `DELETIONS_CHANNEL`: the LISTEN/NOTIFY channel that carries deleted estimator ids.
- `redact(url)`: the URL with its password hidden, for logs and errors.

It keeps the promises of `service.storage.sqlite.SQLiteStore`:

- Each operation is one transaction on a pooled connection; a failure or a killed client
  rolls it back whole (PostgreSQL never shows half of a transaction).
- ``put_*`` run ``INSERT ... ON CONFLICT (id) DO NOTHING RETURNING id`` and read the row
  back in the same transaction: of concurrent puts of one id, from any process on any
  host, the unique index makes exactly one insert win, the others wait for it to commit
  and return its row (READ COMMITTED: every statement sees what was committed before it).
- Arrays are ``.npy`` bytes (``bytea``) with their SHA-256, verified on every load.
- JSON columns are ``text``, stored exactly as the SQLite store stores them.
- The schema version is the one row of ``brdf_schema``; `MIGRATIONS` run in one
  transaction at open, under an advisory lock so that replicas starting together migrate
  once. A newer schema is refused with `SchemaVersionError`.

Across replicas:

- A delete sends the ids of the deleted rigs, estimators and objects on
  `DELETIONS_CHANNEL` (``pg_notify`` in the deleting transaction, so it is delivered
  exactly when the delete commits).
  A listener thread on its own connection (LISTEN, started with the first call of
  `deletions()`) moves an in-memory counter for each delete heard, so `deletions()` (the
  caches' seam, `Store.deletions`) costs no query and works while the database is away;
  after the listener lost its connection it moves the counter once more when it is back
  (forget everything cached: deletes may have been missed).
- When the database cannot be reached, calls raise `StorageUnavailableError` (HTTP 503).
  After a failure the store answers at once with that error for ``retry_after_s`` rather
  than making every request wait for the pool's timeout, then tries again: the pool
  checks each connection before lending it, so stale connections of a restarted server
  are replaced and service resumes by itself.
"""

from __future__ import annotations

import logging
import re
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np
import psycopg
from psycopg_pool import ConnectionPool, PoolTimeout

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

__all__ = ["DELETIONS_CHANNEL", "MIGRATIONS", "SCHEMA_VERSION", "PostgresStore", "redact"]

logger = logging.getLogger("service.storage.postgres")

MIGRATIONS: tuple[tuple[str, ...], ...] = (
    # version 0 -> 1: the initial schema (the SQLite store's tables, in PostgreSQL types).
    (
        """
        CREATE TABLE rigs (
            id text PRIMARY KEY,
            label text,
            definition text NOT NULL,
            created_at text NOT NULL
        )
        """,
        "CREATE INDEX rigs_by_created ON rigs (created_at, id)",
        """
        CREATE TABLE rig_arrays (
            rig_id text NOT NULL REFERENCES rigs (id) ON DELETE CASCADE,
            name text NOT NULL,
            npy bytea NOT NULL,
            sha256 text NOT NULL CHECK (length(sha256) = 64),
            PRIMARY KEY (rig_id, name)
        )
        """,
        """
        CREATE TABLE estimators (
            id text PRIMARY KEY,
            rig_id text NOT NULL REFERENCES rigs (id) ON DELETE RESTRICT,
            request text NOT NULL,
            metadata text NOT NULL,
            created_at text NOT NULL
        )
        """,
        "CREATE INDEX estimators_by_rig ON estimators (rig_id, created_at, id)",
        """
        CREATE TABLE estimator_arrays (
            estimator_id text NOT NULL REFERENCES estimators (id) ON DELETE CASCADE,
            name text NOT NULL,
            npy bytea NOT NULL,
            sha256 text NOT NULL CHECK (length(sha256) = 64),
            PRIMARY KEY (estimator_id, name)
        )
        """,
    ),
    # version 1 -> 2: stored objects (captures): rows only, their chunks live outside the
    # database (a shared directory or an fsspec URL) and the row holds every chunk's SHA-256.
    (
        """
        CREATE TABLE objects (
            id text PRIMARY KEY,
            estimator_id text NOT NULL REFERENCES estimators (id) ON DELETE RESTRICT,
            rig_id text NOT NULL,
            label text,
            location text NOT NULL,
            metadata text NOT NULL,
            checksums text NOT NULL,
            created_at text NOT NULL
        )
        """,
        "CREATE INDEX objects_by_created ON objects (created_at, id)",
        "CREATE INDEX objects_by_estimator ON objects (estimator_id)",
        "CREATE INDEX objects_by_rig ON objects (rig_id)",
    ),
)
"""``MIGRATIONS[k]`` holds the statements that migrate schema version ``k`` to ``k + 1``."""

SCHEMA_VERSION = len(MIGRATIONS)
"""The schema version this program writes."""

DELETIONS_CHANNEL = "brdf_deleted"
"""LISTEN/NOTIFY channel: each notification's payload is one deleted rig, estimator or object id."""

# Any 64-bit key: replicas starting at once serialise their migrations on it.
_MIGRATION_LOCK = 0x0B4DF5C4E3A

_OUR_TABLES = ("rigs", "rig_arrays", "estimators", "estimator_arrays", "objects")
# Owner kind -> (array table, owner column); table names never come from input.
_ARRAY_TABLES = {"rig": ("rig_arrays", "rig_id"), "estimator": ("estimator_arrays", "estimator_id")}

_PASSWORD = re.compile(r"(://[^:/@]*:)[^@]*@")


def redact(url: str) -> str:
    """Return ``url`` with the password of its user part replaced by ``***``.

    Parameters
    ----------
    url : str
        A ``postgresql://user:password@host/db`` URL (or a URL without a password).

    Returns
    -------
    str
        The URL safe to log.
    """
    redacted = _PASSWORD.sub(r"\1***@", url)
    return re.sub(r"(password=)[^&\s]*", r"\1***", redacted)


def _normalise_url(url: str) -> str:
    # libpq accepts postgresql:// and postgres://; the SQLAlchemy spelling is not libpq's.
    return re.sub(r"^postgresql\+psycopg://", "postgresql://", url)


class PostgresStore:
    """The `Store` on a PostgreSQL database shared by any number of processes.

    Parameters
    ----------
    url : str
        ``postgresql://user[:password]@host[:port]/database[?options]`` (libpq syntax).
    pool_min_size, pool_max_size : int, optional
        Connections the pool keeps open and most it opens at once (per process).
    pool_timeout_s : float, optional
        How long a call waits for a free, working connection before
        `StorageUnavailableError`.
    connect_timeout_s : float, optional
        How long one connection attempt may take.
    startup_timeout_s : float, optional
        How long opening the store waits for the database to answer (a replica may start
        before its database).
    retry_after_s : float, optional
        After the database failed to answer, how long calls fail at once (503 with
        ``Retry-After``) before the store tries again.

    Raises
    ------
    SchemaVersionError
        If the database was written by a newer schema than `SCHEMA_VERSION`.
    StorageUnavailableError
        If the database does not answer within ``startup_timeout_s``.
    StorageError
        If the database holds tables of this program without a schema version.
    """

    def __init__(
        self,
        url: str,
        *,
        pool_min_size: int = 1,
        pool_max_size: int = 8,
        pool_timeout_s: float = 5.0,
        connect_timeout_s: float = 3.0,
        startup_timeout_s: float = 30.0,
        retry_after_s: float = 1.0,
    ) -> None:
        for name, size in (("pool_min_size", pool_min_size), ("pool_max_size", pool_max_size)):
            if isinstance(size, bool) or not isinstance(size, int) or size < 0:
                raise ValueError(f"{name} must be a non-negative integer, got {size!r}")
        if pool_max_size < max(pool_min_size, 1):
            raise ValueError(
                f"pool_max_size ({pool_max_size}) must be >= 1 and >= pool_min_size "
                f"({pool_min_size})"
            )
        for name, seconds in (
            ("pool_timeout_s", pool_timeout_s),
            ("connect_timeout_s", connect_timeout_s),
            ("startup_timeout_s", startup_timeout_s),
            ("retry_after_s", retry_after_s),
        ):
            if not seconds > 0:
                raise ValueError(f"{name} must be positive, got {seconds!r}")
        self._url = _normalise_url(url)
        self._where = redact(self._url)
        self._retry_after_s = float(retry_after_s)
        self._connect_kwargs: dict[str, Any] = {
            "connect_timeout": max(1, round(connect_timeout_s)),
            "application_name": "brdf-service",
        }
        self._down_until = 0.0
        self._closed = threading.Event()
        self._listener: threading.Thread | None = None
        self._listener_lock = threading.Lock()
        self._deletion_count = 0
        self._pool = ConnectionPool(
            self._url,
            min_size=pool_min_size,
            max_size=pool_max_size,
            timeout=pool_timeout_s,
            kwargs=self._connect_kwargs,
            # a connection of a restarted server fails this check and is replaced, so a
            # request never gets a dead connection after the database came back
            check=ConnectionPool.check_connection,
            reconnect_timeout=24 * 3600.0,  # keep trying: the database comes back
            open=False,
            name="brdf-store",
        )
        try:
            self._pool.open(wait=pool_min_size > 0, timeout=startup_timeout_s)
            self._migrate(startup_timeout_s)
        except PoolTimeout as exc:
            self._pool.close()
            raise StorageUnavailableError(
                f"the database {self._where} did not answer within {startup_timeout_s:g} s; "
                "check that it runs and that the URL is right"
            ) from exc
        except BaseException:
            self._pool.close()
            raise

    # -- connections, transactions, schema ------------------------------------------------

    @property
    def url(self) -> str:
        """The database URL, password redacted."""
        return self._where

    def __repr__(self) -> str:
        return f"PostgresStore({self._where!r})"

    def __enter__(self) -> PostgresStore:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def _unavailable(self, exc: BaseException) -> StorageUnavailableError:
        self._down_until = time.monotonic() + self._retry_after_s
        logger.warning("database %s unavailable: %s", self._where, exc)
        return StorageUnavailableError(
            f"the database {self._where} cannot be reached ({str(exc).strip() or type(exc)})"
            "; retry later"
        )

    def _translate(self, exc: psycopg.Error) -> StorageError:
        if isinstance(exc, psycopg.OperationalError | psycopg.InterfaceError):
            return self._unavailable(exc)
        return StorageError(f"database error on {self._where}: {exc}")

    @contextmanager
    def _session(self) -> Iterator[psycopg.Connection[Any]]:
        """One transaction on a pooled connection; rolled back on any exception."""
        if self._closed.is_set():
            raise StorageUnavailableError(f"the store at {self._where} is closed")
        if time.monotonic() < self._down_until:
            raise StorageUnavailableError(
                f"the database {self._where} did not answer a moment ago; retry later"
            )
        try:
            with self._pool.connection() as conn, conn.transaction():
                yield conn
        except PoolTimeout as exc:
            if self._closed.is_set():
                raise StorageUnavailableError(f"the store at {self._where} is closed") from exc
            raise self._unavailable(exc) from exc
        except psycopg.Error as exc:
            raise self._translate(exc) from exc

    def _migrate(self, timeout_s: float) -> None:
        with self._pool.connection(timeout=timeout_s) as conn, conn.transaction():
            conn.execute("SELECT pg_advisory_xact_lock(%s)", (_MIGRATION_LOCK,))
            found = self._schema_version(conn)
            if found > SCHEMA_VERSION:
                raise SchemaVersionError(self._where, found, SCHEMA_VERSION)
            if found == SCHEMA_VERSION:
                return
            if found == 0:
                conn.execute(
                    "CREATE TABLE brdf_schema (one boolean PRIMARY KEY DEFAULT true "
                    "CHECK (one), version integer NOT NULL)"
                )
                conn.execute("INSERT INTO brdf_schema (version) VALUES (0)")
            for version in range(found, SCHEMA_VERSION):
                for statement in MIGRATIONS[version]:
                    conn.execute(statement)
            conn.execute("UPDATE brdf_schema SET version = %s", (SCHEMA_VERSION,))
            logger.info("database %s migrated to schema %d", self._where, SCHEMA_VERSION)

    def _schema_version(self, conn: psycopg.Connection[Any]) -> int:
        tables = {
            row[0]
            for row in conn.execute(
                "SELECT table_name FROM information_schema.tables "
                "WHERE table_schema = current_schema()"
            )
        }
        if "brdf_schema" in tables:
            row = conn.execute("SELECT version FROM brdf_schema").fetchone()
            return int(row[0]) if row is not None else 0
        if tables.intersection(_OUR_TABLES):
            raise StorageError(
                f"the database {self._where} has tables named like this program's "
                f"({', '.join(sorted(tables.intersection(_OUR_TABLES)))}) but no schema "
                "version; it was not made by this program: use another database"
            )
        return 0

    # -- rows and arrays ------------------------------------------------------------------

    @staticmethod
    def _insert_arrays(
        conn: psycopg.Connection[Any], kind: str, owner_id: str, encoded: Sequence[EncodedArray]
    ) -> None:
        table, owner_column = _ARRAY_TABLES[kind]
        with conn.cursor() as cursor:
            cursor.executemany(
                f"INSERT INTO {table} ({owner_column}, name, npy, sha256) VALUES (%s, %s, %s, %s)",
                [(owner_id, item.name, item.npy, item.sha256) for item in encoded],
            )

    @staticmethod
    def _read_arrays(
        conn: psycopg.Connection[Any], kind: str, owner_id: str
    ) -> dict[str, np.ndarray]:
        table, owner_column = _ARRAY_TABLES[kind]
        rows = conn.execute(
            f"SELECT name, npy, sha256 FROM {table} WHERE {owner_column} = %s ORDER BY name",
            (owner_id,),
            binary=True,  # bytea as raw bytes, not hex text
        ).fetchall()
        return {
            name: decode_array(bytes(npy), sha, kind, owner_id, name) for name, npy, sha in rows
        }

    def _rig_from_row(self, conn: psycopg.Connection[Any], row: Sequence[Any]) -> StoredRig:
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
        self, conn: psycopg.Connection[Any], row: Sequence[Any]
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

    def _read_rig(self, conn: psycopg.Connection[Any], rig_id: str) -> StoredRig:
        row = conn.execute(
            "SELECT id, label, definition, created_at FROM rigs WHERE id = %s", (rig_id,)
        ).fetchone()
        if row is None:
            raise NotFoundError("rig", rig_id)
        return self._rig_from_row(conn, row)

    def _read_estimator(self, conn: psycopg.Connection[Any], estimator_id: str) -> StoredEstimator:
        row = conn.execute(
            "SELECT id, rig_id, request, metadata, created_at FROM estimators WHERE id = %s",
            (estimator_id,),
        ).fetchone()
        if row is None:
            raise NotFoundError("estimator", estimator_id)
        return self._estimator_from_row(conn, row)

    @staticmethod
    def _require_rig(conn: psycopg.Connection[Any], rig_id: str, lock: str = "") -> None:
        # lock: "FOR KEY SHARE" keeps the rig from being deleted until the commit
        row = conn.execute(f"SELECT 1 FROM rigs WHERE id = %s {lock}", (rig_id,)).fetchone()
        if row is None:
            raise NotFoundError("rig", rig_id)

    # -- the Store protocol ---------------------------------------------------------------

    def put_rig(self, rig: StoredRig) -> tuple[StoredRig, bool]:
        """Store ``rig`` unless its id is stored (see `service.storage.base.Store`).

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
        with self._session() as conn:
            created = (
                conn.execute(
                    "INSERT INTO rigs (id, label, definition, created_at) VALUES (%s, %s, %s, %s) "
                    "ON CONFLICT (id) DO NOTHING RETURNING id",
                    values,
                ).fetchone()
                is not None
            )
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
        """Return the stored rig (``H`` verified); `NotFoundError`, `IntegrityError`."""
        with self._session() as conn:
            return self._read_rig(conn, rig_id)

    def list_rigs(self, limit: int, offset: int) -> tuple[list[StoredRig], int]:
        """Return one page of rigs in (created_at, id) order and the total number."""
        check_page(limit, offset)
        with self._session() as conn:
            conn.execute("SET TRANSACTION ISOLATION LEVEL REPEATABLE READ, READ ONLY")
            total = conn.execute("SELECT count(*) FROM rigs").fetchone()[0]  # type: ignore[index]
            rows = conn.execute(
                "SELECT id, label, definition, created_at FROM rigs "
                "ORDER BY created_at, id LIMIT %s OFFSET %s",
                (int(limit), int(offset)),
            ).fetchall()
            return [self._rig_from_row(conn, row) for row in rows], int(total)

    def delete_rig(self, rig_id: str, cascade: bool) -> None:
        """Delete a rig, and with ``cascade`` its estimators, in one transaction.

        Raises
        ------
        NotFoundError
            If no rig has this id.
        HasEstimatorsError
            If it has estimators and ``cascade`` is false (nothing is deleted).
        """
        with self._session() as conn:
            self._require_rig(conn, rig_id, lock="FOR UPDATE")
            count = conn.execute(
                "SELECT count(*) FROM estimators WHERE rig_id = %s", (rig_id,)
            ).fetchone()[0]  # type: ignore[index]
            if count and not cascade:
                raise HasEstimatorsError(rig_id, int(count))
            objects = conn.execute(
                "SELECT count(*) FROM objects WHERE rig_id = %s", (rig_id,)
            ).fetchone()[0]  # type: ignore[index]
            if objects:
                raise HasObjectsError("rig", rig_id, int(objects))
            conn.execute(
                "SELECT pg_notify(%s, id) FROM estimators WHERE rig_id = %s",
                (DELETIONS_CHANNEL, rig_id),
            )
            conn.execute("SELECT pg_notify(%s, %s)", (DELETIONS_CHANNEL, rig_id))
            conn.execute("DELETE FROM estimators WHERE rig_id = %s", (rig_id,))
            conn.execute("DELETE FROM rigs WHERE id = %s", (rig_id,))

    def put_estimator(self, est: StoredEstimator) -> tuple[StoredEstimator, bool]:
        """Store ``est`` unless its id is stored; `NotFoundError` if its rig is not stored.

        Returns
        -------
        stored : StoredEstimator
            The row as stored.
        created : bool
            True only for the call that inserted it.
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
        with self._session() as conn:
            self._require_rig(conn, rig_id, lock="FOR KEY SHARE")
            created = (
                conn.execute(
                    "INSERT INTO estimators (id, rig_id, request, metadata, created_at) "
                    "VALUES (%s, %s, %s, %s, %s) ON CONFLICT (id) DO NOTHING RETURNING id",
                    values,
                ).fetchone()
                is not None
            )
            if not created:
                return self._read_estimator(conn, estimator_id), False
            self._insert_arrays(conn, "estimator", estimator_id, encoded)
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
        """Return the stored estimator (every array verified); `NotFoundError`, `IntegrityError`."""
        with self._session() as conn:
            return self._read_estimator(conn, estimator_id)

    def list_estimators(
        self, rig_id: str, limit: int, offset: int
    ) -> tuple[list[StoredEstimator], int]:
        """Return one page of the rig's estimators and their total; `NotFoundError` if no rig."""
        check_page(limit, offset)
        with self._session() as conn:
            conn.execute("SET TRANSACTION ISOLATION LEVEL REPEATABLE READ, READ ONLY")
            self._require_rig(conn, rig_id)
            total = conn.execute(
                "SELECT count(*) FROM estimators WHERE rig_id = %s", (rig_id,)
            ).fetchone()[0]  # type: ignore[index]
            rows = conn.execute(
                "SELECT id, rig_id, request, metadata, created_at FROM estimators "
                "WHERE rig_id = %s ORDER BY created_at, id LIMIT %s OFFSET %s",
                (rig_id, int(limit), int(offset)),
            ).fetchall()
            return [self._estimator_from_row(conn, row) for row in rows], int(total)

    def delete_estimator(self, estimator_id: str) -> None:
        """Delete an estimator and its arrays, telling every replica; `NotFoundError` if absent."""
        with self._session() as conn:
            row = conn.execute(
                "SELECT id FROM estimators WHERE id = %s FOR UPDATE", (estimator_id,)
            ).fetchone()
            if row is None:
                raise NotFoundError("estimator", estimator_id)
            objects = conn.execute(
                "SELECT count(*) FROM objects WHERE estimator_id = %s", (estimator_id,)
            ).fetchone()[0]  # type: ignore[index]
            if objects:
                raise HasObjectsError("estimator", estimator_id, int(objects))
            conn.execute("DELETE FROM estimators WHERE id = %s", (estimator_id,))
            conn.execute("SELECT pg_notify(%s, %s)", (DELETIONS_CHANNEL, estimator_id))

    # -- objects (rows only: their chunks live outside the database) ----------------------

    _OBJECT_COLUMNS = "id, estimator_id, rig_id, label, location, metadata, created_at"

    @staticmethod
    def _object_from_row(row: Sequence[Any], checksums: str | None) -> StoredObject:
        object_id, estimator_id, rig_id, label, location, metadata, created_at = row
        return StoredObject(
            id=object_id,
            estimator_id=estimator_id,
            rig_id=rig_id,
            label=label,
            location=location,
            metadata=load_json(metadata, "metadata", "object", object_id),
            checksums=(load_json(checksums, "checksums", "object", object_id) if checksums else {}),
            created_at=created_at,
        )

    def _read_object(self, conn: psycopg.Connection[Any], object_id: str) -> StoredObject:
        row = conn.execute(
            f"SELECT {self._OBJECT_COLUMNS}, checksums FROM objects WHERE id = %s", (object_id,)
        ).fetchone()
        if row is None:
            raise NotFoundError("object", object_id)
        return self._object_from_row(row[:-1], row[-1])

    def put_object(self, obj: StoredObject) -> tuple[StoredObject, bool]:
        """Store an object's row unless its id is stored (its chunks are already written).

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
        with self._session() as conn:
            found = conn.execute(
                "SELECT 1 FROM estimators WHERE id = %s FOR KEY SHARE", (estimator_id,)
            ).fetchone()
            if found is None:
                raise NotFoundError("estimator", estimator_id)
            created = (
                conn.execute(
                    "INSERT INTO objects (id, estimator_id, rig_id, label, location, metadata, "
                    "checksums, created_at) VALUES (%s, %s, %s, %s, %s, %s, %s, %s) "
                    "ON CONFLICT (id) DO NOTHING RETURNING id",
                    values,
                ).fetchone()
                is not None
            )
            stored = self._read_object(conn, object_id)
        return stored, created

    def get_object(self, object_id: str) -> StoredObject:
        """Return the object's row with its checksums; `NotFoundError` if absent."""
        with self._session() as conn:
            return self._read_object(conn, object_id)

    def list_objects(self, limit: int, offset: int) -> tuple[list[StoredObject], int]:
        """Return one page of objects in (created_at, id) order (checksums left empty)."""
        check_page(limit, offset)
        with self._session() as conn:
            conn.execute("SET TRANSACTION ISOLATION LEVEL REPEATABLE READ, READ ONLY")
            total = conn.execute("SELECT count(*) FROM objects").fetchone()[0]  # type: ignore[index]
            rows = conn.execute(
                f"SELECT {self._OBJECT_COLUMNS} FROM objects "
                "ORDER BY created_at, id LIMIT %s OFFSET %s",
                (int(limit), int(offset)),
            ).fetchall()
            return [self._object_from_row(row, None) for row in rows], int(total)

    def delete_object(self, object_id: str) -> StoredObject:
        """Delete an object's row, tell every replica, return it (the caller removes chunks)."""
        with self._session() as conn:
            row = conn.execute(
                f"DELETE FROM objects WHERE id = %s RETURNING {self._OBJECT_COLUMNS}, checksums",
                (object_id,),
            ).fetchone()
            if row is None:
                raise NotFoundError("object", object_id)
            conn.execute("SELECT pg_notify(%s, %s)", (DELETIONS_CHANNEL, object_id))
        return self._object_from_row(row[:-1], row[-1])

    def ping(self) -> None:
        """Check that the database answers with this program's schema (readiness).

        Raises
        ------
        StorageUnavailableError
            If the store is closed, the database does not answer, or its schema changed.
        """
        with self._session() as conn:
            found = self._schema_version(conn)
        if found != SCHEMA_VERSION:
            raise StorageUnavailableError(
                f"the database {self._where} now has schema version {found}, this program "
                f"uses {SCHEMA_VERSION}; restart with a matching version"
            )

    def pool_stats(self) -> dict[str, int]:
        """Return the pool's counters (``pool_size``, ``pool_available``, ...)."""
        return dict(self._pool.get_stats())

    # -- across replicas ------------------------------------------------------------------

    def deletions(self) -> int:
        """Return a counter that moves whenever a delete on this database is heard.

        Caches compare it before each lookup (`ValueCache.follow`): it lives in this
        process, kept by the listener thread (started by the first call), so reading it
        costs no query and works while the database is away. It also moves when the
        listener reconnects, since deletes may have been missed meanwhile.
        """
        self._start_listener()
        return self._deletion_count

    def _start_listener(self) -> None:
        with self._listener_lock:
            if self._listener is not None:
                return
            ready = threading.Event()
            self._listener = threading.Thread(
                target=self._listen, args=(ready,), name="brdf-store-listener", daemon=True
            )
            self._listener.start()
        ready.wait(5.0)  # normally connected in milliseconds; never block for long

    def _heard(self, ids: Sequence[str] | None) -> None:
        # ids (None: deletes may have been missed) are for the log; every cache clears
        self._deletion_count += 1
        logger.debug("deletion heard on %s: %s", self._where, ids)

    def _listen(self, ready: threading.Event) -> None:
        missed = False
        delay_s = 0.05
        while not self._closed.is_set():
            try:
                with psycopg.connect(self._url, autocommit=True, **self._connect_kwargs) as conn:
                    conn.execute(f"LISTEN {DELETIONS_CHANNEL}")
                    if missed:
                        self._heard(None)
                        logger.info("deletion listener on %s reconnected", self._where)
                    missed = False
                    delay_s = 0.05
                    ready.set()
                    while not self._closed.is_set():
                        # wakes up every half second to notice close()
                        for notification in conn.notifies(timeout=0.5):
                            self._heard([notification.payload])
            except psycopg.Error as exc:
                if self._closed.is_set():
                    return
                if not missed:
                    logger.warning("deletion listener on %s lost: %s", self._where, exc)
                missed = True
                ready.set()
                # a short, capped backoff: deletes missed meanwhile are made good (clear)
                # within a second of the database coming back
                self._closed.wait(delay_s)
                delay_s = min(2 * delay_s, 0.5)

    def close(self) -> None:
        """Close the pool and stop the listener; later calls raise `StorageUnavailableError`."""
        self._closed.set()
        self._pool.close()
        # the listener notices within half a second and closes its connection; waiting
        # for it would add that to every shutdown
