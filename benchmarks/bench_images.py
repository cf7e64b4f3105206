"""End-to-end image benchmark: ``python -m benchmarks.bench_images``.

Writes a stack of 7 16-bit grey TIFF photographs of 24 megapixels (6000 x 4000) with a
dark frame, starts the real server (`harness.process.ServerProcess`, one worker) on a
fresh data directory, registers the patent's rig (`harness.process.patent_rig`) and trains
a Wiener estimator for it through the API, and times, through HTTP with
`brdf_client.client.BRDFClient`:

- ``coefficients``: the normalised 7-channel stack plus W and b (npz), multipart;
- 5 selected angles as ``.npy`` (H, W, 5) float32, multipart (7 TIFF parts and a dark);
- the same 5 angles with the stack as the request body (issue 9 section 6): one
  ``(7, H, W)`` uint16 ``.npy`` (``application/x-npy``) and one 7-page TIFF
  (``image/tiff``), options in the query, no dark frame;

and the same 5-angle estimates in process (the stored estimator loaded as the server
loads it, then decode, normalise and estimate with
`service.images.service.estimate_images`, output encoded) from the 7 TIFF files with the
dark frame and from the ``.npy`` stack, printing megapixels per second (image pixels over
wall time, upload and download included), the HTTP/in-process ratio of each pair of
equal inputs, and the peak memory:
the server process's peak resident set (``VmHWM`` from ``/proc``, reset before each case
through ``/proc/PID/clear_refs``) and, in process, the tracemalloc peak of the request.
The full grid (90 angles) is also asked for once, to show the 413 that suggests the two
compact outputs. Beside the ``.npy`` body case the wire's own cost is printed: the same
bytes (the body up, the answer down) through a loopback socket between two threads of
this process, no HTTP, no work (`wire_seconds`). Beside each time, the CPU seconds of
its best run: the server's and the client's over HTTP, the process's in process (on a
loaded machine, wall time is mostly waiting for a core). Figures are printed, never
asserted.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import socket
import sys
import tempfile
import threading
import time
import tracemalloc
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import tifffile

from benchmarks.baseline import guard
from brdf_client.client import BRDFClient, ClientError
from harness.process import ServerProcess, patent_rig, ward_training_grid

__all__ = ["main", "wire_seconds", "write_stack"]

_MPX = 1e6


def write_stack(folder: Path, height: int, width: int, m: int, seed: int) -> list[Path]:
    """Write ``m`` 16-bit grey TIFFs ``obj_01.tif`` .. and ``dark.tif``; return all paths."""
    rng = np.random.default_rng(seed)
    y = np.linspace(0.6, 1.0, height, dtype=np.float32)[:, None]
    x = np.linspace(0.8, 1.0, width, dtype=np.float32)[None, :]
    paths = []
    for i in range(m):
        # A smooth fall-off times a random texture: values in 1,000..50,000.
        texture = rng.integers(1000, 50_000, size=(height, width), dtype=np.uint16)
        frame = (texture * (y * x)).astype(np.uint16)
        path = folder / f"obj_{i + 1:02d}.tif"
        tifffile.imwrite(path, frame, photometric="minisblack")
        paths.append(path)
    dark = folder / "dark.tif"
    tifffile.imwrite(dark, np.full((height, width), 500, np.uint16), photometric="minisblack")
    return [*paths, dark]


def write_stack_files(images: Sequence[Path], folder: Path) -> tuple[Path, Path]:
    """The frames of ``images`` as one ``(m, H, W)`` ``.npy`` and one m-page TIFF."""
    frames = np.stack([tifffile.imread(path) for path in images])
    npy = folder / "stack.npy"
    np.save(npy, frames)
    tiff = folder / "stack.tif"
    tifffile.imwrite(tiff, frames, photometric="minisblack")
    return npy, tiff


def _peak_rss_bytes(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024
    return 0


def _reset_peak(pid: int) -> None:
    # Not Linux or not permitted: the figure is then the peak since the start.
    with contextlib.suppress(OSError):
        Path(f"/proc/{pid}/clear_refs").write_text("5")


def _current_rss_bytes(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    return 0


def wire_seconds(up: int, down: int, buffer_bytes: int = 1 << 20) -> float:
    """Seconds to send ``up`` bytes through a loopback TCP socket and ``down`` bytes back.

    The wire's own cost of a request of ``up`` body bytes answered by ``down`` bytes:
    one connection, the peer a thread that reads everything, then answers.
    """
    listener = socket.create_server(("127.0.0.1", 0))
    payload = memoryview(bytearray(buffer_bytes))

    def send(sock: socket.socket, count: int) -> None:
        while count > 0:
            sent = sock.send(payload[: min(count, buffer_bytes)])
            count -= sent

    def receive(sock: socket.socket, count: int) -> None:
        sink = memoryview(bytearray(buffer_bytes))
        while count > 0:
            got = sock.recv_into(sink, min(count, buffer_bytes))
            if not got:
                raise ConnectionError("the loopback peer closed early")
            count -= got

    def peer() -> None:
        connection, _ = listener.accept()
        with connection:
            receive(connection, up)
            send(connection, down)

    thread = threading.Thread(target=peer, daemon=True)
    thread.start()
    with listener, socket.create_connection(listener.getsockname()) as client:
        started = time.perf_counter()
        send(client, up)
        receive(client, down)
        elapsed = time.perf_counter() - started
    thread.join()
    return elapsed


def _cpu_seconds(pid: int) -> float:
    """User plus system CPU seconds of process ``pid`` so far (``/proc/PID/stat``)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _http_case(
    client: BRDFClient,
    pid: int,
    label: str,
    megapixels: float,
    repeat: int,
    *args: Any,
    **options: Any,
) -> tuple[float, int]:
    """Best seconds and answer bytes of ``client.estimate_images(*args, **options)``; prints
    its line, with the server's peak RSS and the CPU seconds of the server and the client
    in the best run (on a loaded machine wall time is mostly waiting for a core)."""
    best, peak, cpu = float("inf"), 0, (0.0, 0.0)
    for _ in range(repeat):
        _reset_peak(pid)
        server_cpu, client_cpu = _cpu_seconds(pid), time.process_time()
        started = time.perf_counter()
        result = client.estimate_images(*args, **options)
        elapsed = time.perf_counter() - started
        if elapsed < best:
            best = elapsed
            cpu = (_cpu_seconds(pid) - server_cpu, time.process_time() - client_cpu)
        peak = max(peak, _peak_rss_bytes(pid))
        size = len(result.content)
        del result
    print(
        f"{label:<28} {megapixels / best:7.2f} Mpx/s  {best:6.2f} s/stack  "
        f"server peak RSS {peak / _MPX:6.0f} MB  (answer {size / _MPX:.0f} MB; CPU s: "
        f"server {cpu[0]:.2f}, client {cpu[1]:.2f})"
    )
    return best, size


