"""Tests of the stores (`service.storage`) on real databases.

Every test that takes the ``backend`` or ``store`` fixture runs twice: on SQLite in
``tmp_path`` and on a fresh database of the throwaway PostgreSQL server
(``tests/conftest.py``). The rest are about SQLite only (its file, WAL, locks, URLs).
"""

from __future__ import annotations

import multiprocessing
import os
import socket
import sqlite3
import threading
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import psycopg
import pytest

from service.storage import (
    DATABASE_FILENAME,
    HasEstimatorsError,
    IntegrityError,
    NotFoundError,
    SchemaVersionError,
    StorageError,
    StorageUnavailableError,
    Store,
    StoredEstimator,
    StoredRig,
    open_store,
    resolve_sqlite_path,
)
from service.storage import postgres as postgres_store
from service.storage.codec import decode_array, encode_array, sha256_hex
from service.storage.postgres import PostgresStore
from service.storage.sqlite import SCHEMA_VERSION, SQLiteStore
from tests.service.conftest import STORE_KINDS

THREADS = 12
PROCESS_JOIN_TIMEOUT_S = 60


def make_H(m: int = 7, n: int = 11, seed: int = 0, dtype: type = np.float64) -> np.ndarray:
    return np.random.default_rng(seed).random((m, n)).astype(dtype)


def make_rig(rig_id: str = "rig-a", label: str | None = "dome A", **kwargs: object) -> StoredRig:
    return StoredRig(
        id=rig_id,
        label=label,
        definition={"view_deg": 45.0, "angles_deg": [0.0, 10.0], "sensitivity": 1.0},
        created_at=str(kwargs.get("created_at", "")),
        H=kwargs.get("H", make_H()),  # type: ignore[arg-type]
    )


def make_estimator(
    estimator_id: str = "est-a", rig_id: str = "rig-a", created_at: str = ""
) -> StoredEstimator:
    rng = np.random.default_rng(1)
    return StoredEstimator(
        id=estimator_id,
        rig_id=rig_id,
        request={"method": "wiener", "noise": {"relative": 0.02}},
        metadata={"kind": "linear", "method": "wiener", "summary": {"sample_count": 120}},
        created_at=created_at,
        arrays={
            "W": rng.standard_normal((11, 7)),
            "b": np.zeros(11),
            "error_covariance": rng.random((11, 11)).astype(np.float32),
        },
    )


def raw(store_dir: Path) -> sqlite3.Connection:
    """A plain sqlite3 connection to the store's file, to inspect or damage it."""
    return sqlite3.connect(store_dir / DATABASE_FILENAME, isolation_level=None)


def count_rows(store_dir: Path, table: str) -> int:
    conn = raw(store_dir)
    try:
        return conn.execute(f"SELECT count(*) FROM {table}").fetchone()[0]
    finally:
        conn.close()


def assert_bit_exact(actual: np.ndarray, expected: np.ndarray) -> None:
    assert actual.dtype == expected.dtype
    assert actual.shape == expected.shape
    assert actual.tobytes() == np.ascontiguousarray(expected).tobytes()


@pytest.fixture
def data_dir(tmp_path: Path) -> Path:
    return tmp_path / "data" / "nested"


class _FailingInserts:
    """Inserts the first array, then fails: the transaction must leave nothing behind."""

    def _insert_arrays(self, conn, kind, owner_id, encoded):  # type: ignore[no-untyped-def]
        super()._insert_arrays(conn, kind, owner_id, encoded[:1])  # type: ignore[misc]
        raise RuntimeError("injected failure between inserts")


class _CrashingInserts:
    """Inserts the first array, then the process dies without any cleanup."""

    def _insert_arrays(self, conn, kind, owner_id, encoded):  # type: ignore[no-untyped-def]
        super()._insert_arrays(conn, kind, owner_id, encoded[:1])  # type: ignore[misc]
        os._exit(3)


class _FailingSQLite(_FailingInserts, SQLiteStore):
    pass


class _FailingPostgres(_FailingInserts, PostgresStore):
    pass


class _CrashingSQLite(_CrashingInserts, SQLiteStore):
    pass


