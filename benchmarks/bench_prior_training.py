"""Training from a named prior on a dome over HTTP: ``python -m benchmarks.bench_prior_training``.

Issue 18's speed goal, end to end: with m = 49 directional lights (`benchmarks.bench_fieldmaps`'
rig) on the 3-degree hemisphere domain (2353 directions), ``POST /v1/rigs/{id}/estimators``
with the named prior ``dielectrics`` times normals within 60 degrees (``--samples``
fields, 100,000 by default) and ``wiener``: the server makes the fields
(`models.sample_sets.SampleSet.fields`), trains and stores the estimator. Starts the real
server (``python -m service``, one worker, `harness.process.ServerProcess`) with a fresh data
directory and ``BRDF_MAX_SAMPLE_VALUES`` raised to hold N n values (the default refuses
sets over 5e7 values), trains once to load the compiled loops and once more under
another seed of the normals (a new estimator id, so it is trained, not looked up), and
prints the request's wall time and the server process's CPU seconds over it (from
``/proc``), never asserts (goal: < 10 s).
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time
from collections.abc import Sequence

import httpx

from benchmarks.bench_fieldmaps import rig_directions
from harness.process import ServerProcess
from models.sample_sets import sample_set

__all__ = ["main"]

GOAL_S = 10.0


def _cpu_seconds(pid: int) -> float:
    """utime + stime of a process and its reaped children, in seconds."""
    with open(f"/proc/{pid}/stat") as stat:
        fields = stat.read().rsplit(")", 1)[1].split()
    return sum(int(x) for x in fields[11:15]) / os.sysconf("SC_CLK_TCK")


def main(argv: Sequence[str] | None = None) -> None:
    """The command line."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--samples", type=int, default=100_000)
    args = parser.parse_args(argv)
    materials = sample_set({"prior": "dielectrics"}).count
    per_material = max(1, math.ceil(args.samples / materials))
    directions = rig_directions()
    rig = {
        "label": "dome-49",
        "directions": {"hemisphere": {"resolution_deg": 3}},
        "illuminations": [{"directional": {"direction": d.tolist()}} for d in directions],
    }
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    env = {"BRDF_MAX_SAMPLE_VALUES": str(400_000_000), "BRDF_MAX_SAMPLES": str(1_000_000)}
    with (
        tempfile.TemporaryDirectory(prefix="bench-prior-") as data,
        ServerProcess(data, workers=1, env=env, ready_timeout_s=300.0) as server,
        httpx.Client(base_url=server.url, timeout=1800.0) as client,
    ):
        response = client.post("/v1/rigs", json=rig)
        response.raise_for_status()
        body = response.json()
        rig_id, n = body["id"], body["n"]
        assert server.process is not None
        for seed, what in ((1, "first (loads the compiled loops)"), (2, "second")):
            normals = {"max_tilt_deg": 60.0, "count": per_material, "seed": seed}
            request = {
                "method": "wiener",
                "samples": {"prior": "dielectrics", "normals": normals},
                "noise": {"relative": 0.02},
            }
            cpu = _cpu_seconds(server.process.pid)
            start = time.perf_counter()
            response = client.post(f"/v1/rigs/{rig_id}/estimators", json=request)
            wall = time.perf_counter() - start
            cpu = _cpu_seconds(server.process.pid) - cpu
            response.raise_for_status()
            print(
                f"POST /v1/rigs/{{id}}/estimators, {what}: {materials * per_material} fields "
                f"of dielectrics x normals on n = {n} directions, m = {len(directions)}: "
                f"{wall:.2f} s wall, {cpu:.2f} server CPU s (goal < {GOAL_S:.0f} s); status "
                f"{response.status_code}"
            )


if __name__ == "__main__":
    main()
