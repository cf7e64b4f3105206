"""Imports of RTI files as objects: ``POST /v1/objects`` with a relight zip, .ptm or .rti.

Offers
------
- `IMPORT_MEDIA_TYPES`: the request Content-Types read as RTI files.
- `import_rti(catalogue, content, label) -> (stored, created)`.

An imported file becomes three stored values, each by its content id (the same file
again is the same object, 200):

- a hemisphere rig: the directions ``{"hemisphere": {"resolution_deg":
  IMPORT_RESOLUTION_DEG}}``, the camera straight above, and one directional light of
  intensity 1 per light of the file (its ``lights``; the light from straight above when
  it has none), so that the rig's illuminations are the capture's lights;
- an estimator of the kind ``rti`` (`models.rti.estimator.RTIBasisEstimator`): the
  file's basis on the rig's directions, whose relighting is (H_new B) c;
- the object: its pixel vectors are the coefficients c (H, W, 3, k) per colour, in
  display units (a relit value of 1 is full scale: tiles at ``scale=255`` show the
  file's own 8-bit rendering). LRGB files are stored as RGB coefficients
  (colour k times luminance coefficient j: the same relighting). Bilinear (PCA, ``mrgb``)
  zips, whose basis differs per colour, store the file's basis at the rig's directions
  as the estimator's matrix and each colour's (1, plane values) in a block of its own
  (`models.rti.estimator.bilinear_matrix`): 3 (K + 1) values per pixel and colour.
"""

from __future__ import annotations

import hashlib
from typing import TYPE_CHECKING, Any

import numpy as np

from models.directions import hemisphere
from models.domain import domain_of, system_matrix
from models.lights import illumination_from_spec
from models.rti.bases import lights_above
from models.rti.estimator import BILINEAR, RTIBasisEstimator, bilinear_matrix, bilinear_vectors
from service.errors import Unprocessable
from service.identity import estimator_id as make_estimator_id
from service.identity import rig_id as make_rig_id
from service.objects.pyramid import level_shape, max_level_of
from service.objects.schemas import TILE_SIZE
from service.objects.service import store_object
from service.rti.formats import RTIImage, read_rti_file
from service.storage.base import NotFoundError, StoredEstimator, StoredObject, StoredRig, utc_now

if TYPE_CHECKING:
    from service.catalogue import Catalogue

__all__ = ["IMPORT_MEDIA_TYPES", "IMPORT_RESOLUTION_DEG", "import_rti"]

IMPORT_MEDIA_TYPES = ("application/zip", "application/x-ptm", "application/x-rti")
#: The spacing of the imported rig's directions: a directional light between them is
#: relit by the interpolation of the basis over their triangle.
IMPORT_RESOLUTION_DEG = 3.0
#: Lights of a file nearer the horizon than this (z) are not kept as illuminations.
_MIN_LIGHT_Z = 0.02


def _coefficients(image: RTIImage) -> tuple[np.ndarray, str]:
    """``(c (H, W, 3, k) float32, basis name)`` of a file."""
    H, W = image.height, image.width
    if image.type == "bilinear":
        return bilinear_vectors(image.planes), BILINEAR
    planes = image.planes
    if image.colorspace == "lrgb":
        colour, luminance = planes[..., :3], planes[..., 3:]
        c = colour[..., :, None] * luminance[..., None, :]
    else:
        c = planes.reshape(H, W, -1, 3).transpose(0, 1, 3, 2)
    k = c.shape[-1]
    basis = image.type if image.type == "ptm" else image.type + ("" if k == 9 else "2")
    return np.ascontiguousarray(c, dtype=np.float32), basis


def _lights(image: RTIImage) -> list[list[float]]:
    lights = image.lights
    if lights is None or not np.all(np.isfinite(lights)):
        return [[0.0, 0.0, 1.0]]
    kept = lights_above(lights, _MIN_LIGHT_Z)
    return [[float(x) for x in row] for row in kept] or [[0.0, 0.0, 1.0]]


