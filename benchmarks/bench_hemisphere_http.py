"""Hemisphere rigs end to end over HTTP: ``python -m benchmarks.bench_hemisphere_http``.

In process (the application on a temporary SQLite store, FastAPI's TestClient), with a
dome of 49 directional lights (a golden-angle spiral above 15 degrees of elevation) on a
``--resolution`` hemisphere domain (3 degrees: 2353 directions), prints, never asserts:

- registering the rig (H built) and training ``wiener`` from random Ward materials times
  normals within 35 degrees (``--materials`` x 24 samples), each in seconds;
- estimating ``--pixels`` float32 pixel vectors posted as ``.npy``: the field answered as
  ``.npy`` (P, n), and the ``.npz`` of every map (field, normals, albedo, kd, ks, gloss)
  for ``--maps`` of them, in pixels per second;
- the accuracy on four Ward materials under a normal tilted 25 degrees (simulated by the
  service): the field's relative RMSE, the normal's angular error and kd, ks.

Every time is the best of ``--repeat`` runs, wall clock, with the load average printed
(the machine's other work slows it).
"""

from __future__ import annotations

import argparse
import io
import math
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from fastapi.testclient import TestClient

from service.app import create_app
from service.settings import Settings

NPY = {"content-type": "application/x-npy", "accept": "application/x-npy"}


def _dome(count: int = 49, min_elevation_deg: float = 15.0) -> list[list[float]]:
    golden = math.pi * (3.0 - math.sqrt(5.0))
    low = math.sin(math.radians(min_elevation_deg))
    out = []
    for i in range(count):
        z = low + (1.0 - low) * (i + 0.5) / count
        r = math.sqrt(1.0 - z * z)
        out.append([r * math.cos(i * golden), r * math.sin(i * golden), z])
    return out


def _best(run: Callable[[], Any], repeat: int) -> tuple[float, Any]:
    best, result = math.inf, None
    for _ in range(repeat):
        start = time.perf_counter()
        result = run()
        best = min(best, time.perf_counter() - start)
    return best, result


def _npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=False)
    return buffer.getvalue()


def _accuracy(client: TestClient, rig_id: str, estimator_id: str) -> None:
    tilt = math.radians(25.0)
    normal = [math.sin(tilt) * math.cos(2.0), math.sin(tilt) * math.sin(2.0), math.cos(tilt)]
    ward = {"rho_d": [0.35, 0.7], "rho_s": [0.02, 0.15], "alpha": [0.3]}
    truth = client.post(
        f"/v1/rigs/{rig_id}/simulate", json={"model": "ward", "parameters": ward, "normal": normal}
    ).json()
    answer = client.post(
        f"/v1/estimators/{estimator_id}/estimate",
        json={"pixels": truth["pixels"]},
        params={"include": "kd,ks,gloss"},
    ).json()
    f, t = np.array(answer["field"]), np.array(truth["field"])
    error = np.sqrt(((f - t) ** 2).mean(axis=1) / (t**2).mean(axis=1))
    angles = np.degrees(np.arccos(np.clip(np.array(answer["normals"]) @ normal, -1.0, 1.0)))
    print("accuracy (rho_d, rho_s) -> field rel. RMSE, normal error deg, kd, ks:")
    for i, (rho_d, rho_s) in enumerate(zip(truth["parameters"]["rho_d"],
                                           truth["parameters"]["rho_s"], strict=True)):  # fmt: skip
        print(f"  ({rho_d}, {rho_s}) -> {error[i]:.3f}, {angles[i]:.2f}, "
              f"{answer['kd'][i]:.3f}, {answer['ks'][i]:.3f}")  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", type=float, default=3.0, help="domain, degrees")
    parser.add_argument("--materials", type=int, default=400, help="Ward materials (x 24)")
    parser.add_argument("--pixels", type=int, default=10_000, help="pixels of the .npy run")
    parser.add_argument("--maps", type=int, default=1_000, help="pixels of the .npz run")
    parser.add_argument("--repeat", type=int, default=3, help="runs per timing (best)")
    args = parser.parse_args(argv)
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    app = create_app(Settings(data_dir=Path(tempfile.mkdtemp(prefix="bench-hemi-"))))
    with TestClient(app) as client:
        rig = {
            "directions": {"hemisphere": {"resolution_deg": args.resolution}},
            "illuminations": [{"directional": {"direction": d}} for d in _dome()],
        }
        seconds, response = _best(lambda: client.post("/v1/rigs", json=rig), 1)
        body = response.json()
        rig_id, n = body["id"], body["n"]
        print(f"register: m = {body['m']}, n = {n}: {seconds:.2f} s")
        samples = {
            "model": "ward",
            "ranges": {"rho_d": [0.1, 0.9], "rho_s": [0.0, 0.3], "alpha": [0.15, 0.4]},
            "count": args.materials,
            "normals": {"max_tilt_deg": 35, "count": 24},
        }
        request = {"method": "wiener", "samples": samples, "noise": {"relative": 0.01}}
        seconds, response = _best(
            lambda: client.post(f"/v1/rigs/{rig_id}/estimators", json=request), 1
        )
        estimator = response.json()
        print(f"train wiener from {estimator['summary']['sample_count']} fields: {seconds:.2f} s")
        pixels = np.random.default_rng(1).uniform(0.0, 0.3, (args.pixels, 49)).astype(np.float32)
        url = f"/v1/estimators/{estimator['id']}"
        seconds, _ = _best(
            lambda: client.post(f"{url}/estimate", content=_npy(pixels), headers=NPY), args.repeat
        )
        print(f"estimate .npy field ({args.pixels} x {n}): {args.pixels / seconds / 1e6:.3f} Mpx/s")
        few = _npy(pixels[: args.maps])
        seconds, _ = _best(
            lambda: client.post(
                f"{url}/estimate.npz", content=few, headers={"content-type": NPY["content-type"]}
            ),
            args.repeat,
        )
        print(f"estimate .npz with every map ({args.maps} pixels): {args.maps / seconds:.0f} px/s")
        _accuracy(client, rig_id, estimator["id"])


if __name__ == "__main__":
    main()
