"""Objects under near LEDs: ``python -m benchmarks.bench_near_objects``.

Stores one object of ``--rows`` x ``--cols`` pixels (13 uint16 PNG frames of a Ward
material, 13 cm wide) on a hemisphere rig of 13 point LEDs 30-36 cm away with
``camera.pixel_size_cm`` (``--resolution`` degrees), so its Wiener estimator is of kind
``near_field`` (`models.estimators.varying`), then prints, in process (an application
created here, no HTTP server), CPU and wall seconds of (and CPU seconds per Mpx of the
pixels each answers):

- ``POST /v1/objects`` (its 201: full resolution stored);
- the first relit full-resolution tile (each pixel's own estimator, exactly) and the same
  tile again, each for a new light (its auto-exposure sample relit too);
- every relit tile of the full-resolution level, for another new light;
- the pixel endpoint at a corner (with its own error_std), the IIIF full image at full
  size, and the RTI exports ptm and bln (R = 8) as PNG planes.

Figures are printed, never asserted.
"""

from __future__ import annotations

import argparse
import base64
import json
import math
import tempfile
import time
from collections.abc import Callable, Sequence
from typing import Any

import imagecodecs
import numpy as np
from fastapi.testclient import TestClient

from models.directions import direction_weights, hemisphere
from models.lights import PointLight, illumination_to_spec
from models.near_field import pixel_points
from models.sample_sets import sample_set
from service.app import create_app
from service.settings import Settings

__all__ = ["main"]

_TRAINING = {"model": "ward", "count": 30, "seed": 0,
             "ranges": {"rho_d": [0.05, 0.9], "rho_s": [0.0, 0.3], "alpha": [0.15, 0.4]},
             "normals": {"max_tilt_deg": 30.0, "count": 3, "seed": 1}}  # fmt: skip
_TILE = 256


def _leds() -> list[PointLight]:
    leds = [PointLight((0.0, 0.0, 35.0), mu=1.0, intensity=2.0e7)]
    for ring, (elevation, distance) in enumerate([(30, 30.0), (60, 36.0)]):
        for k in range(6):
            az, el = math.radians(60 * k + 30 * ring), math.radians(elevation)
            S = distance * np.array(
                [math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)]
            )
            leds.append(PointLight(tuple(S), mu=1.0, intensity=2.0e7))
    return leds


def _frames(leds: list[PointLight], domain: Any, rows: int, cols: int) -> np.ndarray:
    """(m, rows, cols) uint16 frames of one Ward material under the LEDs (the LED model
    of docs/method.md, each ray split over the domain)."""
    points = pixel_points((rows, cols), 13.0 / (cols - 1)).reshape(-1, 3)
    field = sample_set({"model": "ward", "parameters": {"rho_d": [0.5], "rho_s": [0.1],
                        "alpha": [0.3]}}).fields(domain.vectors)[0]  # fmt: skip
    S = np.array([led.position_cm for led in leds])
    axis = np.array([led.resolved_axis() for led in leds])
    d = S[None] - points[:, None]
    r = np.linalg.norm(d, axis=-1)
    w = d / r[..., None]
    E = 2.0e7 * np.maximum(-(w * axis).sum(-1), 0.0)
    v = E / r**2 * (direction_weights(domain, w.reshape(-1, 3)) @ field).reshape(r.shape)
    return np.ascontiguousarray(np.rint(v.T.reshape(len(leds), rows, cols)), np.uint16)


def _timed(run: Callable[[], Any]) -> tuple[Any, float, float]:
    cpu, wall = time.process_time(), time.perf_counter()
    result = run()
    return result, time.process_time() - cpu, time.perf_counter() - wall


def _ok(answer: Any) -> Any:
    if answer.status_code not in (200, 201):
        raise SystemExit(f"{answer.request.url}: {answer.status_code} {answer.text[:300]}")
    return answer


def _light(direction: Sequence[float]) -> str:
    return json.dumps({"directional": {"direction": list(direction)}})


