"""The simplest object an image service can show: one illumination, an inverse estimator.

With one illumination on a one-angle grid, H = [[1]] and the inverse estimator is W = [[1]]:
relit under its own illumination, every pixel comes back as it was captured. The IIIF
tests (`tests.service.test_objects_iiif_limits`, `tests.service.test_iiif_validator`)
upload 8-bit RGB images through the public API into such an object. Its hemisphere
twin, `ONE_LIGHT_DOME`, has one directional light from the zenith on a domain of three
directions, the zenith first (an explicit domain holds at least three): H = [[1, 0, 0]],
and its pseudo-inverse estimator W = H^+ = [[1], [0], [0]] relights every pixel under the
light as it was captured, so the IIIF suites run on both kinds of rig.
"""

from __future__ import annotations

from typing import Any

import imagecodecs
import numpy as np

__all__ = ["ONE_LIGHT_DOME", "ONE_LIGHT_RIG", "store_image"]

#: One measured illumination of intensity 1 on a grid of one angle: H = [[1]].
ONE_LIGHT_RIG: dict[str, Any] = {
    "label": "one light",
    "view_deg": 45.0,
    "angles_deg": [30.0],
    "illuminations": [{"measured": [1.0]}],
}


#: One directional light of intensity 1 from the first of three directions: H = [[1, 0, 0]].
ONE_LIGHT_DOME: dict[str, Any] = {
    "label": "one light from the zenith",
    "directions": [[0.0, 0.0, 1.0], [0.6, 0.0, 0.8], [0.0, 0.6, 0.8]],
    "illuminations": [{"directional": {"direction": [0.0, 0.0, 1.0]}}],
}


def store_image(
    client: Any,
    image: np.ndarray,
    headers: dict[str, str] | None = None,
    *,
    hemisphere: bool = False,
) -> str:
    """Store ``image`` ((H, W, 3) uint8) as an object of an inverse estimator; its id.

    ``client`` is a TestClient or an httpx client on a server's root; ``hemisphere``
    stores it on `ONE_LIGHT_DOME` (with its pseudo-inverse) instead of `ONE_LIGHT_RIG`.
    """
    headers = headers or {}
    definition = ONE_LIGHT_DOME if hemisphere else ONE_LIGHT_RIG
    method = "pseudo_inverse" if hemisphere else "inverse"
    rig = client.post("/v1/rigs", json=definition, headers=headers)
    assert rig.status_code in (200, 201), rig.text
    estimator = client.post(
        f"/v1/rigs/{rig.json()['id']}/estimators", json={"method": method}, headers=headers
    )
    assert estimator.status_code in (200, 201), estimator.text
    png = bytes(imagecodecs.png_encode(np.ascontiguousarray(image, dtype=np.uint8)))
    stored = client.post(
        "/v1/objects",
        files={"images": ("capture.png", png, "image/png")},
        data={"estimator_id": estimator.json()["id"]},
        headers=headers,
    )
    assert stored.status_code in (200, 201), stored.text
    return stored.json()["id"]
