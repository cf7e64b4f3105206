"""Fixtures shared by every test package: a throwaway PostgreSQL server.

- ``postgres_cluster`` (session): one `harness.pgcluster.PostgresCluster` for the whole
  run, started on first use and removed at the end. Where no PostgreSQL can be had at all
  (no server binaries, no unprivileged account to run them as), every test that needs it
  is skipped with a message that says so in the summary; set ``BRDF_REQUIRE_POSTGRES=1``
  to make that an error instead (scripts/setup-postgres installs the server).
- ``postgres_url``: a fresh, empty database on it for one test (dropped afterwards).
"""

from __future__ import annotations

import itertools
import os
import sys
from collections.abc import Iterator

import pytest

from harness.pgcluster import PostgresCluster, PostgresUnavailable

_database_numbers = itertools.count()


@pytest.fixture(scope="session")
def postgres_cluster() -> Iterator[PostgresCluster]:
    try:
        cluster = PostgresCluster()
    except PostgresUnavailable as exc:
        message = f"NO POSTGRESQL HERE, its tests are SKIPPED: {exc}"
        if os.environ.get("BRDF_REQUIRE_POSTGRES") == "1":
            pytest.fail(message)
        print(f"\n!!! {message}", file=sys.stderr)
        pytest.skip(message)
    try:
        cluster.start()
        yield cluster
    finally:
        cluster.cleanup()


@pytest.fixture
def postgres_url(postgres_cluster: PostgresCluster) -> Iterator[str]:
    name = f"test_{os.getpid()}_{next(_database_numbers)}"
    url = postgres_cluster.create_database(name)
    yield url
    postgres_cluster.drop_database(name, wait=False)  # in the background: saves 0.1 s
