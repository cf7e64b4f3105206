"""The one SQL layer of the stores: tables, statements and the `Store` methods on them.

- `SQLStore`: the `Store` protocol written once, in SQL, for every backend. A backend
  (`service.storage.sqlite.SQLiteStore`, `service.storage.postgres.PostgresStore`) is a
  subclass that says only what differs between databases (its *dialect*):

  ``dialect``, ``insert``
      The SQLAlchemy dialect every statement is compiled for (placeholders, quoting,
      row locks) and its ``insert`` construct (``INSERT ... ON CONFLICT DO NOTHING``).
  ``_session(write, snapshot)``
      One transaction on a pooled DBAPI connection (SQLite: ``BEGIN [IMMEDIATE]``;
      PostgreSQL: psycopg's transaction, ``REPEATABLE READ`` for a ``snapshot``), with
      the driver's errors translated to `StorageError`.
  ``_announce(conn, ids)``
      Tell the other processes which ids a delete removes (PostgreSQL: ``pg_notify``;
      SQLite: nothing, its triggers bump the counter row in the same transaction).
  ``_schema_session()``, ``_schema_version(conn)``, ``_set_schema_version(...)``,
  ``MIGRATIONS``
      The schema version, where it is kept, and the statements that reach each version.
  ``deletions()``, ``close()``
      The deletion counter the caches follow, and the connections.

- `TABLES`: the tables (SQLAlchemy ``Table`` objects) the statements are built from; the
  DDL of each schema version is in the backends' ``MIGRATIONS``, as written when that
  version was made, so that databases made by earlier versions migrate unchanged.

Why SQLAlchemy Core and not its engine: each statement is built once with Core and
compiled once per dialect (`Statements`); it runs on the backend's own DBAPI connection
and pool, so SQLite keeps its pool (WAL, ``BEGIN IMMEDIATE``, busy timeout, fork safety)
and PostgreSQL psycopg's (connection check, reconnect), and the cached lookup path (the
deletion counter read before every cached lookup) pays no engine overhead
(``python -m benchmarks.bench_store`` prints both).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import AbstractContextManager
from typing import Any, ClassVar, Self

import numpy as np
from sqlalchemy import (
    CheckConstraint,
    Column,
    ForeignKey,
    Index,
    LargeBinary,
    MetaData,
    Table,
    Text,
    bindparam,
    delete,
    func,
    select,
    update,
)
from sqlalchemy.engine import Dialect
from sqlalchemy.sql.expression import ClauseElement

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

__all__ = ["TABLES", "SQLStore", "Statements", "schema_history"]

_metadata = MetaData()


def _array_table(name: str, owner_column: str, owner_table: str) -> Table:
    return Table(
        name,
        _metadata,
        Column(
            owner_column,
            Text,
            ForeignKey(f"{owner_table}.id", ondelete="CASCADE"),
            primary_key=True,
        ),
        Column("name", Text, primary_key=True),
        Column("npy", LargeBinary, nullable=False),
        Column("sha256", Text, CheckConstraint("length(sha256) = 64"), nullable=False),
    )


rigs = Table(
    "rigs",
    _metadata,
    Column("id", Text, primary_key=True),
    Column("label", Text),
    Column("definition", Text, nullable=False),
    Column("created_at", Text, nullable=False),
    Index("rigs_by_created", "created_at", "id"),
)
rig_arrays = _array_table("rig_arrays", "rig_id", "rigs")
estimators = Table(
    "estimators",
    _metadata,
    Column("id", Text, primary_key=True),
    Column("rig_id", Text, ForeignKey("rigs.id", ondelete="RESTRICT"), nullable=False),
    Column("request", Text, nullable=False),
    Column("metadata", Text, nullable=False),
    Column("created_at", Text, nullable=False),
    Index("estimators_by_rig", "rig_id", "created_at", "id"),
)
estimator_arrays = _array_table("estimator_arrays", "estimator_id", "estimators")
objects = Table(
    "objects",
    _metadata,
    Column("id", Text, primary_key=True),
    Column("estimator_id", Text, ForeignKey("estimators.id", ondelete="RESTRICT"), nullable=False),
    Column("rig_id", Text, nullable=False),
    Column("label", Text),
    Column("location", Text, nullable=False),
    Column("metadata", Text, nullable=False),
    Column("checksums", Text, nullable=False),
    Column("created_at", Text, nullable=False),
    Index("objects_by_created", "created_at", "id"),
    Index("objects_by_estimator", "estimator_id"),
)

TABLES = (rigs, rig_arrays, estimators, estimator_arrays, objects)
"""The tables of this program's schema (every backend has them)."""

