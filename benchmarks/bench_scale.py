"""Scale-out benchmark: ``python -m benchmarks.bench_scale`` (figures printed, never asserted).

Prints, on this machine:

1. estimation requests/s over ``.npy`` (10,000 float32 pixels per request, the lean
   `http.client` poster of `benchmarks.bench_http`) with 1 replica on SQLite, 1 replica on
   PostgreSQL and 3 replicas on one PostgreSQL database (one client process per replica,
   all at once; the replicas' cached estimators answer, so this shows the HTTP tier);
2. registrations/s and trainings/s on each store (distinct rigs and requests, one client,
   so each one is computed and written once);
3. objects/s of ``brdf-ingest`` over 50 synthetic objects: through the service (HTTP,
   ``--parallel 2``) against ``--dask local:2`` (cluster start included, and without it).

PostgreSQL is a throwaway server (`harness.pgcluster.PostgresCluster`) started for the
run. Every ratio is against a baseline measured in the same process.
"""

from __future__ import annotations

import argparse
import contextlib
import multiprocessing
import os
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.bench_http import _LeanPoster, _pixels
from brdf_client.client import BRDFClient
from brdf_client.ingest import ingest
from harness.pgcluster import PostgresCluster
from harness.process import ServerProcess, patent_rig, ward_training_grid
from models.grid import AngleGrid
from models.reflectance import sample_brdfs

__all__ = ["main"]

NPY = "application/x-npy"
_SMALL_GRID = {"rho_d": [0.1, 0.4, 0.7], "rho_s": [0.05, 0.2, 0.5], "alpha": [0.1, 0.2, 0.3]}


def _lean_client(
    url: str, path: str, body: bytes, seconds: float, barrier: Any, results: Any
) -> None:
    """One client process: warm up, wait for the others, post back to back.

    Puts ``(calls, seconds)`` on ``results``, or ``(0, error text)`` when it failed, so
    that the parent never waits for a client that died.
    """
    try:
        poster = _warm_poster(url, path, body)
        barrier.wait(timeout=120.0)
        calls, started = 0, time.perf_counter()
        while time.perf_counter() - started < seconds:
            poster()
            calls += 1
        results.put((calls, time.perf_counter() - started))
        poster.close()
    except Exception as exc:
        results.put((0, f"{type(exc).__name__}: {exc}"))
        with contextlib.suppress(threading.BrokenBarrierError, RuntimeError):
            barrier.abort()


def _warm_poster(url: str, path: str, body: bytes, attempts: int = 5) -> _LeanPoster:
    """A poster whose first request was answered (a fresh connection was seen refused)."""
    for attempt in range(attempts):
        poster = _LeanPoster(url, path, body, NPY)
        try:
            poster()
            return poster
        except OSError:
            poster.close()
            if attempt == attempts - 1:
                raise
            time.sleep(0.5)
    raise AssertionError("unreachable")


def _estimate_rate(urls: Sequence[str], path: str, body: bytes, seconds: float) -> float:
    """Aggregate req/s of one lean client process per URL, all posting at once."""
    context = multiprocessing.get_context("spawn")
    barrier = context.Barrier(len(urls))
    results = context.Queue()
    processes = [
        context.Process(target=_lean_client, args=(url, path, body, seconds, barrier, results))
        for url in urls
    ]
    for process in processes:
        process.start()
    outcomes = [results.get(timeout=seconds + 300.0) for _ in processes]
    for process in processes:
        process.join(30.0)
    failures = [str(elapsed) for calls, elapsed in outcomes if isinstance(elapsed, str)]
    if failures:
        raise RuntimeError(f"a client failed: {failures[0]}")
    return sum(calls for calls, _ in outcomes) / max(elapsed for _, elapsed in outcomes)


def _rate(operation: Callable[[int], object], seconds: float, min_calls: int = 5) -> float:
    """Calls/s of ``operation(i)`` with a new ``i`` each call, for at least ``seconds``."""
    calls, started = 0, time.perf_counter()
    while calls < min_calls or time.perf_counter() - started < seconds:
        operation(calls)
        calls += 1
    return calls / (time.perf_counter() - started)


