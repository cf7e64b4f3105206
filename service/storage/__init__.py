"""Storage of rigs and estimators behind one small interface.

- `open_store(url_or_dir)`: open the store a setting names (SQLite by default).
- `Store`, `StoredRig`, `StoredEstimator` and the errors: see `service.storage.base`.

The backends are imported by `open_store` when a store of theirs is opened (so importing
the interface does not import psycopg): `service.storage.sqlite.SQLiteStore` (embedded)
and `service.storage.postgres.PostgresStore` (shared); the in-memory caches of loaded
values are `service.storage.cache.ValueCache`. Both backends are
`service.storage.sql.SQLStore`: one SQL layer (SQLAlchemy Core statements compiled per
dialect); each backend module holds only its dialect's differences.

``open_store`` accepts:

- a directory (created if missing): the database is ``DIR/brdf.sqlite3``;
- a path to a file ending in ``.sqlite3``, ``.sqlite`` or ``.db``;
- ``sqlite:///absolute/path`` or ``sqlite://relative/path`` (directory or file as above);
- ``postgresql://...`` / ``postgres://...``: the shared PostgreSQL store
  (`service.storage.postgres.PostgresStore`), for several replicas on one database.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from service.storage.base import (
    HasEstimatorsError,
    HasObjectsError,
    IntegrityError,
    NotFoundError,
    SchemaVersionError,
    StorageError,
    StorageUnavailableError,
    Store,
    StoredEstimator,
    StoredObject,
    StoredRig,
    normalize_timestamp,
    utc_now,
)

__all__ = [
    "DATABASE_FILENAME",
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
    "open_store",
    "resolve_sqlite_path",
    "utc_now",
]

DATABASE_FILENAME = "brdf.sqlite3"
"""File name of the SQLite database inside a data directory."""

_SQLITE_SUFFIXES = (".sqlite3", ".sqlite", ".db")
_POSTGRES_SCHEMES = ("postgresql", "postgres")


def resolve_sqlite_path(location: str | os.PathLike[str]) -> Path:
    """Return the database file a directory, file path or ``sqlite://`` URL names.

    Parameters
    ----------
    location : str or path-like
        A data directory, a ``.sqlite3``/``.sqlite``/``.db`` file, or ``sqlite://PATH``.

    Returns
    -------
    Path
        The database file (``DIR/brdf.sqlite3`` for a directory). Nothing is created.
    """
    text = os.fspath(location)
    if text.startswith("sqlite://"):
        text = text[len("sqlite://") :]
        if not text:
            raise StorageError("sqlite:// URL names no path; expected sqlite:///path/to/dir")
    path = Path(text).expanduser()
    if path.suffix.lower() in _SQLITE_SUFFIXES and not path.is_dir():
        return path
    return path / DATABASE_FILENAME


def open_store(url_or_dir: str | os.PathLike[str], **options: Any) -> Store:
    """Open the store named by a data directory, database file or URL.

    Parameters
    ----------
    url_or_dir : str or path-like
        See the module docstring for the accepted forms.
    **options
        Passed to the backend (for SQLite: ``busy_timeout_s``, ``pool_size``,
        ``synchronous``, see `SQLiteStore`; for PostgreSQL: ``pool_min_size``,
        ``pool_max_size``, ``pool_timeout_s``, ``connect_timeout_s``,
        ``startup_timeout_s``, see `PostgresStore`).

    Returns
    -------
    Store
        An open store; call ``close()`` when done.

    Raises
    ------
    StorageError
        For an unsupported URL scheme.
    StorageUnavailableError
        If the database cannot be opened or reached.
    SchemaVersionError
        If the database was written by a newer schema.
    """
    text = os.fspath(url_or_dir)
    scheme, sep, _ = text.partition("://")
    if sep and scheme.lower().split("+")[0] in _POSTGRES_SCHEMES:
        from service.storage.postgres import PostgresStore

        return PostgresStore(text, **options)
    if sep and scheme.lower() != "sqlite":
        raise StorageError(
            f"unsupported storage URL scheme {scheme!r} in {text!r}; expected a data "
            "directory, a .sqlite3 file, sqlite:///path or postgresql://..."
        )
    from service.storage.sqlite import SQLiteStore

    return SQLiteStore(resolve_sqlite_path(text), **options)