# Owner kind -> (array table, owner column).
_ARRAY_TABLES = {"rig": (rig_arrays, "rig_id"), "estimator": (estimator_arrays, "estimator_id")}
_RIG_COLUMNS = (rigs.c.id, rigs.c.label, rigs.c.definition, rigs.c.created_at)
_ESTIMATOR_COLUMNS = tuple(estimators.c[name] for name in ("id", "rig_id", "request"))
_ESTIMATOR_COLUMNS += (estimators.c.metadata, estimators.c.created_at)
_OBJECT_NAMES = ("id", "estimator_id", "rig_id", "label", "location", "metadata", "created_at")
_OBJECT_COLUMNS = tuple(objects.c[name] for name in _OBJECT_NAMES)


def _page(statement: Any, *order: Any) -> Any:
    return statement.order_by(*order).limit(bindparam("limit")).offset(bindparam("offset"))


def _statements(insert: Callable[[Table], Any]) -> dict[str, ClauseElement]:
    """Every statement of `SQLStore`, by name, as SQLAlchemy Core constructs.

    Parameters are named (``bindparam``); ``insert`` is the dialect's insert construct
    (its ``on_conflict_do_nothing`` is the race-safe put).
    """
    count = func.count()
    by = {
        "rig": rigs.c.id == bindparam("rig_id"),
        "estimator": estimators.c.id == bindparam("estimator_id"),
        "object": objects.c.id == bindparam("object_id"),
    }
    statements: dict[str, ClauseElement] = {
        "insert_rig": insert(rigs).on_conflict_do_nothing(index_elements=["id"]),
        "insert_estimator": insert(estimators).on_conflict_do_nothing(index_elements=["id"]),
        "insert_object": insert(objects).on_conflict_do_nothing(index_elements=["id"]),
        "rig": select(*_RIG_COLUMNS).where(by["rig"]),
        "rig_exists": select(rigs.c.id).where(by["rig"]),
        # FOR KEY SHARE: the rig cannot be deleted before the estimator's insert commits
        "rig_kept": select(rigs.c.id).where(by["rig"]).with_for_update(read=True, key_share=True),
        "rig_locked": select(rigs.c.id).where(by["rig"]).with_for_update(),
        "rigs_count": select(count).select_from(rigs),
        "rigs_page": _page(select(*_RIG_COLUMNS), rigs.c.created_at, rigs.c.id),
        "rig_delete": delete(rigs).where(by["rig"]),
        "estimator": select(*_ESTIMATOR_COLUMNS).where(by["estimator"]),
        "estimator_kept": select(estimators.c.id)
        .where(by["estimator"])
        .with_for_update(read=True, key_share=True),
        "estimator_locked": select(estimators.c.id).where(by["estimator"]).with_for_update(),
        "estimator_ids_of_rig": select(estimators.c.id).where(
            estimators.c.rig_id == bindparam("rig_id")
        ),
        "estimators_count": select(count)
        .select_from(estimators)
        .where(estimators.c.rig_id == bindparam("rig_id")),
        "estimators_page": _page(
            select(*_ESTIMATOR_COLUMNS).where(estimators.c.rig_id == bindparam("rig_id")),
            estimators.c.created_at,
            estimators.c.id,
        ),
        "estimators_of_rig_delete": delete(estimators).where(
            estimators.c.rig_id == bindparam("rig_id")
        ),
        "estimator_delete": delete(estimators).where(by["estimator"]),
        "object": select(*_OBJECT_COLUMNS, objects.c.checksums).where(by["object"]),
        "object_locked": select(*_OBJECT_COLUMNS, objects.c.checksums)
        .where(by["object"])
        .with_for_update(),
        "objects_count": select(count).select_from(objects),
        "objects_page": _page(select(*_OBJECT_COLUMNS), objects.c.created_at, objects.c.id),
        "objects_of_rig_count": select(count)
        .select_from(objects)
        .where(objects.c.rig_id == bindparam("rig_id")),
        "objects_of_estimator_count": select(count)
        .select_from(objects)
        .where(objects.c.estimator_id == bindparam("estimator_id")),
        "object_delete": delete(objects).where(by["object"]),
        # compare and set: only the builder that saw the row as it is stores its levels
        "object_update": update(objects)
        .where(by["object"], objects.c.metadata == bindparam("old_metadata"))
        .values(metadata=bindparam("new_metadata"), checksums=bindparam("new_checksums")),
    }
    for kind, (table, owner_column) in _ARRAY_TABLES.items():
        statements[f"insert_{kind}_arrays"] = table.insert().values(
            {
                owner_column: bindparam("owner_id"),
                **{name: bindparam(name) for name in ("name", "npy", "sha256")},
            }
        )
        statements[f"{kind}_arrays"] = (
            select(table.c.name, table.c.npy, table.c.sha256)
            .where(table.c[owner_column] == bindparam("owner_id"))
            .order_by(table.c.name)
        )
    return statements