def _servers(count: int, data_dir: str, database_url: str | None) -> list[ServerProcess]:
    env = {"BRDF_DATABASE_URL": database_url} if database_url else {}
    servers = [ServerProcess(data_dir, env=env, ready_timeout_s=120.0) for _ in range(count)]
    for server in servers:
        server.start()
    return servers


def _store_figures(
    label: str, urls: list[str], pixels: int, seconds: float, seed: int
) -> dict[str, float]:
    """Estimation, registration and training rates of one store (servers already up)."""
    rig = patent_rig()
    training = ward_training_grid()
    request = {
        "method": "wiener",
        "samples": {"model": "ward", "parameters": training},
        "noise": {"relative": 0.02},
    }
    with BRDFClient(urls[0], retries=0, timeout=120.0) as client:
        rig_id = client.register_rig(rig).id
        estimator_id = client.train_estimator(rig_id, request).id
        H = client.system_matrix(rig_id)
        grid = AngleGrid.from_spec(rig["angles_deg"])
        samples = sample_brdfs("ward", grid, rig["view_deg"], training)
        body = _npy(_pixels(H, samples, pixels, seed).astype(np.float32))
        path = f"/v1/estimators/{estimator_id}/estimate"
        figures = {"estimate, 1 replica": _estimate_rate(urls[:1], path, body, seconds)}
        if len(urls) > 1:
            figures[f"estimate, {len(urls)} replicas"] = _estimate_rate(urls, path, body, seconds)

        def register(i: int) -> None:
            client.register_rig({**rig, "view_deg": 30.0 + 1e-3 * (i + 1), "label": label})

        def train(i: int) -> None:
            client.train_estimator(
                rig_id,
                {
                    "method": "wiener",
                    "samples": {"model": "ward", "parameters": _SMALL_GRID},
                    "noise": {"relative": 0.01 + 1e-5 * (i + 1)},
                },
            )

        figures["registrations"] = _rate(register, seconds)
        figures["trainings"] = _rate(train, seconds)
    return figures


def _npy(array: np.ndarray) -> bytes:
    import io

    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=False)
    return buffer.getvalue()


def _archive(root: Path, count: int, m: int, size: int, seed: int) -> None:
    """``count`` object folders of m 16-bit TIFF frames (size x size) of a diffuse scene."""
    import tifffile

    rng = np.random.default_rng(seed)
    for index in range(count):
        folder = root / f"object-{index:03d}"
        folder.mkdir(parents=True)
        albedo = rng.uniform(0.2, 0.8, (size, size))
        for i in range(m):
            frame = np.clip(albedo * 20000 * (0.6 + 0.4 * i / m), 0, 65535).astype(np.uint16)
            tifffile.imwrite(folder / f"frame_{i + 1:02d}.tif", frame)


