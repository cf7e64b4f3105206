"""Training from a named prior on a dome over HTTP: ``python -m benchmarks.bench_prior_training``.

Issue 18's speed goal, end to end: with m = 49 directional lights (`benchmarks.bench_fieldmaps`'
rig) on the 3-degree hemisphere domain (2353 directions), ``POST /v1/rigs/{id}/estimators``
with the named prior ``dielectrics`` times normals within 60 degrees (``--samples``
fields, 100,000 by default) and ``wiener``: the server makes the fields
(`models.sample_rows.SampleRows`), trains and stores the estimator. Starts the real
server (``python -m service``, one worker, `harness.process.ServerProcess`) with a fresh data
directory and ``BRDF_MAX_SAMPLE_VALUES`` raised to hold N n values (the default refuses
sets over 5e7 values), trains once to load the compiled loops and then ``--rounds`` more
times under other seeds of the normals (new estimator ids, so each is trained, not looked
up), and prints each request's wall time, the server process's CPU seconds over it (from
``/proc``) and the server's peak resident memory (``VmHWM``); never asserts (goal: < 10 s).

``--tree NAME=PATH`` (repeatable) also starts the server of another checkout (e.g.
``git worktree add /tmp/before main``), from its own directory, and alternates the rounds
between the trees in the same run, so load affects both alike.
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time
from collections.abc import Sequence
from contextlib import ExitStack
from pathlib import Path

import httpx

from benchmarks.baseline import guard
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


def _peak_mb(pid: int) -> float:
    """The process's peak resident memory (VmHWM) in MB."""
    with open(f"/proc/{pid}/status") as status:
        for line in status:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    return math.nan


def _trees(specs: Sequence[str]) -> dict[str, Path | None]:
    trees: dict[str, Path | None] = {"this": None}
    for spec in specs:
        name, sep, path = spec.partition("=")
        if not sep or not name or name in trees:
            raise SystemExit(f"--tree wants NAME=PATH with a new NAME, got {spec!r}")
        if not (Path(path) / "service" / "__main__.py").is_file():
            raise SystemExit(f"--tree {name}: {path!r} holds no service/__main__.py")
        trees[name] = Path(path).resolve()
    return trees


def _train(client: httpx.Client, server: ServerProcess, rig_id: str, seed: int,
           per_material: int) -> tuple[float, float, int]:  # fmt: skip
    """One training request: wall s, server CPU s, status."""
    assert server.process is not None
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
    if response.is_error:
        raise SystemExit(f"training answered {response.status_code}: {response.text}")
    return wall, cpu, response.status_code


def main(argv: Sequence[str] | None = None) -> None:
    """The command line."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--samples", type=int, default=100_000)
    parser.add_argument("--rounds", type=int, default=1)
    parser.add_argument("--tree", action="append", default=[], metavar="NAME=PATH")
    parser.add_argument(
        "--record-baseline",
        action="store_true",
        help="write this tree's last round into benchmarks/baseline.json (at a release)",
    )
    args = parser.parse_args(argv)
    trees = _trees(args.tree)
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
    with tempfile.TemporaryDirectory(prefix="bench-prior-") as data, ExitStack() as stack:
        servers, clients, rigs = {}, {}, {}
        for name, tree in trees.items():
            tree_env = env if tree is None else {**env, "PYTHONPATH": str(tree)}
            server = servers[name] = stack.enter_context(ServerProcess(
                os.path.join(data, name), workers=1, env=tree_env, ready_timeout_s=300.0,
                cwd=tree,
            ))  # fmt: skip
            client = clients[name] = stack.enter_context(
                httpx.Client(base_url=server.url, timeout=1800.0)
            )
            response = client.post("/v1/rigs", json=rig)
            response.raise_for_status()
            rigs[name] = response.json()["id"]
            n = response.json()["n"]
        for round_ in range(args.rounds + 1):
            what = "first (loads the compiled loops)" if round_ == 0 else f"round {round_}"
            for name in trees:
                wall, cpu, status = _train(clients[name], servers[name], rigs[name],
                                           round_ + 1, per_material)  # fmt: skip
                assert servers[name].process is not None
                peak = _peak_mb(servers[name].process.pid)
                if trees[name] is None:  # this tree
                    last = {"training over HTTP": (wall, "s"), "server CPU": (cpu, "s")}
                print(
                    f"{name}: POST /v1/rigs/{{id}}/estimators, {what}: "
                    f"{materials * per_material} fields of dielectrics x normals on n = {n} "
                    f"directions, m = {len(directions)}: {wall:.2f} s wall, {cpu:.2f} server "
                    f"CPU s, server peak RSS {peak:.0f} MB (goal < {GOAL_S:.0f} s); status "
                    f"{status}; load {os.getloadavg()[0]:.1f}"
                )
    if args.rounds > 0:
        settings = {"samples": args.samples}
        print("\n".join(guard("bench_prior_training", last, settings,
                               record=args.record_baseline)))  # fmt: skip


if __name__ == "__main__":
    main()