class _CrashingPostgres(_CrashingInserts, PostgresStore):
    pass


_STORE_CLASSES = {
    ("sqlite", "failing"): _FailingSQLite,
    ("postgresql", "failing"): _FailingPostgres,
    ("sqlite", "crashing"): _CrashingSQLite,
    ("postgresql", "crashing"): _CrashingPostgres,
}


@dataclass(frozen=True)
class Backend:
    """One store's database, opened through the store or directly (to inspect or damage it).

    SQL is written with ``?`` placeholders and the tables of both schemas (they match).
    """

    kind: str
    location: str

    def open(self, **options: object) -> Store:
        return open_store(self.location, **options)

    @property
    def schema_version(self) -> int:
        """The schema version this program writes for this kind (each store has its own)."""
        return SCHEMA_VERSION if self.kind == "sqlite" else postgres_store.SCHEMA_VERSION

    def open_as(self, behaviour: str) -> Store:
        """A store of this kind whose array inserts misbehave (``failing``/``crashing``)."""
        cls = _STORE_CLASSES[(self.kind, behaviour)]
        target = resolve_sqlite_path(self.location) if self.kind == "sqlite" else self.location
        return cls(target)

    def _connect(self):  # type: ignore[no-untyped-def]
        if self.kind == "sqlite":
            return sqlite3.connect(resolve_sqlite_path(self.location), isolation_level=None)
        return psycopg.connect(self.location, autocommit=True)

    def execute(self, sql: str, *params: object) -> int:
        """Run one statement; return its row count."""
        if self.kind == "postgresql":
            sql = sql.replace("?", "%s")
        conn = self._connect()
        try:
            return conn.execute(sql, params).rowcount
        finally:
            conn.close()

    def fetch_one(self, sql: str, *params: object) -> tuple:
        if self.kind == "postgresql":
            sql = sql.replace("?", "%s")
        conn = self._connect()
        try:
            return tuple(conn.execute(sql, params).fetchone())
        finally:
            conn.close()

    def count_rows(self, table: str) -> int:
        return int(self.fetch_one(f"SELECT count(*) FROM {table}")[0])

    def set_schema_version(self, version: int) -> None:
        if self.kind == "sqlite":
            self.execute(f"PRAGMA user_version = {version}")
        else:
            self.execute("UPDATE brdf_schema SET version = ?", version)


@pytest.fixture(params=STORE_KINDS)
def backend(request: pytest.FixtureRequest, data_dir: Path) -> Backend:
    if request.param == "postgresql":
        return Backend("postgresql", request.getfixturevalue("postgres_url"))
    return Backend("sqlite", str(data_dir))


@pytest.fixture
def store(backend: Backend) -> Iterator[Store]:
    opened = backend.open()
    yield opened
    opened.close()


@pytest.fixture
def sqlite_store(data_dir: Path) -> Iterator[SQLiteStore]:
    opened = SQLiteStore(data_dir / DATABASE_FILENAME)
    yield opened
    opened.close()