def _ingest_figures(url: str, count: int, size: int, workers: int, seed: int) -> dict[str, float]:
    from service.dask_ingest import connect, ingest_on_dask

    rig = patent_rig()
    request = {
        "method": "wiener",
        "samples": {"model": "ward", "parameters": _SMALL_GRID},
        "noise": {"relative": 0.02},
    }
    figures: dict[str, float] = {}
    with (
        tempfile.TemporaryDirectory(prefix="brdf-bench-ingest-") as folder,
        BRDFClient(url, retries=1, timeout=300.0) as client,
    ):
        root = Path(folder) / "archive"
        _archive(root, count, len(rig["illuminations"]), size, seed)
        estimator_id = client.train_estimator(client.register_rig(rig).id, request).id
        started = time.perf_counter()
        summary = ingest(
            root, client, estimator_id, output_dir=Path(folder) / "http", parallel=2,
            progress=False,
        )  # fmt: skip
        figures["brdf-ingest over HTTP (--parallel 2)"] = len(summary.done) / (
            time.perf_counter() - started
        )
        started = time.perf_counter()
        summary = ingest_on_dask(
            root, client, estimator_id, f"local:{workers}", output_dir=Path(folder) / "dask",
            progress=False,
        )  # fmt: skip
        figures[f"brdf-ingest --dask local:{workers}, cluster start included"] = len(
            summary.done
        ) / (time.perf_counter() - started)
        started = time.perf_counter()
        dask = connect(f"local:{workers}")
        start_s = time.perf_counter() - started
        address = dask.scheduler.address
        started = time.perf_counter()
        summary = ingest_on_dask(
            root, client, estimator_id, address, output_dir=Path(folder) / "dask2",
            progress=False,
        )  # fmt: skip
        figures[f"brdf-ingest --dask local:{workers}, on a running cluster"] = len(summary.done) / (
            time.perf_counter() - started
        )
        figures["(local cluster start, s)"] = start_s
        cluster = dask._brdf_owned_cluster
        dask.close()
        cluster.close()
    return figures


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark and print its figures (see the module docstring)."""
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.bench_scale",
        description="Estimation, registration, training and ingest rates on SQLite and "
        "PostgreSQL, with 1 and 3 replicas and with Dask.",
    )
    parser.add_argument("--pixels", type=int, default=10_000, help="pixels per request")
    parser.add_argument("--seconds", type=float, default=3.0, help="time per figure")
    parser.add_argument("--replicas", type=int, default=3, help="replicas on PostgreSQL")
    parser.add_argument("--objects", type=int, default=50, help="objects to ingest")
    parser.add_argument("--size", type=int, default=256, help="object frames are size x size")
    parser.add_argument("--dask-workers", type=int, default=2, help="local Dask workers")
    parser.add_argument("--seed", type=int, default=0, help="seed of the synthetic data")
    args = parser.parse_args(argv)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # servers and clients share the cores

    print(f"load before: {os.getloadavg()[0]:.2f} (1 min), {os.cpu_count()} cores")
    results: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory(prefix="brdf-bench-scale-") as data_dir:
        servers = _servers(1, data_dir, None)
        try:
            results["SQLite"] = _store_figures(
                "sqlite", [s.url for s in servers], args.pixels, args.seconds, args.seed
            )
            results["ingest"] = _ingest_figures(
                servers[0].url, args.objects, args.size, args.dask_workers, args.seed
            )
        finally:
            for server in servers:
                server.stop()
        with PostgresCluster() as cluster:
            url = cluster.create_database("bench")
            servers = _servers(args.replicas, data_dir, url)
            try:
                results["PostgreSQL"] = _store_figures(
                    "postgres", [s.url for s in servers], args.pixels, args.seconds, args.seed
                )
            finally:
                for server in servers:
                    server.stop()

    baseline = results["SQLite"]["estimate, 1 replica"]
    print(f"\nestimate: {args.pixels} float32 pixels per .npy request, lean client")
    for store in ("SQLite", "PostgreSQL"):
        for name, value in results[store].items():
            if name.startswith("estimate"):
                print(f"  {store:<10} {name:<22} {value:8.1f} req/s  {value / baseline:5.2f}x")
    print("\nwrites (one client, each a new rig or estimator)")
    for store in ("SQLite", "PostgreSQL"):
        figures = results[store]
        print(
            f"  {store:<10} registrations {figures['registrations']:7.1f}/s   "
            f"trainings {figures['trainings']:7.1f}/s"
        )
    print(f"\nbrdf-ingest, {args.objects} objects of {args.size}x{args.size} px")
    http_rate = results["ingest"]["brdf-ingest over HTTP (--parallel 2)"]
    for name, value in results["ingest"].items():
        if name.startswith("("):
            print(f"  {name:<56} {value:8.2f}")
        else:
            print(f"  {name:<56} {value:8.2f} objects/s  {value / http_rate:5.2f}x")
    print(f"\nload after: {os.getloadavg()[0]:.2f} (1 min)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
