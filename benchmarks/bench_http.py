"""HTTP throughput benchmark of the estimation endpoint: ``python -m benchmarks.bench_http``.

Starts the real server (``python -m service``, one worker) on a free loopback port with a
fresh data directory, registers the patent's rig (7 source arrays of 5 point sources,
view at 45 degrees), trains a Wiener estimator from a Ward parameter grid, then posts
batches of pixel vectors (10,000 per request by default) back to back over one
keep-alive connection, as ``.npy`` (`brdf_client.client.BRDFClient.estimate`) and as JSON
(once only reading the answer, once parsing it with `BRDFClient.estimate_json`), and
prints requests/s, Mpx/s and the latency beside the in-process time of the same product
(`models.estimators.Estimator.estimate` on the same pixels, checked equal to the served
one), so the HTTP overhead shows as a ratio. The goals are 200 requests/s over ``.npy``
and 25 requests/s over JSON; figures are printed, never asserted.

The server process, rig and training grid come from `harness.process`.
"""

from __future__ import annotations

import argparse
import http.client
import io
import multiprocessing
import os
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import numpy as np
import orjson

from benchmarks.baseline import BASELINE_PATH, Baseline, load_baseline, record_baseline
from brdf_client.client import BRDFClient
from brdf_client.wire import JSON_MEDIA_TYPE, NPY_MEDIA_TYPE, encode_npy
from harness.process import ServerProcess, patent_rig, ward_training_grid
from models.estimators import train
from models.grid import AngleGrid
from models.noise import RelativeNoise
from models.reflectance import sample_brdfs
from service.arrays import read_npy_header

__all__ = ["main"]

#: The name of this benchmark's figures in the baseline file, and of the in-process one.
_BENCHMARK = "bench_http"
_IN_PROCESS = "in-process estimate"
#: The server's start may take a minute on a machine shared with other work.
_READY_TIMEOUT_S = 180.0

_NPY_HEADER_BYTES = 65_536  # more than any .npy header the service writes


@dataclass(frozen=True)
class _Timing:
    """Repeated calls of one operation: how many and how long in all."""

    calls: int
    seconds: float

    @property
    def per_call_s(self) -> float:
        return self.seconds / self.calls

    @property
    def per_second(self) -> float:
        return self.calls / self.seconds


def _time(
    operation: Callable[[], object], min_seconds: float, min_calls: int, repeats: int
) -> _Timing:
    """The fastest of ``repeats`` runs of ``operation`` called back to back.

    Each run lasts at least ``min_seconds`` and ``min_calls`` calls. Like `timeit`, the
    best run is reported: it is the one least disturbed by other work on the machine.
    """
    operation()  # warm up (connections, caches, first-call allocations)
    best: _Timing | None = None
    for _ in range(repeats):
        calls = 0
        started = time.perf_counter()
        elapsed = 0.0
        while calls < min_calls or elapsed < min_seconds:
            operation()
            calls += 1
            elapsed = time.perf_counter() - started
        run = _Timing(calls, elapsed)
        if best is None or run.per_call_s < best.per_call_s:
            best = run
    assert best is not None  # repeats >= 1
    return best


def _npy_client_process(
    url: str, estimator_id: str, v: np.ndarray, seconds: float, barrier: Any, results: Any
) -> None:
    """One client process: warm up, wait for the others, estimate back to back."""
    with BRDFClient(url, retries=0, timeout=60.0) as client:
        client.estimate(estimator_id, v)
        barrier.wait(timeout=120.0)
        calls = 0
        started = time.perf_counter()
        elapsed = 0.0
        while elapsed < seconds:
            client.estimate(estimator_id, v)
            calls += 1
            elapsed = time.perf_counter() - started
        results.put((calls, elapsed))


def _time_clients(
    url: str, estimator_id: str, v: np.ndarray, clients: int, seconds: float, repeats: int
) -> _Timing:
    """Aggregate ``.npy`` throughput of ``clients`` client processes (best of ``repeats``)."""
    context = multiprocessing.get_context("spawn")
    best: _Timing | None = None
    for _ in range(repeats):
        barrier = context.Barrier(clients)
        results = context.Queue()
        processes = [
            context.Process(
                target=_npy_client_process, args=(url, estimator_id, v, seconds, barrier, results)
            )
            for _ in range(clients)
        ]
        for process in processes:
            process.start()
        outcomes = [results.get(timeout=seconds + 180.0) for _ in processes]
        for process in processes:
            process.join(30.0)
        run = _Timing(sum(calls for calls, _ in outcomes), max(t for _, t in outcomes))
        if best is None or run.per_call_s < best.per_call_s:
            best = run
    assert best is not None  # repeats >= 1
    return best