class TestOpenStore:
    def test_directory_is_created_with_the_database_in_wal_mode(self, data_dir: Path) -> None:
        with open_store(data_dir) as opened:
            assert isinstance(opened, Store)
            assert opened.path == data_dir / DATABASE_FILENAME
        conn = raw(data_dir)
        try:
            assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
            assert conn.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
        finally:
            conn.close()

    def test_foreign_keys_are_on_in_store_connections(self, sqlite_store: Store) -> None:
        with sqlite_store._session(write=False) as conn:
            assert conn.execute("PRAGMA foreign_keys").fetchone()[0] == 1

    @pytest.mark.parametrize(
        ("location", "expected"),
        [
            ("sqlite:///srv/data", Path("/srv/data") / DATABASE_FILENAME),
            ("/srv/data/brdf.db", Path("/srv/data/brdf.db")),
            ("sqlite:///srv/x.sqlite3", Path("/srv/x.sqlite3")),
            ("data", Path("data") / DATABASE_FILENAME),
        ],
    )
    def test_locations_resolve(self, location: str, expected: Path) -> None:
        assert resolve_sqlite_path(location) == expected

    def test_sqlite_url_opens(self, tmp_path: Path) -> None:
        with open_store(f"sqlite://{tmp_path}/d") as opened:
            opened.put_rig(make_rig())
        assert (tmp_path / "d" / DATABASE_FILENAME).is_file()

    def test_postgresql_url_opens_the_postgres_store(self, postgres_url: str) -> None:
        with open_store(postgres_url, pool_max_size=2) as opened:
            assert isinstance(opened, PostgresStore)
            assert isinstance(opened, Store)
            opened.put_rig(make_rig())
        with open_store(postgres_url.replace("postgresql://", "postgres://")) as again:
            assert again.get_rig("rig-a").label == "dome A"

    def test_unreachable_postgresql_is_unavailable_naming_it_without_password(self) -> None:
        with socket.socket() as probe:  # a port that nothing listens on
            probe.bind(("127.0.0.1", 0))
            port = probe.getsockname()[1]
        url = f"postgresql://brdf:s3cret@127.0.0.1:{port}/brdf"
        with pytest.raises(StorageUnavailableError, match="did not answer") as error:
            open_store(url, startup_timeout_s=0.5)
        assert "s3cret" not in str(error.value)
        assert f"127.0.0.1:{port}/brdf" in str(error.value)

    def test_bad_postgres_pool_options_are_refused(self) -> None:
        with pytest.raises(ValueError, match="pool_max_size"):
            PostgresStore("postgresql://u@127.0.0.1/db", pool_min_size=4, pool_max_size=2)

    def test_unknown_scheme_is_refused(self) -> None:
        with pytest.raises(StorageError, match="unsupported storage URL scheme 'redis'"):
            open_store("redis://localhost")

    def test_bad_options_are_refused(self, data_dir: Path) -> None:
        with pytest.raises(ValueError, match="pool_size"):
            open_store(data_dir, pool_size=0)
        with pytest.raises(ValueError, match="synchronous"):
            open_store(data_dir, synchronous="SOMETIMES")

    def test_many_threads_opening_a_new_database_at_once(self, data_dir: Path) -> None:
        barrier = threading.Barrier(THREADS)

        def open_and_put(_: int) -> bool:
            barrier.wait()
            with open_store(data_dir) as opened:
                return opened.put_rig(make_rig())[1]

        with ThreadPoolExecutor(THREADS) as pool:
            created = list(pool.map(open_and_put, range(THREADS)))
        assert created.count(True) == 1
        assert count_rows(data_dir, "rigs") == 1


