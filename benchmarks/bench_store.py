"""The stores' cost on the estimate request: ``python -m benchmarks.bench_store``.

Prints figures, never asserts on them. In one process, interleaved, best of ``--repeat``,
in microseconds of the calling thread's CPU time per call:

- ``cached lookup``: what an estimate request asks of its caches and store when the
  estimator is cached: ``ValueCache.get_or_load`` on a cache that follows
  ``store.deletions`` (the deletion counter is read before every cached lookup).
- ``deletions()``: the counter read alone; ``after a delete``: the same right after
  another connection deleted a row (SQLite then reads the counter row too).
- ``get_estimator``: the uncached load (row, arrays, SHA-256 checks), for scale.
- SQLite only, for reference: the counter row read on a plain ``sqlite3`` connection
  (what ``deletions()`` did before ``PRAGMA data_version``), ``PRAGMA data_version``
  alone, and the counter row read through a SQLAlchemy engine connection (what executing
  the cached path through SQLAlchemy's engine would cost).

The script uses only the stores' public interface, so the same file measures an older
tree: ``PYTHONPATH=OLD:OLD/client python benchmarks/bench_store.py`` (alternate runs of
both trees on a shared machine). ``--database-url postgresql://...`` measures a
PostgreSQL store too (its counter is kept by its LISTEN thread: no query).
"""

from __future__ import annotations

import argparse
import sqlite3
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from service.storage import (
    DATABASE_FILENAME,
    Store,
    StoredEstimator,
    StoredRig,
    open_store,
)
from service.storage.cache import ValueCache

RIG_ID = "r" * 64
ESTIMATOR_ID = "e" * 64
OTHER_ID = "o" * 64  # registered and deleted by another connection
#: The calling thread's CPU time: on a machine shared with other work, wall time would
#: measure the neighbours (the lookups are single-threaded and never wait for a lock here).
CLOCK = time.thread_time


def _fill(store: Store) -> None:
    rng = np.random.default_rng(0)
    definition = {"view_deg": 45.0, "angles_deg": [0.0, 10.0]}
    store.put_rig(StoredRig(RIG_ID, "bench", definition, "", rng.random((7, 90))))
    arrays = {"W": rng.random((90, 7)), "error_covariance": rng.random((90, 90))}
    store.put_estimator(StoredEstimator(ESTIMATOR_ID, RIG_ID, {}, {"kind": "linear"}, "", arrays))


def per_call_us(function: Callable[[], object], calls: int) -> float:
    """CPU time of this thread per call of ``function``, in microseconds, over ``calls``."""
    start = CLOCK()
    for _ in range(calls):
        function()
    return (CLOCK() - start) / calls * 1e6


def best_of(cases: dict[str, Callable[[], object]], calls: int, repeat: int) -> dict[str, float]:
    """Best per-call time of each case, the cases interleaved in every round."""
    best = dict.fromkeys(cases, float("inf"))
    for _ in range(repeat):
        for name, function in cases.items():
            best[name] = min(best[name], per_call_us(function, calls))
    return best


def store_cases(store: Store) -> dict[str, Callable[[], object]]:
    cache: ValueCache[object] = ValueCache(max_entries=8, max_bytes=2**30)
    cache.follow(store.deletions)
    cache.get_or_load(ESTIMATOR_ID, lambda: store.get_estimator(ESTIMATOR_ID))
    return {
        "cached lookup": lambda: cache.get_or_load(ESTIMATOR_ID, lambda: None),
        "deletions()": store.deletions,
        "get_estimator": lambda: store.get_estimator(ESTIMATOR_ID),
    }


def after_a_delete_us(store: Store, other: Store, calls: int, repeat: int) -> float:
    """``store.deletions()`` right after another connection deleted a row (untimed)."""
    best = float("inf")
    for _ in range(repeat):
        total = 0.0
        for _ in range(calls):
            other.put_rig(StoredRig(OTHER_ID, None, {}, "", np.zeros((1, 1))))
            other.delete_rig(OTHER_ID, cascade=False)
            start = CLOCK()
            store.deletions()
            total += CLOCK() - start
        best = min(best, total / calls * 1e6)
    return best


def sqlite_reference_cases(path: Path) -> dict[str, Callable[[], object]]:
    conn = sqlite3.connect(path, isolation_level=None, check_same_thread=False)
    cases: dict[str, Callable[[], object]] = {
        "sqlite3: counter row": lambda: conn.execute(
            "SELECT count FROM deletions WHERE id = 1"
        ).fetchone(),
        "sqlite3: PRAGMA data_version": lambda: conn.execute("PRAGMA data_version").fetchone(),
    }
    try:
        from sqlalchemy import create_engine, text
    except ImportError:
        return cases
    engine = create_engine(f"sqlite:///{path}")
    statement = text("SELECT count FROM deletions WHERE id = 1")

    def through_engine() -> object:
        with engine.connect() as connection:
            return connection.execute(statement).scalar()

    cases["SQLAlchemy engine: counter row"] = through_engine
    return cases


def run(label: str, store: Store, other: Store, calls: int, repeat: int, path: Path | None) -> None:
    _fill(store)
    cases = store_cases(store)
    if path is not None:
        cases.update(sqlite_reference_cases(path))
    uncached = cases.pop("get_estimator")
    figures = best_of(cases, calls, repeat)
    figures.update(best_of({"get_estimator": uncached}, max(calls // 50, 20), repeat))
    figures["deletions() after a delete"] = after_a_delete_us(store, other, 100, repeat)
    for name, value in figures.items():
        print(f"{label:10s} {name:34s} {value:10.2f} us")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=20000, help="calls per round")
    parser.add_argument("--repeat", type=int, default=7, help="rounds (best is printed)")
    parser.add_argument("--database-url", default="", help="also a PostgreSQL store")
    args = parser.parse_args(argv)
    with (
        tempfile.TemporaryDirectory() as scratch,
        open_store(scratch) as store,
        open_store(scratch, synchronous="OFF") as other,
    ):
        run("sqlite", store, other, args.calls, args.repeat, Path(scratch) / DATABASE_FILENAME)
    if args.database_url:
        with open_store(args.database_url) as store, open_store(args.database_url) as other:
            run("postgresql", store, other, args.calls, args.repeat, None)


if __name__ == "__main__":
    main()
