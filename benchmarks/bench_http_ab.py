"""The estimate route of this tree against other trees and a raw endpoint, alternated.

``python -m benchmarks.bench_http_ab --tree round1=/tmp/r1 --tree before=/tmp/before``

Starts this tree's server, one server per ``--tree NAME=PATH`` (a checkout of another
commit, e.g. ``git worktree add /tmp/r1 38c4b54``: each runs from its own directory with
this interpreter), and a raw uvicorn endpoint that reads the request and answers the same
``.npy`` bytes (the floor of HTTP on this machine: no routing, no dependencies, no
product). Each server gets the patent's rig and a Wiener estimator; then the lean client
of `benchmarks.bench_http` posts 10,000 float32 pixels as ``.npy`` to each in turn, for
``--seconds`` per turn and ``--rounds`` rounds, so that every server sees the same load.
Printed per server: the median and best requests/s, the server's CPU ms per request
(``/proc/<pid>/stat``), and the median over rounds of the ratio to each other server. On a
shared machine the ratios within a round are the figures to read; absolute rates move
with the load. Issue 20's goal is 200 requests/s on an idle machine (the raw endpoint
measured 222 there).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import httpx
import numpy as np

from benchmarks.bench_http import _LeanPoster, _pixels
from brdf_client.client import BRDFClient
from brdf_client.wire import NPY_MEDIA_TYPE, encode_npy
from harness.process import ServerProcess, free_port, patent_rig, ward_training_grid
from models.grid import AngleGrid
from models.reflectance import sample_brdfs

__all__ = ["main"]

_THIS = Path(__file__).resolve().parents[1]
_READY_TIMEOUT_S = 180.0


def _serve_raw(port: int, answer_path: str) -> None:
    """A bare ASGI app under uvicorn: read the body, answer ``answer_path``'s bytes."""
    import uvicorn

    answer = Path(answer_path).read_bytes()
    headers = [
        (b"content-type", NPY_MEDIA_TYPE.encode()),
        (b"content-length", str(len(answer)).encode()),
    ]

    async def app(scope, receive, send):  # type: ignore[no-untyped-def]
        if scope["type"] == "lifespan":
            while (await receive())["type"] != "lifespan.shutdown":
                await send({"type": "lifespan.startup.complete"})
            await send({"type": "lifespan.shutdown.complete"})
            return
        more = True
        while more:
            more = (await receive()).get("more_body", False)
        await send({"type": "http.response.start", "status": 200, "headers": headers})
        await send({"type": "http.response.body", "body": answer})

    uvicorn.run(app, host="127.0.0.1", port=port, log_level="warning")


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _tree_server(tree: Path, data_dir: str) -> ServerProcess:
    """``python -m service`` of ``tree``, from its own directory (cwd precedes PYTHONPATH)."""
    server = ServerProcess(
        data_dir,
        workers=1,
        env={"PYTHONPATH": str(tree)},
        ready_timeout_s=_READY_TIMEOUT_S,
        cwd=tree,
    )
    server.start()
    return server


def _estimator(url: str) -> tuple[str, np.ndarray]:
    """The patent's rig and a Wiener estimator on a server: (estimate path, H)."""
    training = ward_training_grid()
    request = {
        "method": "wiener",
        "samples": {"model": "ward", "parameters": training},
        "noise": {"relative": 0.02},
    }
    with BRDFClient(url, retries=0, timeout=120.0) as client:
        rig_id = client.register_rig(patent_rig()).id
        estimator_id = client.train_estimator(rig_id, request).id
        H = client.system_matrix(rig_id)
    return f"/v1/estimators/{estimator_id}/estimate", H


def _raw_server(answer: bytes, folder: str) -> tuple[subprocess.Popen[bytes], str]:
    path = Path(folder) / "answer.npy"
    path.write_bytes(answer)
    port = free_port()
    code = f"from benchmarks.bench_http_ab import _serve_raw; _serve_raw({port}, {str(path)!r})"
    process = subprocess.Popen(
        [sys.executable, "-c", code],
        cwd=_THIS,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + _READY_TIMEOUT_S
    while time.monotonic() < deadline:
        try:
            httpx.post(url + "/", content=b"", timeout=1.0)
            return process, url
        except httpx.TransportError:
            time.sleep(0.05)
    process.kill()
    raise SystemExit("the raw endpoint did not start")


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.bench_http_ab",
        description="The .npy estimate route of this tree, other trees and a raw endpoint.",
    )
    parser.add_argument(
        "--tree",
        action="append",
        default=[],
        metavar="NAME=PATH",
        help="another checkout to serve and compare (repeatable)",
    )
    parser.add_argument("--rounds", type=int, default=5, help="turns of every server")
    parser.add_argument("--seconds", type=float, default=2.0, help="length of one turn")
    parser.add_argument("--pixels", type=int, default=10_000, help="pixels per request")
    return parser