def _image_context(data_dir: Path, estimator_id: str) -> Any:
    """The `service.images.service.ImageContext` the server uses, loaded the same way."""
    from service.images.service import load_context
    from service.storage import open_store
    from service.storage.cache import ValueCache

    store = open_store(data_dir)
    try:
        cache = ValueCache(max_entries=1, max_bytes=1 << 30)
        rigs = ValueCache(max_entries=1, max_bytes=1 << 30)
        return load_context(store, cache, rigs, estimator_id)
    finally:
        store.close()


def _in_process(
    context: Any, paths: Sequence[Path], angles: Sequence[float], repeat: int, **options: Any
) -> tuple[float, int, float]:
    """Best seconds, tracemalloc peak and the best run's CPU seconds of ``estimate_images``
    on files (the last of several is the dark frame), the output encoded into memory."""
    from service.images.decode import FrameSource
    from service.images.service import Uploads, estimate_images

    best, peak, cpu = float("inf"), 0, 0.0
    for _ in range(repeat):
        files = [path.open("rb") for path in paths]
        sources = [FrameSource(path.name, file) for path, file in zip(paths, files, strict=True)]
        uploads = (
            Uploads(images=sources[:-1], dark=sources[-1:])
            if len(sources) > 1
            else Uploads(images=sources)
        )
        tracemalloc.start()
        started, cpu_started = time.perf_counter(), time.process_time()
        result = estimate_images(
            context, uploads, output_format="npy", angles_deg=angles, **options
        )
        sink = io.BytesIO()
        for chunk in result.chunks:
            sink.write(chunk)
        elapsed = time.perf_counter() - started
        if elapsed < best:
            best, cpu = elapsed, time.process_time() - cpu_started
        peak = max(peak, tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
        for file in files:
            file.close()
        del sink, result
    return best, peak, cpu


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark and print its figures (see the module docstring)."""
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.bench_images",
        description="Image-stack estimation through HTTP and in process: Mpx/s, peak memory.",
    )
    parser.add_argument("--height", type=int, default=4000, help="image height in pixels")
    parser.add_argument("--width", type=int, default=6000, help="image width in pixels")
    parser.add_argument("--repeat", type=int, default=2, help="timed runs per case (best)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the image texture")
    parser.add_argument(
        "--tile-pixels",
        type=int,
        default=None,
        help="pixels per tile, in the server (BRDF_IMAGE_TILE_PIXELS) and in process "
        "(default: the service's default)",
    )
    parser.add_argument(
        "--record-baseline",
        action="store_true",
        help="write this run's rates into benchmarks/baseline.json (at a release)",
    )
    args = parser.parse_args(argv)

    rig = patent_rig()
    m = len(rig["illuminations"])
    megapixels = args.height * args.width / _MPX
    angles = [0.0, 15.0, 30.0, 45.0, 60.0]
    with tempfile.TemporaryDirectory(prefix="brdf-bench-images-") as scratch:
        folder = Path(scratch) / "stack"
        folder.mkdir()
        started = time.perf_counter()
        *images, dark = write_stack(folder, args.height, args.width, m, args.seed)
        stack_npy, stack_tiff = write_stack_files(images, folder)
        written_s = time.perf_counter() - started
        upload_mb = sum(p.stat().st_size for p in [*images, dark]) / _MPX
        print(
            f"stack: {m} x {args.width} x {args.height} 16-bit grey TIFF + dark frame "
            f"({megapixels:.1f} Mpx per image, {upload_mb:.0f} MB upload; written in "
            f"{written_s:.1f} s)"
        )
        data_dir = Path(scratch) / "data"
        env = {"BRDF_IMAGE_MAX_BODY_BYTES": str(8 << 30)}
        tile = {} if args.tile_pixels is None else {"tile_pixels": args.tile_pixels}
        if args.tile_pixels is not None:
            env["BRDF_IMAGE_TILE_PIXELS"] = str(args.tile_pixels)
        training = {
            "method": "wiener",
            "samples": {"model": "ward", "parameters": ward_training_grid()},
            "noise": {"relative": 0.02},
        }
        http_s: dict[str, float] = {}
        with (
            ServerProcess(data_dir, workers=1, env=env) as server,
            BRDFClient(server.url, retries=0, timeout=600.0) as client,
        ):
            rig_id = client.register_rig(rig).id
            estimator_id = client.train_estimator(rig_id, training).id
            pid = server.process.pid
            idle_rss = _current_rss_bytes(pid)
            print(f"server idle resident set: {idle_rss / _MPX:.0f} MB")
            five = {"format": "npy", "angles_deg": angles}
            cases = [
                ("HTTP coefficients", images, dark, {"format": "coefficients"}),
                ("HTTP 5 angles multipart", images, dark, five),
                ("HTTP 5 angles .npy body", stack_npy, None, five),
                ("HTTP 5 angles TIFF body", stack_tiff, None, five),
            ]
            for label, sent, sent_dark, options in cases:
                best, size = _http_case(
                    client, pid, label, megapixels, args.repeat, estimator_id, sent,
                    dark=sent_dark, **options,
                )  # fmt: skip
                http_s[label] = best
                if label == "HTTP 5 angles .npy body":
                    wire = min(
                        wire_seconds(stack_npy.stat().st_size, size) for _ in range(args.repeat)
                    )
                    print(
                        f"{'  the wire alone':<28} {megapixels / wire:7.2f} Mpx/s  {wire:6.2f} "
                        f"s/stack  (the same {stack_npy.stat().st_size / _MPX:.0f} MB up and "
                        f"{size / _MPX:.0f} MB down a loopback socket; {wire / best:.2f} of "
                        "the HTTP request)"
                    )
            try:
                client.estimate_images(estimator_id, images, dark=dark, format="npy")
                print(
                    f"{'HTTP all 90 angles':<28} accepted: this stack is within "
                    "BRDF_IMAGE_MAX_OUTPUT_VALUES (the 24 Mpx default stack is not)"
                )
            except ClientError as exc:
                print(f"{'HTTP all 90 angles':<28} {exc.status}: {exc.detail}")

        context = _image_context(data_dir, estimator_id)
        in_process = [
            ("in process 5 angles TIFFs", [*images, dark], "HTTP 5 angles multipart"),
            ("in process 5 angles .npy", [stack_npy], "HTTP 5 angles .npy body"),
        ]
        for label, paths, http_label in in_process:
            best, peak, cpu = _in_process(context, paths, angles, args.repeat, **tile)
            http_s[label] = best
            print(
                f"{label:<28} {megapixels / best:7.2f} Mpx/s  {best:6.2f} s/stack  "
                f"tracemalloc peak {peak / _MPX:6.0f} MB  (CPU {cpu:.2f} s; HTTP/in-process "
                f"rate {best / http_s[http_label]:.2f} for '{http_label}')"
            )
        print(
            f"(input {m * megapixels * 2:.0f} MB uint16, 5-angle output "
            f"{megapixels * 5 * 4:.0f} MB float32)"
        )
    rates = {label: (megapixels / seconds, "Mpx/s") for label, seconds in http_s.items()}
    settings = {"height": args.height, "width": args.width, "tile_pixels": args.tile_pixels}
    print("\n".join(guard("bench_images", rates, settings, record=args.record_baseline)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