class _LeanPoster:
    """POST one body over a keep-alive `http.client` connection; the answer in a buffer.

    `BRDFClient` is built on httpx, whose pure-Python HTTP parser needs several ms to
    receive the megabytes of one answer; this minimal client reads the answer into a reused
    buffer, so its figures show what one server worker sustains rather than what the
    client library costs.
    """

    def __init__(self, url: str, path: str, body: bytes, media_type: str) -> None:
        parts = urlsplit(url)
        self._connection = http.client.HTTPConnection(parts.hostname, parts.port, timeout=60.0)
        self._path = path
        self._body = body
        self._headers = {"Content-Type": media_type, "Accept": media_type}
        self._buffer = bytearray(0)

    def __call__(self) -> memoryview:
        """Send the request; return the answer's body (valid until the next call)."""
        self._connection.request("POST", self._path, body=self._body, headers=self._headers)
        response = self._connection.getresponse()
        length = int(response.getheader("Content-Length", "0"))
        if response.status != 200:
            raise RuntimeError(f"HTTP {response.status}: {response.read()[:500]!r}")
        if len(self._buffer) < length:
            self._buffer = bytearray(length)
        view = memoryview(self._buffer)[:length]
        received = 0
        while received < length:
            count = response.readinto(view[received:])
            if not count:
                raise RuntimeError(f"the answer ended after {received} of {length} bytes")
            received += count
        return view

    def npy(self) -> np.ndarray:
        """Send the request; return the ``.npy`` answer as an array (no copy)."""
        view = self()
        header = io.BytesIO(view[:_NPY_HEADER_BYTES])
        shape, fortran, dtype = read_npy_header(header)
        if fortran:
            raise RuntimeError("expected a C-ordered .npy answer")
        return np.frombuffer(view, dtype=dtype, offset=header.tell()).reshape(shape)

    def close(self) -> None:
        self._connection.close()


def _pixels(H: np.ndarray, samples: np.ndarray, count: int, seed: int) -> np.ndarray:
    """``count`` noisy pixel vectors (2 % relative) of BRDFs drawn from ``samples``."""
    rng = np.random.default_rng(seed)
    rho = samples[rng.integers(0, samples.shape[0], size=count)]
    v = rho @ H.T
    return v * (1.0 + 0.02 * rng.standard_normal(v.shape))


def _report(
    label: str,
    timing: _Timing,
    pixels: int,
    in_process: _Timing,
    goal_per_s: float,
    baseline: Baseline | None,
) -> str:
    verdict = "meets" if timing.per_second >= goal_per_s else "MISSES"
    return (
        f"{label:<24} {timing.per_second:9.1f} req/s {timing.per_second * pixels / 1e6:8.2f} Mpx/s"
        f" {timing.per_call_s * 1e3:9.2f} ms/req {timing.per_call_s / in_process.per_call_s:9.1f}x"
        f" {_versus(baseline, label, timing.per_second, 'req/s'):>22}"
        f"   ({verdict} the goal of {goal_per_s:g} req/s; {timing.calls} requests)"
    )