def _trees(specs: Sequence[str]) -> dict[str, Path]:
    trees = {"this": _THIS}
    for spec in specs:
        name, sep, path = spec.partition("=")
        if not sep or not name or name in trees or name == "raw":
            raise SystemExit(f"--tree wants NAME=PATH with a new NAME, got {spec!r}")
        if not (Path(path) / "service" / "__main__.py").is_file():
            raise SystemExit(f"--tree {name}: {path!r} holds no service/__main__.py")
        trees[name] = Path(path).resolve()
    return trees


def main(argv: Sequence[str] | None = None) -> int:
    """Run the comparison and print its figures.

    Parameters
    ----------
    argv : sequence of str, optional
        See ``python -m benchmarks.bench_http_ab --help``.

    Returns
    -------
    int
        0 (figures are printed, never asserted).
    """
    args = _parser().parse_args(argv)
    trees = _trees(args.tree)
    rig = patent_rig()
    samples = sample_brdfs(
        "ward", AngleGrid.from_spec(rig["angles_deg"]), rig["view_deg"], ward_training_grid()
    )
    servers: dict[str, ServerProcess] = {}
    raw: subprocess.Popen[bytes] | None = None
    posters: dict[str, _LeanPoster] = {}
    pids: dict[str, int] = {}
    with tempfile.TemporaryDirectory(prefix="brdf-bench-ab-") as folder:
        try:
            body = answer = None
            for name, tree in trees.items():
                server = servers[name] = _tree_server(tree, os.path.join(folder, name))
                path, H = _estimator(server.url)
                if body is None:
                    v = _pixels(H, samples, args.pixels, 0).astype(np.float32)
                    body = encode_npy(v)
                posters[name] = _LeanPoster(server.url, path, body, NPY_MEDIA_TYPE)
                pids[name] = server.process.pid  # type: ignore[union-attr]
                got = bytes(posters[name]())
                answer = answer or got
            raw, url = _raw_server(answer, folder)  # type: ignore[arg-type]
            posters["raw"] = _LeanPoster(url, "/", body, NPY_MEDIA_TYPE)  # type: ignore[arg-type]
            pids["raw"] = raw.pid
            rates, cpu = _alternate(posters, pids, args.rounds, args.seconds)
        finally:
            for poster in posters.values():
                poster.close()
            if raw is not None:
                raw.terminate()
                raw.wait(20)
            for server in servers.values():
                server.stop()
    _report(rates, cpu, args)
    return 0


def _alternate(
    posters: dict[str, _LeanPoster], pids: dict[str, int], rounds: int, seconds: float
) -> tuple[dict[str, list[float]], dict[str, list[float]]]:
    for post in posters.values():
        post.close()  # idle past uvicorn's keep-alive while the others started
        for _ in range(20):
            post()
    rates: dict[str, list[float]] = {name: [] for name in posters}
    cpu: dict[str, list[float]] = {name: [] for name in posters}
    for _ in range(max(1, rounds)):
        for name, post in posters.items():
            post.close()  # idle past uvicorn's keep-alive during the others' turns:
            post()  # connect again (http.client does on the next request)
            before, start, calls = _cpu_s(pids[name]), time.perf_counter(), 0
            while time.perf_counter() - start < seconds:
                post()
                calls += 1
            rates[name].append(calls / (time.perf_counter() - start))
            cpu[name].append((_cpu_s(pids[name]) - before) / calls * 1e3)
    return rates, cpu


def _report(
    rates: dict[str, list[float]], cpu: dict[str, list[float]], args: argparse.Namespace
) -> None:
    names = list(rates)
    print(
        f"{args.pixels:,} float32 pixels per .npy request, lean client, one worker; "
        f"{args.rounds} rounds of {args.seconds} s per server, alternated; "
        f"load {os.getloadavg()[0]:.1f}"
    )
    print(f"{'server':10} {'median req/s':>12} {'best':>8} {'server CPU ms/req':>18}")
    for name in names:
        print(
            f"{name:10} {np.median(rates[name]):12.1f} {max(rates[name]):8.1f} "
            f"{np.median(cpu[name]):18.2f}"
        )
    print("median over rounds of the ratio of requests/s (row / column):")
    print(f"{'':10}" + "".join(f"{name:>10}" for name in names))
    for row in names:
        ratios = [np.median(np.array(rates[row]) / np.array(rates[column])) for column in names]
        print(f"{row:10}" + "".join(f"{ratio:10.3f}" for ratio in ratios))


if __name__ == "__main__":
    raise SystemExit(main())
