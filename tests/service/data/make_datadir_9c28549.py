"""Make ``datadir_9c28549``: a data directory written by the service at commit 9c28549.

Run with that commit's tree first on the path (its own service, models and tests)::

    git archive 9c28549 | tar -x -C /tmp/old
    PYTHONPATH=/tmp/old:/tmp/old/client python tests/service/data/make_datadir_9c28549.py

It registers two rigs, trains an estimator of each and uploads one object through the
HTTP API, writes what that version answered to ``expected.json`` and packs both into
``datadir_9c28549.tar.gz`` beside this file (`tests.service.test_storage_upgrade` opens
the directory with this version and compares).
"""

from __future__ import annotations

import json
import tarfile
import tempfile
from pathlib import Path

from fastapi.testclient import TestClient

from service.app import create_app
from service.settings import Settings
from tests.service._images_synthetic import make_object, png_bytes, rig_definition, tiff_bytes
from tests.service.conftest import SMALL_RIG, WARD_GRID, WIENER_REQUEST

ARCHIVE = Path(__file__).parent / "datadir_9c28549.tar.gz"
PIXELS = [[0.2, 0.3, 0.4, 0.3, 0.2], [1.0, 0.9, 0.7, 0.5, 0.3]]


def main() -> None:
    with tempfile.TemporaryDirectory() as scratch:
        write(Path(scratch))
        with tarfile.open(ARCHIVE, "w:gz") as archive:
            for name in ("data", "expected.json"):
                archive.add(Path(scratch) / name, arcname=name)


def write(here: Path) -> None:
    scene = make_object(height=24, width=20)
    expected: dict = {}
    with TestClient(create_app(Settings(data_dir=here / "data"))) as client:
        small = client.post("/v1/rigs", json=SMALL_RIG).json()["id"]
        small_est = client.post(f"/v1/rigs/{small}/estimators", json=WIENER_REQUEST).json()["id"]
        image_rig = client.post("/v1/rigs", json=rig_definition(scene.sensitivity)).json()["id"]
        training = {"method": "wiener", "samples": WARD_GRID, "noise": {"relative": 0.01}}
        image_est = client.post(f"/v1/rigs/{image_rig}/estimators", json=training).json()["id"]
        files = [
            ("images", ("stack.tif", tiff_bytes(scene.raw), "image/tiff")),
            ("dark", ("dark.png", png_bytes(scene.dark), "image/png")),
            ("white", ("white.tif", tiff_bytes(scene.white), "image/tiff")),
        ]
        uploaded = client.post(
            "/v1/objects", files=files, data={"estimator_id": image_est, "label": "tile"}
        )
        assert uploaded.status_code == 201, uploaded.text
        object_id = uploaded.json()["id"]
        expected["rigs"] = {rig: client.get(f"/v1/rigs/{rig}").json() for rig in (small, image_rig)}
        expected["estimators"] = {
            est: client.get(f"/v1/estimators/{est}").json() for est in (small_est, image_est)
        }
        expected["objects"] = {object_id: client.get(f"/v1/objects/{object_id}").json()}
        expected["estimate"] = {
            "estimator_id": small_est,
            "pixels": PIXELS,
            "response": client.post(
                f"/v1/estimators/{small_est}/estimate", json={"pixels": PIXELS}
            ).json(),
        }
        expected["pixel"] = {
            "path": f"/v1/objects/{object_id}/pixels/3,5",
            "response": client.get(f"/v1/objects/{object_id}/pixels/3,5").json(),
        }
    (here / "expected.json").write_text(json.dumps(expected, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main()