def _versus(baseline: Baseline | None, name: str, value: float, unit: str) -> str:
    return "-" if baseline is None else baseline.column(name, value, unit)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.bench_http",
        description="Estimation throughput over HTTP (.npy and JSON) against in-process.",
    )
    parser.add_argument("--pixels", type=int, default=10_000, help="pixels per request")
    parser.add_argument("--seconds", type=float, default=2.0, help="minimum time per run")
    parser.add_argument(
        "--repeats", type=int, default=3, help="runs per figure; the fastest is reported"
    )
    parser.add_argument(
        "--step-deg", type=float, default=None, help="grid spacing over 0..89 (default 1)"
    )
    parser.add_argument(
        "--dtype",
        choices=("float32", "float64"),
        default="float32",
        help="pixel dtype (float32, as 16-bit camera values arrive, by default)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the pixel values")
    parser.add_argument(
        "--baseline",
        type=Path,
        default=BASELINE_PATH,
        help="recorded figures of the last release, printed beside these (vs baseline)",
    )
    parser.add_argument(
        "--record-baseline",
        action="store_true",
        help="write this run's figures into --baseline as the figures to compare against",
    )
    parser.add_argument(
        "--clients",
        type=int,
        default=2,
        help="client processes of the concurrent .npy figure (1: skip it)",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark and print its figures.

    Parameters
    ----------
    argv : sequence of str, optional
        See ``python -m benchmarks.bench_http --help``.

    Returns
    -------
    int
        0 (the goals are reported, not enforced).
    """
    args = _parser().parse_args(argv)

    rig = patent_rig(args.step_deg)
    grid = AngleGrid.from_spec(rig["angles_deg"])
    training = ward_training_grid()
    samples = sample_brdfs("ward", grid, rig["view_deg"], training)
    request = {
        "method": "wiener",
        "samples": {"model": "ward", "parameters": training},
        "noise": {"relative": 0.02},
    }
    with (
        tempfile.TemporaryDirectory(prefix="brdf-bench-") as data_dir,
        ServerProcess(data_dir, workers=1, ready_timeout_s=_READY_TIMEOUT_S) as server,
        BRDFClient(server.url, retries=0, timeout=60.0) as client,
    ):
        rig_id = client.register_rig(rig).id
        estimator_id = client.train_estimator(rig_id, request).id
        H = client.system_matrix(rig_id)
        v = _pixels(H, samples, args.pixels, args.seed).astype(args.dtype)
        estimator = train("wiener", H, samples=samples, noise=RelativeNoise(0.02))

        served = client.estimate(estimator_id, v)
        local = estimator.estimate(v)
        tolerance = 1e-4 if args.dtype == "float32" else 1e-10
        if not np.allclose(served, local, rtol=tolerance, atol=tolerance):
            raise SystemExit("the served estimates differ from the in-process ones")

        repeats = max(1, args.repeats)
        in_process = _time(lambda: estimator.estimate(v), args.seconds, 20, repeats)
        npy = _time(lambda: client.estimate(estimator_id, v), args.seconds, 20, repeats)
        path = f"/v1/estimators/{estimator_id}/estimate"
        lean_npy = _LeanPoster(server.url, path, encode_npy(v), NPY_MEDIA_TYPE)
        lean_json = _LeanPoster(
            server.url,
            path,
            orjson.dumps({"pixels": v}, option=orjson.OPT_SERIALIZE_NUMPY),
            JSON_MEDIA_TYPE,
        )
        try:
            if not np.array_equal(lean_npy.npy(), served):
                raise SystemExit("the lean client's answer differs from BRDFClient's")
            npy_lean = _time(lean_npy.npy, args.seconds, 20, repeats)
            json_received = _time(lean_json, args.seconds, 5, repeats)
        finally:
            lean_npy.close()
            lean_json.close()
        as_json = _time(lambda: client.estimate_json(estimator_id, v), args.seconds, 5, repeats)
        concurrent = None
        if args.clients > 1:
            concurrent = _time_clients(
                server.url, estimator_id, v, args.clients, args.seconds, repeats
            )

    m, n = H.shape
    settings = {"pixels": args.pixels, "dtype": args.dtype, "step_deg": args.step_deg}
    baseline = load_baseline(_BENCHMARK, args.baseline)
    if baseline is not None and not baseline.matches(settings):
        baseline = None  # measured with other settings: nothing to compare
    print(
        f"BRDF estimation, one worker on loopback: {args.pixels} pixels per request, "
        f"m = {m} illuminations, n = {n} angles, {args.dtype}; best of {repeats} runs of "
        f">= {args.seconds:g} s each"
    )
    print(f"{'':<24} {'':>15} {'':>14} {'latency':>16} {'/in-process':>10} {'vs baseline':>22}")
    rate = in_process.per_second * args.pixels / 1e6
    print(
        f"{'in-process estimate':<24} {in_process.per_second:9.1f} call/s "
        f"{rate:8.2f} Mpx/s "
        f"{in_process.per_call_s * 1e3:9.2f} ms/call {1.0:9.1f}x"
        f" {_versus(baseline, _IN_PROCESS, rate, 'Mpx/s'):>22}"
    )
    rows = [("HTTP .npy", npy, 200.0), ("HTTP .npy, lean client", npy_lean, 200.0)]
    if concurrent is not None:
        rows.append((f"HTTP .npy, {args.clients} clients", concurrent, 200.0))
    rows += [("HTTP JSON, lean client", json_received, 25.0), ("HTTP JSON, decoded", as_json, 25.0)]
    for label, timing, goal in rows:
        print(_report(label, timing, args.pixels, in_process, goal, baseline))
    print(
        "(vs baseline: this figure over the last release's, above 1 better, "
        + (f"recorded at {baseline.where}" if baseline is not None else "none recorded")
        + f"; this run at load {os.getloadavg()[0]:.1f})"
    )
    if args.record_baseline:
        figures = {_IN_PROCESS: rate, **{label: t.per_second for label, t, _ in rows}}
        record_baseline(_BENCHMARK, figures, settings, args.baseline)
        print(f"recorded these figures as the baseline in {args.baseline}")
    print(
        "(.npy: BRDFClient.estimate, encode + request + decode, one client; lean client: "
        "http.client\n reading the answer into a reused buffer, what one worker sustains "
        "without httpx's\n parsing cost; N clients: as many BRDFClient processes at once, "
        "requests/s in all;\n JSON lean client: the body read, not parsed; JSON decoded: "
        "BRDFClient.estimate_json, parsed by orjson)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
