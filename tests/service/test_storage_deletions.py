"""SQLite's deletion counter (`SQLiteStore.deletions`) follows every commit of any process.

It reads the counter row only when ``PRAGMA data_version`` on its own connection moved,
which SQLite documents to happen whenever another connection committed: these tests
delete through another store in this process, through a plain connection in another
process, and from a forked child, and check that the counter read is the row's value.
"""

from __future__ import annotations

import os
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from service.storage import DATABASE_FILENAME, StorageUnavailableError, StoredRig
from service.storage.sqlite import SQLiteStore


def rig(rig_id: str) -> StoredRig:
    return StoredRig(rig_id, None, {"view_deg": 45.0}, "", np.eye(2))


def counter_row(path: Path) -> int:
    conn = sqlite3.connect(path)
    try:
        return conn.execute("SELECT count FROM deletions WHERE id = 1").fetchone()[0]
    finally:
        conn.close()


@pytest.fixture
def path(tmp_path: Path) -> Path:
    return tmp_path / DATABASE_FILENAME


def test_a_delete_by_another_store_moves_it_and_a_put_does_not(path: Path) -> None:
    with SQLiteStore(path) as store, SQLiteStore(path) as other:
        start = store.deletions()
        other.put_rig(rig("a"))
        assert store.deletions() == start  # a commit, but no delete
        other.delete_rig("a", cascade=False)
        assert store.deletions() == start + 1 == counter_row(path)
        store.put_rig(rig("b"))
        store.delete_rig("b", cascade=False)  # its own pool's connection, not the watcher
        assert store.deletions() == start + 2 == counter_row(path)


def test_a_delete_in_another_process_moves_it(path: Path) -> None:
    with SQLiteStore(path) as store:
        store.put_rig(rig("a"))
        start = store.deletions()
        script = (
            "import sqlite3, sys; c = sqlite3.connect(sys.argv[1], isolation_level=None); "
            "c.execute(\"DELETE FROM rigs WHERE id = 'a'\"); c.close()"
        )
        subprocess.run([sys.executable, "-c", script, str(path)], check=True, timeout=60)
        assert store.deletions() == start + 1 == counter_row(path)
        assert store.deletions() == start + 1


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork()")
def test_a_forked_child_reads_it_on_its_own_connection(path: Path) -> None:
    with SQLiteStore(path) as store, SQLiteStore(path) as other:
        store.put_rig(rig("a"))
        start = store.deletions()  # the parent's watcher is open now
        other.delete_rig("a", cascade=False)
        read, write = os.pipe()
        pid = os.fork()
        if pid == 0:  # the child: never returns into pytest
            try:
                os.write(write, str(store.deletions()).encode())
            finally:
                os._exit(0)
        os.close(write)
        with os.fdopen(read) as pipe:
            seen_by_child = int(pipe.read() or -1)
        os.waitpid(pid, 0)
        assert seen_by_child == start + 1
        assert store.deletions() == start + 1  # the parent's connection still works


def test_a_closed_store_refuses_it(path: Path) -> None:
    store = SQLiteStore(path)
    store.deletions()
    store.close()
    with pytest.raises(StorageUnavailableError, match="closed"):
        store.deletions()