class Statements(Mapping[str, str]):
    """The statements of `SQLStore` compiled once for one dialect: name -> SQL text.

    Parameters
    ----------
    dialect : sqlalchemy.engine.Dialect
        The dialect (with the DBAPI's named parameter style: ``:name`` for sqlite3,
        ``%(name)s`` for psycopg), so each statement runs with a mapping of parameters.
    insert : callable
        The dialect's ``insert(table)`` (``sqlalchemy.dialects.<name>.insert``).
    """

    def __init__(self, dialect: Dialect, insert: Callable[[Table], Any]) -> None:
        self._dialect = dialect
        self._insert = insert
        self._compiled: dict[str, str] | None = None

    @property
    def _sql(self) -> dict[str, str]:
        # compiled at first use, not at import (a program that opens no store pays nothing);
        # two threads compiling at once compile the same text
        if self._compiled is None:
            self._compiled = {
                name: str(statement.compile(dialect=self._dialect))
                for name, statement in _statements(self._insert).items()
            }
        return self._compiled

    def __getitem__(self, name: str) -> str:
        return self._sql[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._sql)

    def __len__(self) -> int:
        return len(self._sql)


def _one(cursor: Any) -> int:
    return int(cursor.fetchone()[0])


class SQLStore:
    """The `Store` on a SQL database: every method, written once for every dialect.

    Subclasses set ``statements`` (a `Statements`), ``SCHEMA_VERSION``, ``MIGRATIONS``
    and ``_where`` (the database, for messages), and implement the dialect's hooks (see
    the module docstring). Each public method is one transaction.
    """

    statements: ClassVar[Statements]
    SCHEMA_VERSION: ClassVar[int]
    MIGRATIONS: ClassVar[tuple[tuple[str, ...], ...]]
    _where: str

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- what each dialect provides -------------------------------------------------------

    def close(self) -> None:
        """Release every connection; later calls raise `StorageUnavailableError`."""
        raise NotImplementedError

    def _session(self, write: bool, snapshot: bool = False) -> AbstractContextManager[Any]:
        """One transaction on a pooled connection (``snapshot``: reads see one state)."""
        raise NotImplementedError

    def _schema_session(self, lock: bool) -> AbstractContextManager[Any]:
        """The transaction that reads the schema version at open, and with ``lock`` the one
        that migrates it (one process at a time)."""
        raise NotImplementedError

    def _schema_version(self, conn: Any) -> int:
        raise NotImplementedError

    def _set_schema_version(self, conn: Any, found: int, version: int) -> None:
        raise NotImplementedError

    def _announce(self, conn: Any, ids: Sequence[str]) -> None:
        """Tell other processes that these ids are being deleted (in the transaction)."""

    def _execute(self, conn: Any, name: str, params: Mapping[str, Any] | None = None) -> Any:
        return conn.execute(self.statements[name], params or {})

    def _executemany(self, conn: Any, name: str, rows: Sequence[Mapping[str, Any]]) -> None:
        conn.executemany(self.statements[name], rows)

    # -- schema ---------------------------------------------------------------------------

    def _migrate(self) -> None:
        """Bring the database to `SCHEMA_VERSION` (or refuse a newer one), in one transaction."""
        with self._schema_session(lock=False) as conn:
            found = self._schema_version(conn)
        self._check_version(found)
        if found == self.SCHEMA_VERSION:
            return
        with self._schema_session(lock=True) as conn:
            # Another process may have migrated between the check and the lock.
            found = self._schema_version(conn)
            self._check_version(found)
            if found == self.SCHEMA_VERSION:
                return
            for version in range(found, self.SCHEMA_VERSION):
                for statement in self.MIGRATIONS[version]:
                    conn.execute(statement)
            self._set_schema_version(conn, found, self.SCHEMA_VERSION)

    def _check_version(self, found: int) -> None:
        if found > self.SCHEMA_VERSION:
            raise SchemaVersionError(self._where, found, self.SCHEMA_VERSION)

    def ping(self) -> None:
        """Check that the database answers and still has this program's schema.

        Raises
        ------
        StorageUnavailableError
            If the store is closed, the database does not answer (or stays locked), or
            its schema changed.
        """
        with self._session(write=False) as conn:
            found = self._schema_version(conn)
        if found != self.SCHEMA_VERSION:
            raise StorageUnavailableError(
                f"the database {self._where} now has schema version {found}, this program "
                f"uses {self.SCHEMA_VERSION}; restart with a matching version"
            )

    # -- rows and arrays ------------------------------------------------------------------

    def _insert_arrays(
        self, conn: Any, kind: str, owner_id: str, encoded: Sequence[EncodedArray]
    ) -> None:
        rows = [
            {"owner_id": owner_id, "name": item.name, "npy": item.npy, "sha256": item.sha256}
            for item in encoded
        ]
        self._executemany(conn, f"insert_{kind}_arrays", rows)

    def _read_arrays(self, conn: Any, kind: str, owner_id: str) -> dict[str, np.ndarray]:
        rows = self._execute(conn, f"{kind}_arrays", {"owner_id": owner_id}).fetchall()
        return {
            name: decode_array(bytes(npy), sha, kind, owner_id, name) for name, npy, sha in rows
        }

    def _rig_from_row(self, conn: Any, row: Sequence[Any]) -> StoredRig:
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

    def _estimator_from_row(self, conn: Any, row: Sequence[Any]) -> StoredEstimator:
        estimator_id, rig_id, request, metadata, created_at = row
        return StoredEstimator(
            id=estimator_id,
            rig_id=rig_id,
            request=load_json(request, "request", "estimator", estimator_id),
            metadata=load_json(metadata, "metadata", "estimator", estimator_id),
            created_at=created_at,
            arrays=self._read_arrays(conn, "estimator", estimator_id),
        )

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

    def _read_rig(self, conn: Any, rig_id: str) -> StoredRig:
        row = self._execute(conn, "rig", {"rig_id": rig_id}).fetchone()
        if row is None:
            raise NotFoundError("rig", rig_id)
        return self._rig_from_row(conn, row)

    def _read_estimator(self, conn: Any, estimator_id: str) -> StoredEstimator:
        row = self._execute(conn, "estimator", {"estimator_id": estimator_id}).fetchone()
        if row is None:
            raise NotFoundError("estimator", estimator_id)
        return self._estimator_from_row(conn, row)

    def _read_object(self, conn: Any, object_id: str, name: str = "object") -> StoredObject:
        row = self._execute(conn, name, {"object_id": object_id}).fetchone()
        if row is None:
            raise NotFoundError("object", object_id)
        return self._object_from_row(row[:-1], row[-1])

    def _require(self, conn: Any, kind: str, owner_id: str, how: str = "exists") -> None:
        # how: "exists", "kept" (FOR KEY SHARE until the commit) or "locked" (FOR UPDATE);
        # SQLite has no row locks (its write transactions hold the database's write lock)
        name = f"{kind}_{how}"
        if self._execute(conn, name, {f"{kind}_id": owner_id}).fetchone() is None:
            raise NotFoundError(kind, owner_id)

    # -- the Store protocol: rigs ---------------------------------------------------------

    def put_rig(self, rig: StoredRig) -> tuple[StoredRig, bool]:
        """Store ``rig`` unless its id is stored (see `service.storage.base.Store`).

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
        values = {
            "id": rig_id,
            "label": rig.label,
            "definition": dump_json(rig.definition, "definition", "rig", rig_id),
            "created_at": normalize_timestamp(rig.created_at),
        }
        encoded = [encode_array("H", rig.H)]
        with self._session(write=True) as conn:
            if self._execute(conn, "insert_rig", values).rowcount != 1:
                return self._read_rig(conn, rig_id), False
            self._insert_arrays(conn, "rig", rig_id, encoded)
        # Just written: the row is what was given (no decoding of what was just encoded).
        stored = StoredRig(
            id=rig_id,
            label=rig.label,
            definition=load_json(values["definition"], "definition", "rig", rig_id),
            created_at=values["created_at"],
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
        with self._session(write=False, snapshot=True) as conn:
            total = _one(self._execute(conn, "rigs_count"))
            page = {"limit": int(limit), "offset": int(offset)}
            rows = self._execute(conn, "rigs_page", page).fetchall()
            return [self._rig_from_row(conn, row) for row in rows], total

    def delete_rig(self, rig_id: str, cascade: bool) -> None:
        """Delete a rig, and with ``cascade`` its estimators, in one transaction.

        Raises
        ------
        NotFoundError
            If no rig has this id.
        HasEstimatorsError
            If it has estimators and ``cascade`` is false (nothing is deleted).
        HasObjectsError
            If stored objects use one of its estimators (nothing is deleted).
        """
        key = {"rig_id": rig_id}
        with self._session(write=True) as conn:
            self._require(conn, "rig", rig_id, "locked")
            estimator_ids = [row[0] for row in self._execute(conn, "estimator_ids_of_rig", key)]
            if estimator_ids and not cascade:
                raise HasEstimatorsError(rig_id, len(estimator_ids))
            used = _one(self._execute(conn, "objects_of_rig_count", key))
            if used:
                raise HasObjectsError("rig", rig_id, used)
            self._announce(conn, [*estimator_ids, rig_id])
            self._execute(conn, "estimators_of_rig_delete", key)
            self._execute(conn, "rig_delete", key)

    # -- estimators -----------------------------------------------------------------------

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
        values = {
            "id": estimator_id,
            "rig_id": rig_id,
            "request": dump_json(est.request, "request", "estimator", estimator_id),
            "metadata": dump_json(est.metadata, "metadata", "estimator", estimator_id),
            "created_at": normalize_timestamp(est.created_at),
        }
        encoded = [encode_array(name, array) for name, array in est.arrays.items()]
        with self._session(write=True) as conn:
            self._require(conn, "rig", rig_id, "kept")
            if self._execute(conn, "insert_estimator", values).rowcount != 1:
                return self._read_estimator(conn, estimator_id), False
            self._insert_arrays(conn, "estimator", estimator_id, encoded)
        # Just written: the row is what was given (no decoding of what was just encoded).
        stored = StoredEstimator(
            id=estimator_id,
            rig_id=rig_id,
            request=load_json(values["request"], "request", "estimator", estimator_id),
            metadata=load_json(values["metadata"], "metadata", "estimator", estimator_id),
            created_at=values["created_at"],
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
        with self._session(write=False, snapshot=True) as conn:
            self._require(conn, "rig", rig_id)
            total = _one(self._execute(conn, "estimators_count", {"rig_id": rig_id}))
            page = {"rig_id": rig_id, "limit": int(limit), "offset": int(offset)}
            rows = self._execute(conn, "estimators_page", page).fetchall()
            return [self._estimator_from_row(conn, row) for row in rows], total

    def delete_estimator(self, estimator_id: str) -> None:
        """Delete an estimator and its arrays.

        Raises
        ------
        NotFoundError
            If no estimator has this id.
        HasObjectsError
            If stored objects use it (nothing is deleted).
        """
        key = {"estimator_id": estimator_id}
        with self._session(write=True) as conn:
            self._require(conn, "estimator", estimator_id, "locked")
            used = _one(self._execute(conn, "objects_of_estimator_count", key))
            if used:
                raise HasObjectsError("estimator", estimator_id, used)
            self._announce(conn, [estimator_id])
            self._execute(conn, "estimator_delete", key)

    # -- objects (rows only: their chunks live outside the database) ----------------------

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
        values = {
            "id": object_id,
            "estimator_id": estimator_id,
            "rig_id": check_id(obj.rig_id, "rig id"),
            "label": obj.label,
            "location": check_id(obj.location, "object location"),
            "metadata": dump_json(obj.metadata, "metadata", "object", object_id),
            "checksums": dump_json(obj.checksums, "checksums", "object", object_id),
            "created_at": normalize_timestamp(obj.created_at),
        }
        with self._session(write=True) as conn:
            self._require(conn, "estimator", estimator_id, "kept")
            created = self._execute(conn, "insert_object", values).rowcount == 1
            stored = self._read_object(conn, object_id)
        return stored, created

    def update_object(self, object_id: str, expected: Any, metadata: Any, checksums: Any) -> bool:
        """Replace an object's metadata and checksums if its metadata is still ``expected``
        (the one change of a row: levels of its pyramid built after the upload,
        `service.objects.building`); False if it is gone or another builder was first."""
        object_id = check_id(object_id, "object id")
        values = {"object_id": object_id}
        for name, value, what in (
            ("old_metadata", expected, "metadata"),
            ("new_metadata", metadata, "metadata"),
            ("new_checksums", checksums, "checksums"),
        ):
            values[name] = dump_json(value, what, "object", object_id)
        with self._session(write=True) as conn:
            return self._execute(conn, "object_update", values).rowcount == 1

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
        with self._session(write=False, snapshot=True) as conn:
            total = _one(self._execute(conn, "objects_count"))
            page = {"limit": int(limit), "offset": int(offset)}
            rows = self._execute(conn, "objects_page", page).fetchall()
            return [self._object_from_row(row, None) for row in rows], total

    def delete_object(self, object_id: str) -> StoredObject:
        """Delete an object's row and return it (its chunks are the caller's to remove).

        Raises
        ------
        NotFoundError
            If no object has this id.
        """
        with self._session(write=True) as conn:
            stored = self._read_object(conn, object_id, "object_locked")
            self._announce(conn, [object_id])
            self._execute(conn, "object_delete", {"object_id": object_id})
        return stored


def schema_history(binary: str) -> tuple[tuple[str, ...], ...]:
    """The DDL of schema versions 1 and 2, as every backend made them.

    Parameters
    ----------
    binary : str
        The column type of ``.npy`` bytes (``BLOB`` in SQLite, ``bytea`` in PostgreSQL).

    Returns
    -------
    tuple of tuple of str
        ``[k]`` migrates version ``k`` to ``k + 1`` (a backend's ``MIGRATIONS`` starts
        with these and may add its own statements and versions).
    """
    arrays = """
        CREATE TABLE {table} (
            {owner} TEXT NOT NULL REFERENCES {owners} (id) ON DELETE CASCADE,
            name TEXT NOT NULL,
            npy {binary} NOT NULL,
            sha256 TEXT NOT NULL CHECK (length(sha256) = 64),
            PRIMARY KEY ({owner}, name)
        )
        """
    version_1 = (
        """
        CREATE TABLE rigs (
            id TEXT PRIMARY KEY NOT NULL,
            label TEXT,
            definition TEXT NOT NULL,
            created_at TEXT NOT NULL
        )
        """,
        "CREATE INDEX rigs_by_created ON rigs (created_at, id)",
        arrays.format(table="rig_arrays", owner="rig_id", owners="rigs", binary=binary),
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
        arrays.format(
            table="estimator_arrays", owner="estimator_id", owners="estimators", binary=binary
        ),
    )
    # stored objects (captures): rows only, their pixels are chunked arrays outside the
    # database and the row holds every chunk's SHA-256
    version_2 = (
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
    )
    return (version_1, version_2)