def _rig(catalogue: Catalogue, lights: list[list[float]]) -> StoredRig:
    definition: dict[str, Any] = {
        "directions": {"hemisphere": {"resolution_deg": IMPORT_RESOLUTION_DEG}},
        "camera": {"direction": [0.0, 0.0, 1.0]},
        "sensitivity": 1.0,
        "illuminations": [{"directional": {"direction": light}} for light in lights],
    }
    identity = make_rig_id(definition)
    try:
        return catalogue.store.get_rig(identity)
    except NotFoundError:
        pass
    illuminations = [illumination_from_spec(spec) for spec in definition["illuminations"]]
    H = system_matrix(illuminations, domain_of(definition), 1.0)
    candidate = StoredRig(
        id=identity,
        label="imported RTI",
        definition=definition,
        created_at=utc_now(),
        H=np.ascontiguousarray(H, dtype=np.float64),
    )
    return catalogue.store.put_rig(candidate)[0]


def _estimator(
    catalogue: Catalogue, rig: StoredRig, image: RTIImage, basis: str
) -> StoredEstimator:
    request: dict[str, Any] = {"import": "rti", "basis": basis}
    matrix = None
    directions = hemisphere(IMPORT_RESOLUTION_DEG).vectors
    if basis == BILINEAR:
        # the file's own basis: the estimator is the file's (its digest names it)
        R, nodes = int(image.extra["resolution"]), np.asarray(image.extra["basis"])
        matrix = bilinear_matrix(directions, nodes, R)
        digest = hashlib.sha256(np.ascontiguousarray(nodes, dtype="<f8").tobytes())
        request.update(resolution=R, basis_sha256=digest.hexdigest())
    identity = make_estimator_id(rig.id, request)
    try:
        return catalogue.store.get_estimator(identity)
    except NotFoundError:
        pass
    arrays, metadata = RTIBasisEstimator(basis, directions, matrix).to_stored()
    candidate = StoredEstimator(
        id=identity,
        rig_id=rig.id,
        request=request,
        metadata=metadata,
        created_at=utc_now(),
        arrays=arrays,
    )
    return catalogue.store.put_estimator(candidate)[0]


def _metadata(c: np.ndarray, method: str, source: str) -> dict[str, Any]:
    height, width, channels, m = c.shape
    levels = max_level_of(width, height) + 1
    pixels = sum(
        level_shape(width, height, level)[0] * level_shape(width, height, level)[1]
        for level in range(levels)
    )
    return {
        "width": width,
        "height": height,
        "channels": channels,
        "channel_axis": True,
        "m": m,
        "dtype": c.dtype.name,
        "dark": False,
        "white": False,
        "white_reflectance": 1.0,
        "tile_size": TILE_SIZE,
        "max_level": levels - 1,
        "method": method,
        "kind": "rti",
        "layers": ["relit", "brdf"],
        "exposure_reference": 1.0,
        "warnings": [],
        "imported": source,
        "bytes": int(pixels * channels * m * c.dtype.itemsize),
    }


def import_rti(
    catalogue: Catalogue, content: bytes, label: str | None
) -> tuple[StoredObject, bool]:
    """Store an RTI file (relight zip, .ptm, .rti) as an object.

    Raises
    ------
    Unprocessable
        A damaged, unknown or unsupported file (the problem says what is wrong).
    """
    image = read_rti_file(content)
    c, basis = _coefficients(image)
    if not np.all(np.isfinite(c)):
        raise Unprocessable("the RTI file's coefficients are not finite (scales or biases)")
    rig = _rig(catalogue, _lights(image))
    estimator = _estimator(catalogue, rig, image, basis)
    source = f"{image.type} {image.colorspace}"
    return store_object(
        catalogue,
        estimator.id,
        rig.id,
        c,
        lambda: _metadata(c, estimator.metadata["method"], source),
        label,
    )