class TestRoundtrip:
    @pytest.mark.parametrize("dtype", [np.float32, np.float64])
    def test_rig_matrix_is_bit_exact(self, store: Store, dtype: type) -> None:
        H = make_H(dtype=dtype)
        H[0, :4] = [np.nan, -0.0, np.inf, np.finfo(dtype).smallest_subnormal]
        stored, created = store.put_rig(make_rig(H=H))
        assert created
        fetched = store.get_rig("rig-a")
        assert_bit_exact(fetched.H, H)
        assert fetched == stored
        assert fetched.definition == make_rig().definition
        assert fetched.label == "dome A"

    def test_fortran_order_and_big_endian_keep_values_and_dtype(self, store: Store) -> None:
        H = np.asfortranarray(make_H()).astype(">f8")
        fetched = store.put_rig(make_rig(H=H))[0]
        assert fetched.H.dtype == np.dtype(">f8")
        np.testing.assert_array_equal(fetched.H, H)

    def test_estimator_arrays_and_json_are_exact(self, store: Store) -> None:
        store.put_rig(make_rig())
        est = make_estimator()
        stored, created = store.put_estimator(est)
        assert created
        fetched = store.get_estimator("est-a")
        assert fetched == stored
        assert set(fetched.arrays) == {"W", "b", "error_covariance"}
        for name, array in est.arrays.items():
            assert_bit_exact(fetched.arrays[name], array)
        assert fetched.request == est.request
        assert fetched.metadata == est.metadata
        assert fetched.rig_id == "rig-a"

    def test_loaded_arrays_are_read_only(self, store: Store) -> None:
        rig = store.put_rig(make_rig())[0]
        with pytest.raises(ValueError, match="read-only"):
            rig.H[0, 0] = 1.0

    def test_numpy_scalars_in_metadata_become_json_numbers(self, store: Store) -> None:
        store.put_rig(make_rig())
        est = make_estimator()
        metadata = {"summary": {"count": np.int64(3), "cond": np.float32(2.5)}, "kind": "x"}
        stored, _ = store.put_estimator(
            StoredEstimator(est.id, est.rig_id, est.request, metadata, "", est.arrays)
        )
        assert stored.metadata == {"summary": {"count": 3, "cond": 2.5}, "kind": "x"}

    def test_unserialisable_metadata_is_refused_and_nothing_stored(
        self, store: Store, backend: Backend
    ) -> None:
        store.put_rig(make_rig())
        est = make_estimator()
        bad = StoredEstimator(est.id, est.rig_id, est.request, {"x": object()}, "", est.arrays)
        with pytest.raises(StorageError, match="metadata of estimator 'est-a' cannot be stored"):
            store.put_estimator(bad)
        assert backend.count_rows("estimators") == 0

    def test_object_arrays_are_refused(self, store: Store, backend: Backend) -> None:
        with pytest.raises(StorageError, match="array 'H' has dtype object"):
            store.put_rig(make_rig(H=np.array([[1, None]], dtype=object)))
        assert backend.count_rows("rigs") == 0

    def test_created_at_is_normalised_to_utc(self, store: Store) -> None:
        stored = store.put_rig(make_rig(created_at="2026-01-02T12:00:00+09:00"))[0]
        assert stored.created_at == "2026-01-02T03:00:00.000000Z"

    def test_naive_created_at_is_refused(self, store: Store) -> None:
        with pytest.raises(ValueError, match="no time zone"):
            store.put_rig(make_rig(created_at="2026-01-02T12:00:00"))

    def test_unknown_ids_raise_not_found(self, store: Store) -> None:
        with pytest.raises(NotFoundError, match="no rig with id 'nope'") as rig_error:
            store.get_rig("nope")
        assert (rig_error.value.kind, rig_error.value.id) == ("rig", "nope")
        with pytest.raises(NotFoundError) as est_error:
            store.get_estimator("nope")
        assert est_error.value.kind == "estimator"

    def test_estimator_of_an_unknown_rig_is_not_found(self, store: Store, backend: Backend) -> None:
        with pytest.raises(NotFoundError) as error:
            store.put_estimator(make_estimator(rig_id="missing"))
        assert (error.value.kind, error.value.id) == ("rig", "missing")
        assert backend.count_rows("estimators") == 0


