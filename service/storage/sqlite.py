"""The embedded store: SQLite in the data directory.

- `SQLiteStore(path, ...)`: the `Store` on one SQLite file (usually ``DATA_DIR/brdf.sqlite3``).
- `SCHEMA_VERSION`, `MIGRATIONS`: the schema and how each version is reached.

Its SQL is `service.storage.sql.SQLStore`'s (shared with PostgreSQL); this module is what
is SQLite's own. How it keeps its promises:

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
  thread pool); a connection is used by one thread at a time, and connections inherited
  through ``fork()`` are never used or closed by the child.
- Deletions bump a counter row (triggers, in the deleting transaction); `deletions()`
  reads it only when ``PRAGMA data_version`` on its own connection says another
  connection (of any process) committed since it last looked.
- The schema version is ``PRAGMA user_version``; `MIGRATIONS` lists the statements that
  lead from each version to the next and run in one transaction at open. A database
  from a newer schema is refused with `SchemaVersionError`.
"""

from __future__ import annotations

import os
import sqlite3
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

from sqlalchemy.dialects import sqlite as sqlite_dialect

from service.storage.base import StorageError, StorageUnavailableError
from service.storage.sql import SQLStore, Statements, schema_history

__all__ = ["MIGRATIONS", "SCHEMA_VERSION", "SQLiteStore"]

MIGRATIONS: tuple[tuple[str, ...], ...] = (
    # versions 0 -> 1 (rigs, estimators and their arrays) and 1 -> 2 (stored objects)
    *schema_history("BLOB"),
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

    @property
    def closed(self) -> bool:
        return self._closed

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


class SQLiteStore(SQLStore):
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

    statements = Statements(sqlite_dialect.dialect(paramstyle="named"), sqlite_dialect.insert)
    SCHEMA_VERSION = SCHEMA_VERSION
    MIGRATIONS = MIGRATIONS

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
        self._where = str(self._path)
        self._busy_timeout_s = float(busy_timeout_s)
        self._synchronous = str(synchronous).upper()
        # deletions(): its own read-only connection (per process), the data_version it
        # last saw and the counter it read then
        self._watch_lock = threading.Lock()
        self._watch: tuple[int, sqlite3.Connection] | None = None
        self._seen: tuple[int, int] | None = None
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

    @property
    def path(self) -> Path:
        """The database file."""
        return self._path

    def __repr__(self) -> str:
        return f"SQLiteStore({str(self._path)!r})"

    # -- connections and transactions -----------------------------------------------------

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
    def _session(self, write: bool, snapshot: bool = False) -> Iterator[sqlite3.Connection]:
        """One transaction on a pooled connection; rolled back on any exception.

        ``write=True`` starts it with ``BEGIN IMMEDIATE`` (takes the write lock first, so
        the reads inside see the state the write commits on top of). A deferred
        transaction already reads one snapshot, so ``snapshot`` changes nothing here.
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

    # -- schema ---------------------------------------------------------------------------

    def _schema_session(self, lock: bool) -> Any:
        # BEGIN IMMEDIATE is the lock: one process migrates, the others then see it done
        return self._session(write=lock)

    def _schema_version(self, conn: sqlite3.Connection) -> int:
        return int(conn.execute("PRAGMA user_version").fetchone()[0])

    def _set_schema_version(self, conn: sqlite3.Connection, found: int, version: int) -> None:
        conn.execute(f"PRAGMA user_version = {int(version)}")

    # -- across processes -----------------------------------------------------------------

    def deletions(self) -> int:
        """Return the number of deletions ever committed to this database, by any process.

        The counter row is read only when ``PRAGMA data_version`` (on a connection of its
        own, which never writes) has changed since the last call: it changes exactly when
        another connection, of this or any process, committed. So a cached lookup costs
        one pragma, and the row read follows every commit (a delete is one).
        """
        with self._watch_lock:
            try:
                conn = self._watch_connection()
                version = conn.execute("PRAGMA data_version").fetchone()[0]
                if self._seen is None or self._seen[0] != version:
                    row = conn.execute("SELECT count FROM deletions WHERE id = 1").fetchone()
                    self._seen = (version, int(row[0]))
            except sqlite3.Error as exc:
                raise self._translate(exc) from exc
            return self._seen[1]

    def _watch_connection(self) -> sqlite3.Connection:
        # Caller holds _watch_lock. A connection inherited through fork() is the parent's:
        # never used or closed here (the child opens its own).
        if self._pool.closed:
            raise StorageUnavailableError(f"the store at {self._path} is closed")
        if self._watch is None or self._watch[0] != os.getpid():
            self._watch = (os.getpid(), self._connect())
            self._seen = None
        return self._watch[1]

    def close(self) -> None:
        """Close every idle connection; connections in use close when released."""
        self._pool.close()
        with self._watch_lock:
            watch, self._watch = self._watch, None
        if watch is not None and watch[0] == os.getpid():
            with suppress(sqlite3.Error):
                watch[1].close()
