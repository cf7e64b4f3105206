"""Relit-tile benchmark: ``python -m benchmarks.bench_objects``.

Stores one object (7 frames of a smooth synthetic 16-bit grey scene, ``--size`` pixels
square, with a dark frame) for the patent's rig (`harness.process.patent_rig`) and a Wiener
estimator trained through the API, then prints the median time to serve one 256 x 256
relit 8-bit PNG tile of the full-resolution level:

- in process: what the endpoint does without HTTP (the cached object, the light's
  operator, the chunk read with its SHA-256 check, one dot product per pixel, the
  exposure and the PNG encode), on an application created in this process;
- over HTTP: ``GET .../tiles/{level}/{col}/{row}.png`` on the real server
  (`harness.process.ServerProcess`, one worker) over one keep-alive connection;
- beside a plain PNG encode of the same tile (the floor: no relighting at all);

each for the rig's first light (its operator cached after the first tile) and for a new
light per tile (the operator computed too). The tiles cycle over the level, so every
request reads another chunk. Figures are printed, never asserted (goal: under 10 ms in
process for a linear estimator, m = 7).

Upload to view (``--upload-side``, default 4899: 24 Mpx, 7 uint16 frames as one
``application/x-npy`` body, on the real server): the seconds from the start of
``POST /v1/objects`` to its 201, to the first full-resolution relit tile served, and to
the last level of the pyramid served (``503 level-not-built`` polled every 50 ms): what
the 201 waited for before the pyramid was built behind it (`service.objects.building`),
each beside the server's CPU seconds, then the same upload again (200, nothing written).
``--upload-side 0`` skips it; ``--before DIR`` runs the same upload on a server started
from another checkout (``git archive REV | tar -x -C DIR``), in the same run.
"""

from __future__ import annotations

import argparse
import contextlib
import http.client
import io
import json
import os
import statistics
import tempfile
import time
import urllib.parse
from collections.abc import Callable, Sequence
from typing import Any

import httpx
import imagecodecs
import numpy as np
import psutil
import tifffile
from fastapi.testclient import TestClient

from benchmarks.baseline import guard
from harness.process import ServerProcess, patent_rig, ward_training_grid
from service.app import create_app
from service.objects import service as objects
from service.settings import Settings

__all__ = ["main"]

_WIENER = {
    "method": "wiener",
    "samples": {"model": "ward", "parameters": ward_training_grid()},
    "noise": {"relative": 0.02},
}