class TestIdempotentPut:
    def test_second_put_returns_the_first_row(self, store: Store) -> None:
        first, created_first = store.put_rig(make_rig(label="first"))
        second, created_second = store.put_rig(
            make_rig(label="second", H=make_H(seed=5), created_at="2030-01-01T00:00:00Z")
        )
        assert (created_first, created_second) == (True, False)
        assert second == first
        assert second.label == "first"
        assert_bit_exact(second.H, make_H())

    def test_second_estimator_put_returns_the_first_row(self, store: Store) -> None:
        store.put_rig(make_rig())
        first, created_first = store.put_estimator(make_estimator())
        second, created_second = store.put_estimator(
            make_estimator(created_at="2030-01-01T00:00:00Z")
        )
        assert (created_first, created_second) == (True, False)
        assert second == first

    def test_concurrent_rig_puts_from_threads(self, store: Store, backend: Backend) -> None:
        barrier = threading.Barrier(THREADS)

        def put(index: int) -> tuple[StoredRig, bool]:
            barrier.wait()
            return store.put_rig(make_rig(label=f"client {index}"))

        with ThreadPoolExecutor(THREADS) as pool:
            results = list(pool.map(put, range(THREADS)))
        assert [created for _, created in results].count(True) == 1
        winner = next(rig for rig, created in results if created)
        assert all(rig == winner for rig, _ in results)
        assert backend.count_rows("rigs") == 1
        assert backend.count_rows("rig_arrays") == 1

    def test_concurrent_estimator_puts_from_threads(self, store: Store, backend: Backend) -> None:
        store.put_rig(make_rig())
        barrier = threading.Barrier(THREADS)

        def put(_: int) -> tuple[StoredEstimator, bool]:
            barrier.wait()
            return store.put_estimator(make_estimator())

        with ThreadPoolExecutor(THREADS) as pool:
            results = list(pool.map(put, range(THREADS)))
        assert [created for _, created in results].count(True) == 1
        assert all(est == results[0][0] for est, _ in results)
        assert backend.count_rows("estimators") == 1
        assert backend.count_rows("estimator_arrays") == 3

    def test_concurrent_puts_from_two_processes(self, backend: Backend) -> None:
        context = multiprocessing.get_context("spawn")
        barrier = context.Barrier(2)
        results = context.Queue()
        processes = [
            context.Process(target=_put_rig_in_process, args=(backend.location, barrier, results))
            for _ in range(2)
        ]
        for process in processes:
            process.start()
        for process in processes:
            process.join(PROCESS_JOIN_TIMEOUT_S)
        outcomes = [results.get(timeout=5) for _ in processes]
        assert all(process.exitcode == 0 for process in processes), outcomes
        assert sorted(created for created, _ in outcomes) == [False, True]
        assert outcomes[0][1] == outcomes[1][1]  # the same stored label for both
        assert backend.count_rows("rigs") == 1


def _put_rig_in_process(location: str, barrier: object, results: object) -> None:
    with open_store(location) as opened:
        barrier.wait(timeout=30)  # type: ignore[attr-defined]
        stored, created = opened.put_rig(make_rig(label=f"process {os.getpid()}"))
        results.put((created, stored.label))  # type: ignore[attr-defined]


class TestRestart:
    def test_reopened_store_serves_everything(self, backend: Backend) -> None:
        with backend.open() as first:
            rig = first.put_rig(make_rig())[0]
            est = first.put_estimator(make_estimator())[0]
        with backend.open() as second:
            assert second.get_rig(rig.id) == rig
            assert second.get_estimator(est.id) == est
            assert second.list_rigs(10, 0) == ([rig], 1)

    def test_closed_store_is_unavailable(self, backend: Backend) -> None:
        opened = backend.open()
        opened.ping()
        opened.close()
        with pytest.raises(StorageUnavailableError, match="closed"):
            opened.get_rig("rig-a")
        with pytest.raises(StorageUnavailableError):
            opened.ping()


class TestIntegrity:
    def _poke(self, backend: Backend, sql: str, *params: object) -> None:
        assert backend.execute(sql, *params) == 1

    def test_flipped_bit_in_estimator_matrix(self, store: Store, backend: Backend) -> None:
        store.put_rig(make_rig())
        store.put_estimator(make_estimator())
        blob = bytearray(backend.fetch_one("SELECT npy FROM estimator_arrays WHERE name = 'W'")[0])
        blob[-1] ^= 0x01  # one bit of the last value: still a valid .npy, wrong numbers
        self._poke(backend, "UPDATE estimator_arrays SET npy = ? WHERE name = 'W'", bytes(blob))
        with pytest.raises(IntegrityError, match="array 'W' of estimator 'est-a'") as error:
            store.get_estimator("est-a")
        assert (error.value.kind, error.value.id, error.value.array_name) == (
            "estimator",
            "est-a",
            "W",
        )
        with pytest.raises(IntegrityError):
            store.list_estimators("rig-a", 10, 0)

    def test_corrupted_rig_matrix_and_digest(self, store: Store, backend: Backend) -> None:
        store.put_rig(make_rig())
        self._poke(backend, "UPDATE rig_arrays SET sha256 = ?", "0" * 64)
        with pytest.raises(IntegrityError, match="array 'H' of rig 'rig-a' is corrupted"):
            store.get_rig("rig-a")
        with pytest.raises(IntegrityError):
            store.list_rigs(10, 0)

    def test_missing_rig_matrix(self, store: Store, backend: Backend) -> None:
        store.put_rig(make_rig())
        self._poke(backend, "DELETE FROM rig_arrays")
        with pytest.raises(IntegrityError, match="missing"):
            store.get_rig("rig-a")

    def test_malformed_json_metadata(self, store: Store, backend: Backend) -> None:
        store.put_rig(make_rig())
        store.put_estimator(make_estimator())
        self._poke(backend, "UPDATE estimators SET metadata = ?", '{"kind": "lin')
        with pytest.raises(IntegrityError, match="JSON field 'metadata' of estimator 'est-a'"):
            store.get_estimator("est-a")

    def test_malformed_npy_with_matching_digest(self) -> None:
        encoded = encode_array("W", np.eye(2))
        truncated = encoded.npy[:-3]
        with pytest.raises(IntegrityError, match=r"not a valid \.npy"):
            decode_array(truncated, sha256_hex(truncated), "estimator", "e", "W")


