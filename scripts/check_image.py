"""Checks of the running image, for scripts/test-image (run with the project's venv).

``check_image.py first URL PORT VOLUME``: wait for readiness, register a rig, train an
estimator, estimate over .npy (compared with W v + b from the served matrix), check that
the process listening on PORT runs as the image's unprivileged user (uid 10001, not
root), and remember the ids beside VOLUME.

``check_image.py restarted URL PORT VOLUME``: after a restart on the same volume, the
rig and the estimator are still served, with the same estimate.
"""

from __future__ import annotations

import io
import json
import re
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np

READY_TIMEOUT_S = 120.0
BRDF_UID = 10001

RIG = {
    "label": "image check",
    "view_deg": 45.0,
    "angles_deg": {"start": 0, "stop": 80, "step": 10},
    "illuminations": [
        {"source_array": {"centre_deg": centre, "distance_cm": 10.0}}
        for centre in (12.0, 27.0, 41.0, 56.0, 69.0)
    ],
}
TRAINING = {
    "method": "wiener",
    "samples": {
        "model": "ward",
        "parameters": {"rho_d": [0.1, 0.4, 0.7], "rho_s": [0.05, 0.2], "alpha": [0.1, 0.3]},
    },
    "noise": {"relative": 0.02},
}
NPY = {"content-type": "application/x-npy", "accept": "application/x-npy"}


def fail(message: str) -> None:
    print(f"check_image: FAILED: {message}", file=sys.stderr)
    sys.exit(1)


def wait_ready(url: str) -> None:
    deadline = time.monotonic() + READY_TIMEOUT_S
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"{url}/v1/ready", timeout=2.0).status_code == 200:
                return
        except httpx.TransportError:
            pass
        time.sleep(0.2)
    fail(f"{url}/v1/ready did not answer 200 within {READY_TIMEOUT_S:g} s")


def npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=False)
    return buffer.getvalue()


def estimate(url: str, estimator_id: str) -> np.ndarray:
    pixels = np.random.default_rng(7).random((100, 5)).astype(np.float32)
    answer = httpx.post(
        f"{url}/v1/estimators/{estimator_id}/estimate", content=npy(pixels), headers=NPY
    )
    if answer.status_code != 200:
        fail(f"estimate answered {answer.status_code}: {answer.text}")
    brdf = np.load(io.BytesIO(answer.content), allow_pickle=False)
    matrix = httpx.get(f"{url}/v1/estimators/{estimator_id}/matrix").json()
    expected = pixels.astype(np.float64) @ np.asarray(matrix["W"]).T + np.asarray(matrix["b"])
    if brdf.shape != (100, 9):
        fail(f"the estimate has shape {brdf.shape}, expected (100, 9)")
    # float32 pixels give float32 BRDFs: compare at float32 precision of the values' scale
    error = float(np.max(np.abs(brdf - expected)))
    if error > 1e-5 * float(np.max(np.abs(expected))):
        fail(f"the estimate is not W v + b (largest difference {error:.3g})")
    return brdf


def listener_uids(port: int) -> set[int]:
    """The real, effective, saved and file-system uids of the process listening on port."""
    out = subprocess.run(
        ["ss", "-ltnpH", f"sport = :{port}"], capture_output=True, text=True, check=True
    ).stdout
    pids = {int(pid) for pid in re.findall(r"pid=(\d+)", out)}
    if not pids:
        fail(f"no process listens on port {port}")
    uids: set[int] = set()
    for pid in pids:
        status = Path(f"/proc/{pid}/status").read_text()
        line = next(line for line in status.splitlines() if line.startswith("Uid:"))
        uids.update(int(value) for value in line.split()[1:])
    return uids


def main(phase: str, url: str, port: int, volume: Path) -> None:
    state = volume.with_name(volume.name + ".state.json")
    wait_ready(url)
    if phase == "first":
        rig = httpx.post(f"{url}/v1/rigs", json=RIG, timeout=60.0)
        if rig.status_code != 201:
            fail(f"registration answered {rig.status_code}: {rig.text}")
        rig_id = rig.json()["id"]
        trained = httpx.post(f"{url}/v1/rigs/{rig_id}/estimators", json=TRAINING, timeout=120.0)
        if trained.status_code != 201:
            fail(f"training answered {trained.status_code}: {trained.text}")
        estimator_id = trained.json()["id"]
        brdf = estimate(url, estimator_id)
        uids = listener_uids(port)
        if uids != {BRDF_UID}:
            fail(f"the server runs with uids {sorted(uids)}, expected only {BRDF_UID} (brdf)")
        if not any(volume.iterdir()):
            fail(f"nothing was written to the volume {volume}")
        state.write_text(
            json.dumps({"rig": rig_id, "estimator": estimator_id, "brdf": brdf.tolist()})
        )
        print(
            f"check_image: first run ok (rig {rig_id[:12]}, estimator {estimator_id[:12]}, "
            f"uid {BRDF_UID})",
            file=sys.stderr,
        )
        return
    remembered = json.loads(state.read_text())
    rigs = httpx.get(f"{url}/v1/rigs").json()
    if rigs["total"] != 1 or rigs["items"][0]["id"] != remembered["rig"]:
        fail(f"after the restart the rigs are {rigs}")
    if httpx.get(f"{url}/v1/estimators/{remembered['estimator']}").status_code != 200:
        fail("after the restart the estimator is gone")
    brdf = estimate(url, remembered["estimator"])
    if not np.array_equal(brdf, np.asarray(remembered["brdf"], dtype=brdf.dtype)):
        fail("after the restart the same pixels give another estimate")
    print("check_image: restart on the same volume ok", file=sys.stderr)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]), Path(sys.argv[4]))
