"""A data directory written by an earlier version opens and keeps everything it stored.

``data/datadir_9c28549.tar.gz`` is a data directory the service wrote at commit 9c28549
(the last version with two hand-written SQL stores), made through its HTTP API by
``data/make_datadir_9c28549.py``: two rigs, an estimator of each, one object with its
chunks, and what that version answered about them (``expected.json``). This version opens
it (SQLite schema 3, no migration) and, after the deletion counter is taken away, from
schema 2 (the migration to 3 runs), and must answer the same.
"""

from __future__ import annotations

import json
import math
import sqlite3
import tarfile
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.settings import Settings
from service.storage import DATABASE_FILENAME
from service.storage.sqlite import SCHEMA_VERSION

ARCHIVE = Path(__file__).parent / "data" / "datadir_9c28549.tar.gz"
#: float32 estimates of values of order 1-20 (JSON keeps float32's 7-8 digits)
RTOL = 1e-6


@pytest.fixture
def old(tmp_path: Path) -> tuple[Path, dict[str, Any]]:
    with tarfile.open(ARCHIVE) as archive:
        archive.extractall(tmp_path, filter="data")
    expected = json.loads((tmp_path / "expected.json").read_text())
    return tmp_path / "data", expected


def assert_same(actual: Any, expected: Any, where: str = "") -> None:
    """``actual`` answers what ``expected`` did: its keys (fields may be added), the same
    strings and integers, floats within `RTOL`."""
    if isinstance(expected, dict):
        assert isinstance(actual, dict), where
        for key, value in expected.items():
            assert key in actual, f"{where}.{key} is gone"
            assert_same(actual[key], value, f"{where}.{key}")
    elif isinstance(expected, list):
        assert isinstance(actual, list) and len(actual) == len(expected), where
        for index, (a, e) in enumerate(zip(actual, expected, strict=True)):
            assert_same(a, e, f"{where}[{index}]")
    elif isinstance(expected, float):
        assert math.isclose(actual, expected, rel_tol=RTOL, abs_tol=1e-12), (where, actual)
    else:
        assert actual == expected, where


def schema_version(data_dir: Path) -> int:
    conn = sqlite3.connect(data_dir / DATABASE_FILENAME)
    try:
        return conn.execute("PRAGMA user_version").fetchone()[0]
    finally:
        conn.close()


def back_to_schema_2(data_dir: Path) -> None:
    """Take away what schema 3 added (the deletion counter and its triggers)."""
    conn = sqlite3.connect(data_dir / DATABASE_FILENAME, isolation_level=None)
    try:
        for table in ("rigs", "estimators", "objects"):
            conn.execute(f"DROP TRIGGER {table}_deleted")
        conn.execute("DROP TABLE deletions")
        conn.execute("PRAGMA user_version = 2")
    finally:
        conn.close()


def assert_everything_served(client: TestClient, expected: dict[str, Any]) -> None:
    for kind in ("rigs", "estimators", "objects"):
        for stored_id, body in expected[kind].items():
            response = client.get(f"/v1/{kind}/{stored_id}")
            assert response.status_code == 200, response.text
            assert_same(response.json(), body, f"{kind}/{stored_id}")
    assert client.get("/v1/rigs").json()["total"] == len(expected["rigs"])
    assert client.get("/v1/objects").json()["total"] == len(expected["objects"])
    estimate = expected["estimate"]
    response = client.post(
        f"/v1/estimators/{estimate['estimator_id']}/estimate", json={"pixels": estimate["pixels"]}
    )
    assert response.status_code == 200, response.text
    assert_same(response.json(), estimate["response"], "estimate")
    # the object's chunks are read and verified against the checksums in its row
    response = client.get(expected["pixel"]["path"])
    assert response.status_code == 200, response.text
    assert_same(response.json(), expected["pixel"]["response"], "pixel")


def assert_deletes_hold(client: TestClient, expected: dict[str, Any]) -> None:
    (object_id,) = expected["objects"]
    estimator_id = expected["objects"][object_id]["estimator_id"]
    assert client.delete(f"/v1/estimators/{estimator_id}").status_code == 409  # in use
    assert client.delete(f"/v1/objects/{object_id}").status_code == 204
    assert client.delete(f"/v1/estimators/{estimator_id}").status_code == 204
    assert client.get(f"/v1/estimators/{estimator_id}").status_code == 404
    assert client.get(f"/v1/objects/{object_id}").status_code == 404


def test_the_archive_was_written_at_schema_3(old: tuple[Path, dict[str, Any]]) -> None:
    data_dir, _ = old
    assert schema_version(data_dir) == 3


@pytest.mark.parametrize("start", [3, 2])
def test_a_data_directory_of_9c28549_opens_with_everything(
    old: tuple[Path, dict[str, Any]], start: int
) -> None:
    data_dir, expected = old
    if start == 2:
        back_to_schema_2(data_dir)
    with TestClient(create_app(Settings(data_dir=data_dir))) as client:
        assert schema_version(data_dir) == SCHEMA_VERSION
        assert_everything_served(client, expected)
        assert_deletes_hold(client, expected)
    # and once more after a restart: what was kept is still there, the deletes hold
    with TestClient(create_app(Settings(data_dir=data_dir))) as client:
        assert len(client.get("/v1/rigs").json()["items"]) == len(expected["rigs"])
        assert client.get("/v1/objects").json()["total"] == 0