def _stack(size: int, seed: int) -> tuple[bytes, bytes]:
    """A smooth 7-frame 16-bit scene and its dark frame, as TIFF bytes."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:size, 0:size] / size
    frames = []
    for i in range(7):
        shade = 0.5 + 0.4 * np.sin(6 * x + i) * np.cos(4 * y - i)
        frames.append(800 + 30_000 * shade + rng.normal(0, 50, shade.shape))
    stack = np.clip(np.rint(frames), 0, 65535).astype(np.uint16)
    images, dark = io.BytesIO(), io.BytesIO()
    tifffile.imwrite(images, stack)
    tifffile.imwrite(dark, np.full((size, size), 800, np.uint16))
    return images.getvalue(), dark.getvalue()


def _median_ms(run: Callable[[int], Any], count: int) -> float:
    run(0)  # warm: the object opened, the first operator built
    times = []
    for i in range(1, count + 1):
        start = time.perf_counter()
        run(i)
        times.append(time.perf_counter() - start)
    return 1000.0 * statistics.median(times)


def _setup(client: Any, images: bytes, dark: bytes) -> str:
    rig = client.post("/v1/rigs", json=patent_rig()).json()["id"]
    estimator = client.post(f"/v1/rigs/{rig}/estimators", json=_WIENER).json()["id"]
    files = [
        ("images", ("stack.tif", images, "image/tiff")),
        ("dark", ("d.tif", dark, "image/tiff")),
    ]
    response = client.post("/v1/objects", files=files, data={"estimator_id": estimator})
    if response.status_code not in (200, 201):
        raise SystemExit(f"upload failed: {response.status_code} {response.text}")
    return response.json()["id"]


def _npy_stack(side: int, seed: int) -> bytes:
    """7 frames of a smooth 16-bit scene, ``side`` pixels square, as one .npy (7, H, W)."""
    rng = np.random.default_rng(seed)
    row = np.sin(np.linspace(0, 6, side, dtype=np.float32))
    out = io.BytesIO()
    frames = np.empty((7, side, side), np.uint16)
    for i in range(7):
        shade = 0.5 + 0.4 * np.outer(np.cos(row - i), np.sin(row + i))
        noise = rng.integers(0, 100, size=(side, side), dtype=np.uint16)
        frames[i] = (800 + 30_000 * shade).astype(np.uint16) + noise
    np.save(out, frames)
    return out.getvalue()


def _upload_to_view(body: bytes, tree: str | None = None) -> list[float]:
    """Seconds from the start of the upload to its 201, first tile, and whole pyramid.

    ``tree``: the server runs from another checkout (its ``service`` package first on
    ``python -m``'s path), e.g. the last release's, for a before/after in one run.
    """
    with (
        tempfile.TemporaryDirectory(prefix="brdf-bench-upload-") as served_dir,
        contextlib.chdir(tree or os.getcwd()),
        ServerProcess(served_dir, workers=1) as server,
        httpx.Client(base_url=server.url, timeout=600.0) as client,
    ):
        rig = client.post("/v1/rigs", json=patent_rig()).json()["id"]
        estimator = client.post(f"/v1/rigs/{rig}/estimators", json=_WIENER).json()["id"]
        cpu = _server_cpu(server.process.pid)  # type: ignore[union-attr]
        start = time.perf_counter()
        response = client.post(
            "/v1/objects",
            content=body,
            params={"estimator_id": estimator},
            headers={"content-type": "application/x-npy"},
        )
        created = time.perf_counter() - start
        created_cpu = _server_cpu(server.process.pid) - cpu  # type: ignore[union-attr]
        if response.status_code != 201:
            raise SystemExit(f"upload failed: {response.status_code} {response.text[:300]}")
        top = response.json()["max_level"]
        tiles = f"/v1/objects/{response.json()['id']}/tiles"
        first = client.get(f"{tiles}/{top}/0/0.png")
        if first.status_code != 200:
            raise SystemExit(f"first tile failed: {first.status_code} {first.text[:300]}")
        viewed = time.perf_counter() - start
        viewed_cpu = _server_cpu(server.process.pid) - cpu  # type: ignore[union-attr]
        while (last := client.get(f"{tiles}/{top - 1}/0/0.png")).status_code == 503:
            time.sleep(0.05)
        if last.status_code != 200:
            raise SystemExit(f"level {top - 1} failed: {last.status_code} {last.text[:300]}")
        built = time.perf_counter() - start
        again = time.perf_counter()
        repeat = client.post(
            "/v1/objects",
            content=body,
            params={"estimator_id": estimator},
            headers={"content-type": "application/x-npy"},
        )
        if repeat.status_code != 200:
            raise SystemExit(f"re-upload failed: {repeat.status_code} {repeat.text[:300]}")
        again = time.perf_counter() - again
    return [created, created_cpu, viewed, viewed_cpu, built, again]


def _server_cpu(pid: int) -> float:
    """CPU seconds (user and system, every thread) of the server and its children."""
    process = psutil.Process(pid)
    total = 0.0
    for each in (process, *process.children(recursive=True)):
        times = each.cpu_times()
        total += times.user + times.system
    return total


def _report_upload(args: argparse.Namespace) -> None:
    """Upload to view on this tree (and ``--before``), its table and the vs-baseline lines."""
    body = _npy_stack(args.upload_side, args.seed)
    runs = [("this tree", _upload_to_view(body))]
    if args.before:
        runs.append((f"--before {args.before}", _upload_to_view(body, args.before)))
    print(
        f"upload to view: {args.upload_side} x {args.upload_side} px "
        f"({args.upload_side**2 / 1e6:.1f} Mpx) x 7 uint16 .npy body, one worker"
    )
    print(
        "| server | to the 201 (s) | server CPU s | to the first full-resolution tile "
        "| server CPU s | to every level | the same upload again (200) |"
    )
    print("|---|---|---|---|---|---|---|")
    for name, (created, created_cpu, viewed, viewed_cpu, built, again) in runs:
        print(
            f"| {name} | {created:.2f} | {created_cpu:.2f} | {viewed:.2f} | "
            f"{viewed_cpu:.2f} | {built:.2f} | {again:.2f} |"
        )
    print(f"load average at the end: {os.getloadavg()[0]:.1f} (2 cores)")
    created, _, viewed, _, built, again = runs[0][1]
    figures = {
        "upload to the 201": (created, "s"),
        "upload to the first tile": (viewed, "s"),
        "upload to every level": (built, "s"),
        "the same upload again": (again, "s"),
    }
    settings = {"upload_side": args.upload_side}
    print("\n".join(guard("bench_objects.upload", figures, settings,
                           record=args.record_baseline)))  # fmt: skip


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark and print its figures (0: goals are reported, not enforced)."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_objects", description=__doc__)
    parser.add_argument("--size", type=int, default=2048, help="object edge in pixels")
    parser.add_argument("--tiles", type=int, default=200, help="tiles timed per figure")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--upload-side", type=int, default=4899, help="upload-to-view stack edge (0: skip)"
    )
    parser.add_argument("--skip-tiles", action="store_true", help="only upload to view")
    parser.add_argument(
        "--before", metavar="DIR", help="also upload to a server run from this checkout"
    )
    parser.add_argument(
        "--record-baseline",
        action="store_true",
        help="write this run's upload figures into benchmarks/baseline.json (at a release)",
    )
    args = parser.parse_args(argv)
    if args.upload_side:
        _report_upload(args)
    if args.skip_tiles:
        return 0
    images, dark = _stack(args.size, args.seed)
    tiles_per_side = -(-args.size // 256)

    def tile_of(i: int) -> tuple[int, int]:
        return i % tiles_per_side, (i // tiles_per_side) % tiles_per_side

    def new_light(i: int) -> dict[str, Any]:
        return {"source_array": {"centre_deg": 10 + (i % 600) / 10, "distance_cm": 10}}

    rows = []
    with tempfile.TemporaryDirectory(prefix="brdf-bench-objects-") as data_dir:
        app = create_app(Settings(data_dir=data_dir))
        with TestClient(app) as local:
            object_id = _setup(local, images, dark)
            state = app.state
            loaded = objects.load_object(
                state.store, state.chunks, state.objects, state.cache, state.rigs, object_id
            )
            level = loaded.max_level

            def in_process(light_of: Callable[[int], Any]) -> Callable[[int], bytes]:
                def run(i: int) -> bytes:
                    light = light_of(i)
                    box = objects.tile_region(loaded, level, *tile_of(i))
                    values, reference = objects.render_region(loaded, level, box, light)
                    return objects.encode_image(values, "png8", None, reference)[0]

                return run

            first = in_process(lambda i: loaded.default_light)
            fresh = in_process(lambda i: objects.Light(new_light(i)))
            values, reference = objects.render_region(
                loaded, level, objects.tile_region(loaded, level, 0, 0), loaded.default_light
            )
            pixels = np.clip(np.rint(values[..., 0] * (255 / reference)), 0, 255).astype(np.uint8)
            encode = _median_ms(lambda i: imagecodecs.png_encode(pixels, level=1), args.tiles)
            rows.append(("plain PNG encode of the same 256 x 256 tile", encode))
            rows.append(("in process, rig's first light", _median_ms(first, args.tiles)))
            rows.append(("in process, a new light per tile", _median_ms(fresh, args.tiles)))
        with (
            tempfile.TemporaryDirectory(prefix="brdf-bench-objects-") as served_dir,
            ServerProcess(served_dir, workers=1) as server,
        ):
            host, port = server.host, server.port
            with httpx.Client(base_url=server.url, timeout=120.0) as remote:
                object_id = _setup(remote, images, dark)
            connection = http.client.HTTPConnection(host, port, timeout=60)

            def over_http(query: Callable[[int], str]) -> Callable[[int], bytes]:
                def run(i: int) -> bytes:
                    col, row = tile_of(i)
                    path = f"/v1/objects/{object_id}/tiles/{level}/{col}/{row}.png{query(i)}"
                    connection.request("GET", path)
                    response = connection.getresponse()
                    body = response.read()
                    if response.status != 200:
                        raise SystemExit(f"tile failed: {response.status} {body[:200]!r}")
                    return body

                return run

            def light_query(i: int) -> str:
                return "?light=" + urllib.parse.quote(json.dumps(new_light(i)))

            rows.append(
                ("HTTP, rig's first light", _median_ms(over_http(lambda i: ""), args.tiles))
            )
            rows.append(
                ("HTTP, a new light per tile", _median_ms(over_http(light_query), args.tiles))
            )
            connection.close()
    print(
        f"relit 256 x 256 8-bit PNG tiles, linear (wiener) estimator, m = 7, "
        f"object {args.size} x {args.size} grey, median of {args.tiles}"
    )
    print("| case | ms per tile | x plain PNG encode |\n|---|---|---|")
    for name, ms in rows:
        print(f"| {name} | {ms:.2f} | {ms / rows[0][1]:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