def run(rows: int, cols: int, resolution_deg: float) -> list[tuple[str, float, float, int]]:
    """The figures: (what, CPU s, wall s, pixels answered)."""
    leds, domain = _leds(), hemisphere(resolution_deg)
    frames = _frames(leds, domain, rows, cols)
    files = [("images", (f"led_{i:02d}.png", bytes(imagecodecs.png_encode(f)), "image/png"))
             for i, f in enumerate(frames)]  # fmt: skip
    figures = []
    with (
        tempfile.TemporaryDirectory() as data,
        TestClient(create_app(Settings(data_dir=data))) as http,
    ):
        rig = {"label": "near LEDs", "camera": {"pixel_size_cm": 13.0 / (cols - 1)},
               "directions": {"hemisphere": {"resolution_deg": resolution_deg}},
               "illuminations": [illumination_to_spec(led) for led in leds]}  # fmt: skip
        rig_id = _ok(http.post("/v1/rigs", json=rig)).json()["id"]
        training = {"method": "wiener", "samples": _TRAINING, "noise": {"relative": 0.02}}
        estimator = _ok(http.post(f"/v1/rigs/{rig_id}/estimators", json=training)).json()
        assert estimator["kind"] == "near_field"
        body = {"estimator_id": estimator["id"]}
        built, cpu, wall = _timed(lambda: _ok(http.post("/v1/objects", files=files, data=body)))
        figures.append(("POST /v1/objects (201)", cpu, wall, rows * cols))
        obj = built.json()
        base = f"/v1/objects/{obj['id']}"
        top = obj["max_level"]
        tile = f"{base}/tiles/{top}/0/0.tif"
        for what in ("first relit tile", "the same tile, new light"):
            query = {"light": _light([0.1 * len(figures), 0.2, 0.9])}
            _, cpu, wall = _timed(lambda q=query: _ok(http.get(tile, params=q)))
            figures.append((what, cpu, wall, min(rows, _TILE) * min(cols, _TILE)))
        light = _light([-0.3, 0.1, 0.9])
        tiles = [(c, r) for r in range(-(-rows // _TILE)) for c in range(-(-cols // _TILE))]

        def every_tile() -> None:
            for c, r in tiles:
                _ok(http.get(f"{base}/tiles/{top}/{c}/{r}.tif", params={"light": light}))

        _, cpu, wall = _timed(every_tile)
        figures.append((f"all {len(tiles)} full-resolution relit tiles", cpu, wall, rows * cols))
        _, cpu, wall = _timed(lambda: _ok(http.get(f"{base}/pixels/0,0")))
        figures.append(("pixel endpoint (0, 0)", cpu, wall, 1))
        view = base64.urlsafe_b64encode(json.dumps({"light": json.loads(light)}).encode())
        iiif = f"{base}/iiif/{view.decode().rstrip('=')}/full/max/0/default.tif"
        _, cpu, wall = _timed(lambda: _ok(http.get(iiif)))
        figures.append(("IIIF full/max tif", cpu, wall, rows * cols))
        export = f"{base}/export/relight"
        for kind, extra in (("ptm", {}), ("bln", {"resolution": 8})):
            query = {"type": kind, "format": "png", **extra}
            _, cpu, wall = _timed(lambda q=query: _ok(http.get(export, params=q)))
            figures.append((f"RTI export {kind} png", cpu, wall, rows * cols))
    return figures


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=24)
    parser.add_argument("--cols", type=int, default=32)
    parser.add_argument("--resolution", type=float, default=15.0, help="domain, degrees")
    args = parser.parse_args(argv)
    pixels = args.rows * args.cols
    print(f"near-field object {args.rows} x {args.cols} = {pixels} px, "
          f"{args.resolution:g}-degree domain, 13 LEDs")  # fmt: skip
    for what, cpu, wall, answered in run(args.rows, args.cols, args.resolution):
        print(f"  {what:<40} {cpu:8.2f} s CPU {wall:8.2f} s wall "
              f"({1e6 * cpu / answered:9.1f} s CPU/Mpx of {answered} px)")  # fmt: skip


if __name__ == "__main__":
    main()