def _crash_during_put(kind: str, location: str) -> None:
    Backend(kind, location).open_as("crashing").put_estimator(make_estimator())


class TestAtomicWrites:
    def test_failure_between_inserts_leaves_no_row(self, backend: Backend) -> None:
        with backend.open_as("failing") as failing:
            with pytest.raises(RuntimeError, match="injected"):
                failing.put_rig(make_rig())
            assert backend.count_rows("rigs") == 0
            assert backend.count_rows("rig_arrays") == 0
            with pytest.raises(NotFoundError):
                failing.get_rig("rig-a")
        with backend.open() as healthy:
            assert healthy.put_rig(make_rig())[1]
            with backend.open_as("failing") as failing, pytest.raises(RuntimeError):
                failing.put_estimator(make_estimator())
            assert backend.count_rows("estimators") == 0
            assert backend.count_rows("estimator_arrays") == 0
            assert healthy.put_estimator(make_estimator())[1]

    def test_process_crash_mid_write_leaves_no_row(self, backend: Backend) -> None:
        with backend.open() as opened:
            opened.put_rig(make_rig())
        context = multiprocessing.get_context("spawn")
        process = context.Process(target=_crash_during_put, args=(backend.kind, backend.location))
        process.start()
        process.join(PROCESS_JOIN_TIMEOUT_S)
        assert process.exitcode == 3
        with backend.open() as reopened:
            with pytest.raises(NotFoundError):
                reopened.get_estimator("est-a")
            assert backend.count_rows("estimator_arrays") == 0
            assert reopened.put_estimator(make_estimator())[1]

    def test_write_lock_held_elsewhere_is_unavailable(self, data_dir: Path) -> None:
        with open_store(data_dir, busy_timeout_s=0.2) as opened:
            blocker = raw(data_dir)
            blocker.execute("BEGIN IMMEDIATE")
            try:
                with pytest.raises(StorageUnavailableError, match="locked"):
                    opened.put_rig(make_rig())
                # Reads still work under WAL while another writer holds the lock.
                assert opened.list_rigs(10, 0) == ([], 0)
            finally:
                blocker.execute("ROLLBACK")
                blocker.close()
            assert opened.put_rig(make_rig())[1]


class TestDelete:
    def test_rig_with_estimators_is_refused_unless_cascade(
        self, store: Store, backend: Backend
    ) -> None:
        store.put_rig(make_rig())
        store.put_estimator(make_estimator("e1"))
        store.put_estimator(make_estimator("e2"))
        with pytest.raises(HasEstimatorsError, match="still has 2 estimator") as error:
            store.delete_rig("rig-a", cascade=False)
        assert (error.value.rig_id, error.value.count) == ("rig-a", 2)
        assert store.get_rig("rig-a").id == "rig-a"
        assert store.list_estimators("rig-a", 10, 0)[1] == 2
        store.delete_rig("rig-a", cascade=True)
        for table in ("rigs", "rig_arrays", "estimators", "estimator_arrays"):
            assert backend.count_rows(table) == 0
        with pytest.raises(NotFoundError):
            store.get_estimator("e1")

    def test_rig_without_estimators(self, store: Store) -> None:
        store.put_rig(make_rig())
        store.delete_rig("rig-a", cascade=False)
        with pytest.raises(NotFoundError):
            store.get_rig("rig-a")
        with pytest.raises(NotFoundError):
            store.delete_rig("rig-a", cascade=True)

    def test_estimator(self, store: Store, backend: Backend) -> None:
        store.put_rig(make_rig())
        store.put_estimator(make_estimator())
        store.delete_estimator("est-a")
        assert backend.count_rows("estimator_arrays") == 0
        with pytest.raises(NotFoundError) as error:
            store.delete_estimator("est-a")
        assert error.value.kind == "estimator"
        store.delete_rig("rig-a", cascade=False)

    def test_deleted_estimator_can_be_stored_again(self, store: Store) -> None:
        store.put_rig(make_rig())
        store.put_estimator(make_estimator())
        store.delete_estimator("est-a")
        assert store.put_estimator(make_estimator())[1]


