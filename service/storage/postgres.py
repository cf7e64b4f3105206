"""The shared store: PostgreSQL, for several service replicas on one database.

- `PostgresStore(url, ...)`: the `Store` on a PostgreSQL database (psycopg 3 with a
  `psycopg_pool.ConnectionPool`).
- `SCHEMA_VERSION`, `MIGRATIONS`: the schema and how each version is reached.
- `DELETIONS_CHANNEL`: the LISTEN/NOTIFY channel that carries deleted ids.
- `redact(url)`: the URL with its password hidden, for logs and errors.

Its SQL is `service.storage.sql.SQLStore`'s (shared with SQLite, compiled for PostgreSQL);
this module is what is PostgreSQL's own. It keeps the promises of the SQLite store:

- Each operation is one transaction on a pooled connection; a failure or a killed client
  rolls it back whole (PostgreSQL never shows half of a transaction).
- ``put_*`` run ``INSERT ... ON CONFLICT (id) DO NOTHING`` and read the row back in the
  same transaction: of concurrent puts of one id, from any process on any host, the
  unique index makes exactly one insert win, the others wait for it to commit and return
  its row (READ COMMITTED: every statement sees what was committed before it). The rows
  a put depends on are held ``FOR KEY SHARE`` and those a delete removes ``FOR UPDATE``.
- Arrays are ``.npy`` bytes (``bytea``) with their SHA-256, verified on every load.
- JSON columns are ``text``, stored exactly as the SQLite store stores them.
- A page of a list is read in one ``REPEATABLE READ`` snapshot (total and rows agree).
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
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any

import psycopg
from psycopg_pool import ConnectionPool, PoolTimeout
from sqlalchemy.dialects import postgresql
from sqlalchemy.dialects.postgresql import psycopg as psycopg_dialect

from service.storage.base import StorageError, StorageUnavailableError
from service.storage.sql import TABLES, SQLStore, Statements, schema_history

__all__ = ["DELETIONS_CHANNEL", "MIGRATIONS", "SCHEMA_VERSION", "PostgresStore", "redact"]

logger = logging.getLogger("service.storage.postgres")

_HISTORY = schema_history("bytea")
MIGRATIONS: tuple[tuple[str, ...], ...] = (
    # version 0 -> 1: rigs, estimators and their arrays
    _HISTORY[0],
    # version 1 -> 2: stored objects, also indexed by rig (delete_rig counts them)
    (*_HISTORY[1], "CREATE INDEX objects_by_rig ON objects (rig_id)"),
)
"""``MIGRATIONS[k]`` holds the statements that migrate schema version ``k`` to ``k + 1``."""

SCHEMA_VERSION = len(MIGRATIONS)
"""The schema version this program writes."""

DELETIONS_CHANNEL = "brdf_deleted"
"""LISTEN/NOTIFY channel: each notification's payload is one deleted rig, estimator or object id."""

# Any 64-bit key: replicas starting at once serialise their migrations on it.
_MIGRATION_LOCK = 0x0B4DF5C4E3A

_OUR_TABLES = tuple(table.name for table in TABLES)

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


class PostgresStore(SQLStore):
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

    statements = Statements(psycopg_dialect.dialect(), postgresql.insert)
    SCHEMA_VERSION = SCHEMA_VERSION
    MIGRATIONS = MIGRATIONS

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
        self._startup_timeout_s = float(startup_timeout_s)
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
            self._migrate()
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

    # -- connections, transactions, schema ------------------------------------------------

    @contextmanager
    def _session(
        self, write: bool = True, snapshot: bool = False
    ) -> Iterator[psycopg.Connection[Any]]:
        """One transaction on a pooled connection; rolled back on any exception.

        Every transaction may write (READ COMMITTED, row locks where it matters);
        ``snapshot`` makes it ``REPEATABLE READ, READ ONLY``.
        """
        if self._closed.is_set():
            raise StorageUnavailableError(f"the store at {self._where} is closed")
        if time.monotonic() < self._down_until:
            raise StorageUnavailableError(
                f"the database {self._where} did not answer a moment ago; retry later"
            )
        try:
            with self._pool.connection() as conn, conn.transaction():
                if snapshot:
                    conn.execute("SET TRANSACTION ISOLATION LEVEL REPEATABLE READ, READ ONLY")
                yield conn
        except PoolTimeout as exc:
            if self._closed.is_set():
                raise StorageUnavailableError(f"the store at {self._where} is closed") from exc
            raise self._unavailable(exc) from exc
        except psycopg.Error as exc:
            raise self._translate(exc) from exc

    def _execute(
        self, conn: psycopg.Connection[Any], name: str, params: Mapping[str, Any] | None = None
    ) -> Any:
        # arrays' bytea as raw bytes, not hex text
        return conn.execute(self.statements[name], params or {}, binary=name.endswith("_arrays"))

    def _executemany(
        self, conn: psycopg.Connection[Any], name: str, rows: Sequence[Mapping[str, Any]]
    ) -> None:
        with conn.cursor() as cursor:
            cursor.executemany(self.statements[name], rows)

    @contextmanager
    def _schema_session(self, lock: bool) -> Iterator[psycopg.Connection[Any]]:
        # the startup timeout, not the pool's: a replica may start before its database
        with self._pool.connection(timeout=self._startup_timeout_s) as conn, conn.transaction():
            if lock:
                conn.execute("SELECT pg_advisory_xact_lock(%s)", (_MIGRATION_LOCK,))
            yield conn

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

    def _set_schema_version(self, conn: psycopg.Connection[Any], found: int, version: int) -> None:
        if found == 0:
            conn.execute(
                "CREATE TABLE brdf_schema (one boolean PRIMARY KEY DEFAULT true "
                "CHECK (one), version integer NOT NULL)"
            )
            conn.execute("INSERT INTO brdf_schema (version) VALUES (%s)", (version,))
        else:
            conn.execute("UPDATE brdf_schema SET version = %s", (version,))
        logger.info("database %s migrated to schema %d", self._where, version)

    def _announce(self, conn: psycopg.Connection[Any], ids: Sequence[str]) -> None:
        # delivered to every listener when (and only if) the deleting transaction commits
        with conn.cursor() as cursor:
            cursor.executemany(
                "SELECT pg_notify(%s, %s)", [(DELETIONS_CHANNEL, item) for item in ids]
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
