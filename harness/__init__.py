"""Harnesses of the tests and benchmarks: real processes started for them, not the service.

- `harness.process`: the real server process (`ServerProcess`) on a free loopback port,
  and the quickstart's rig and training grid (`patent_rig`, `ward_training_grid`).
- `harness.pgcluster`: a throwaway PostgreSQL server (`PostgresCluster`) of Debian's
  binaries, for the PostgreSQL store's tests and the scale-out benchmark.

Not part of any distribution: ``pyproject.toml`` installs ``models``, ``service`` and
``brdf_client`` only.
"""