class TestPagination:
    def test_rigs_in_created_then_id_order(self, store: Store) -> None:
        stamps = {
            "r3": "2026-01-01T00:00:02Z",
            "r1": "2026-01-01T00:00:03Z",
            "r2": "2026-01-01T00:00:02Z",  # same time as r3: the id breaks the tie
            "r0": "2026-01-01T00:00:04Z",
            "r4": "2026-01-01T00:00:01Z",
        }
        for rig_id, stamp in stamps.items():
            store.put_rig(make_rig(rig_id, created_at=stamp))
        expected = ["r4", "r2", "r3", "r1", "r0"]
        pages = [store.list_rigs(2, offset) for offset in (0, 2, 4, 6)]
        assert [[rig.id for rig in page] for page, _ in pages] == [
            expected[0:2],
            expected[2:4],
            expected[4:],
            [],
        ]
        assert {total for _, total in pages} == {5}
        assert store.list_rigs(0, 0) == ([], 5)

    def test_estimators_of_one_rig(self, store: Store) -> None:
        store.put_rig(make_rig("rig-a"))
        store.put_rig(make_rig("rig-b"))
        for index in range(4):
            store.put_estimator(
                make_estimator(f"a{index}", "rig-a", f"2026-01-01T00:00:0{4 - index}Z")
            )
        store.put_estimator(make_estimator("b0", "rig-b"))
        page, total = store.list_estimators("rig-a", 3, 1)
        assert total == 4
        assert [est.id for est in page] == ["a2", "a1", "a0"]
        assert all(set(est.arrays) == {"W", "b", "error_covariance"} for est in page)
        assert store.list_estimators("rig-b", 10, 0)[1] == 1

    def test_estimators_of_unknown_rig(self, store: Store) -> None:
        with pytest.raises(NotFoundError):
            store.list_estimators("nope", 10, 0)

    @pytest.mark.parametrize(("limit", "offset"), [(-1, 0), (10, -1), (1.5, 0), (True, 0)])
    def test_bad_page_is_refused(self, store: Store, limit: object, offset: object) -> None:
        with pytest.raises(ValueError, match="non-negative integer"):
            store.list_rigs(limit, offset)  # type: ignore[arg-type]


class TestSchemaVersion:
    def test_newer_schema_is_refused(self, backend: Backend) -> None:
        backend.open().close()
        version = backend.schema_version
        backend.set_schema_version(version + 1)
        with pytest.raises(SchemaVersionError, match="supports up to version") as error:
            backend.open()
        assert (error.value.found, error.value.supported) == (version + 1, version)

    def test_schema_changed_under_a_running_store_fails_readiness(
        self, store: Store, backend: Backend
    ) -> None:
        store.ping()
        backend.set_schema_version(backend.schema_version + 1)
        with pytest.raises(StorageUnavailableError, match="schema version"):
            store.ping()

    def test_foreign_database_without_version_is_refused(self, backend: Backend) -> None:
        if backend.kind == "sqlite":
            Path(backend.location).mkdir(parents=True)
        backend.execute("CREATE TABLE rigs (something TEXT)")
        with pytest.raises(StorageError, match=r"already exists|no schema version"):
            backend.open()
