"""A synthetic photographed object for the image tests (not a test module).

A Ward parameter map (smooth in rho_d and rho_s, two values of alpha) is rendered
through the rig's ray-exact forward model (`models.system.simulate_exact`), multiplied
by a known spatial fall-off per illumination (near lights and vignetting), offset by a
known dark level, given 0.5 % camera noise and quantised to 16 bits. White frames are a
perfect diffuser under the same fall-off and dark level, so flat-fielding undoes the
fall-off exactly. Everything the tests compare against (true parameters, true BRDFs on
the grid, the noise-free pixel vectors) comes with it.

The object tests share its service side here too: `train_estimator` (a Wiener estimator
of its rig, in process), `open_object_client` (an app whose store holds that rig and
estimator), `upload_object` and `object_fixtures` (a test module's ``scene``,
``estimator`` and ``client`` fixtures).

Its hemisphere twin (``make_object(..., hemisphere=True)``, issue 18: both kinds of rig
pass the same suites) is the same parameter map, facing the camera, under seven
directional lights (`DOME_LIGHTS`) on a coarse 15-degree domain (`DOME_DOMAIN`): its
reflectance fields f = rho max(0, n . w) (`models.reflectance.hemisphere`) through
H = s L (`models.system.system_matrix`), and white frames of a perfect diffuser, whose
field is max(0, w_z), under the same fall-off.
"""

from __future__ import annotations

import io
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import imagecodecs
import numpy as np
import pytest
import tifffile
from fastapi.testclient import TestClient

from models.directions import hemisphere
from models.domain import Domain, training_samples
from models.estimators import Estimator, train
from models.grid import AngleGrid
from models.lights import SourceArray, illumination_to_spec
from models.lights.hemisphere import directional_from_angles
from models.noise import RelativeNoise
from models.reflectance import WARD, sample_brdfs
from models.reflectance.hemisphere import reflectance_field
from models.sample_sets import sample_set
from models.system import simulate_exact, system_matrix
from service.app import create_app
from service.settings import Settings
from service.storage.base import StoredEstimator, StoredRig

__all__ = [
    "DOME_DOMAIN",
    "DOME_LIGHTS",
    "ESTIMATOR_ID",
    "GRID",
    "ILLUMINATIONS",
    "RIG_ID",
    "TRAINING",
    "VIEW_DEG",
    "SyntheticObject",
    "make_object",
    "npy_bytes",
    "object_files",
    "object_fixtures",
    "open_object_client",
    "png_bytes",
    "rig_definition",
    "tiff_bytes",
    "train_estimator",
    "upload_object",
]

VIEW_DEG = 45.0
GRID = AngleGrid.from_range(-80.0, 80.0, 4.0)
ILLUMINATIONS = tuple(
    SourceArray(centre_deg=c, distance_cm=10.0) for c in (-55, -35, -15, 5, 25, 45, 65)
)
#: Ward training grid of the test estimator (the object's parameters lie inside it).
TRAINING = {
    "rho_d": [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7],
    "rho_s": [0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3],
    "alpha": [0.15, 0.2, 0.25, 0.3, 0.35],
}
#: The hemisphere twin's lights: seven directional lights, elevations 35 to 80 degrees on
#: the golden angle, and its domain (n = 104).
DOME_LIGHTS = tuple(
    directional_from_angles((137.508 * i) % 360.0, 35.0 + 45.0 * i / 6.0) for i in range(7)
)
DOME_DOMAIN = hemisphere(15.0)
DARK_LEVEL = 900.0
FULL_SCALE = 40_000.0  # brightest noise-free value above the dark level
NOISE_RELATIVE = 0.005


def rig_definition(sensitivity: float, *, hemisphere: bool = False) -> dict:
    """The rig of the synthetic camera in the API's JSON form (or of its hemisphere twin)."""
    if hemisphere:
        return {
            "label": "synthetic image dome",
            "directions": {"hemisphere": {"resolution_deg": 15.0}},
            "sensitivity": sensitivity,
            "illuminations": [illumination_to_spec(light) for light in DOME_LIGHTS],
        }
    return {
        "label": "synthetic image rig",
        "view_deg": VIEW_DEG,
        "angles_deg": {"start": GRID.degrees[0], "stop": GRID.degrees[-1], "step": 4.0},
        "sensitivity": sensitivity,
        "illuminations": [illumination_to_spec(i) for i in ILLUMINATIONS],
    }


@dataclass(frozen=True)
class SyntheticObject:
    """One rendered object.

    Attributes
    ----------
    params : dict of str to (H, W) ndarray
        The true Ward parameters per pixel.
    brdf : (H, W, n) ndarray
        The true luminance factors on the grid (the hemisphere twin: the true
        reflectance fields on its directions).
    sensitivity : float
        The camera sensitivity s of the rig (raw units per unit of sum rho E).
    H : (m, n) ndarray
        The rig's system matrix.
    v : (H, W, m) ndarray
        Noise-free pixel vectors without fall-off (what a flat-field recovers).
    falloff : (m, H, W) ndarray
        The spatial fall-off of each illumination (1 at the object's centre line).
    raw : (m, H, W) uint16 ndarray
        The photographs.
    dark : (H, W) uint16 ndarray
        The dark frame.
    white : (m, H, W) uint16 ndarray
        The white-target frames.
    domain : AngleGrid or DirectionSet
        The rig's domain.
    lights : tuple of dict
        The rig's illuminations in the API's JSON form.
    """

    params: dict[str, np.ndarray]
    brdf: np.ndarray
    sensitivity: float
    H: np.ndarray
    v: np.ndarray
    falloff: np.ndarray
    raw: np.ndarray
    dark: np.ndarray
    white: np.ndarray
    domain: Domain = GRID
    lights: tuple[dict, ...] = tuple(illumination_to_spec(i) for i in ILLUMINATIONS)

    @property
    def hemisphere(self) -> bool:
        return not isinstance(self.domain, AngleGrid)

    def rig_definition(self) -> dict:
        """The object's rig in the API's JSON form."""
        return rig_definition(self.sensitivity, hemisphere=self.hemisphere)


def _dome_units(params: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fields (H, W, n), pixel values at s = 1 (H, W, m) and a white diffuser's (m,)."""
    fields = reflectance_field(WARD, DOME_DOMAIN.vectors, **params)  # batch (H, W)
    H = system_matrix(DOME_LIGHTS, DOME_DOMAIN, 1.0)
    white = H @ np.maximum(DOME_DOMAIN.vectors[:, 2], 0.0)
    return fields, fields @ H.T, white


def make_object(
    height: int = 32, width: int = 48, seed: int = 11, *, hemisphere: bool = False
) -> SyntheticObject:
    """Render the synthetic object (see the module docstring)."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:height, 0:width]
    u, w = x / (width - 1), y / (height - 1)
    params = {
        "rho_d": 0.15 + 0.5 * u,
        "rho_s": 0.02 + 0.25 * w,
        "alpha": np.where((x // 8 + y // 8) % 2 == 0, 0.2, 0.3),
    }
    if hemisphere:
        brdf, unit, white_unit = _dome_units(params)
    else:
        unit = simulate_exact(WARD, params, ILLUMINATIONS, VIEW_DEG)
        white_unit = simulate_exact(
            WARD, {"rho_d": 1.0, "rho_s": 0.0, "alpha": 0.2}, ILLUMINATIONS, VIEW_DEG
        )
        brdf = WARD.evaluate(GRID.radians, np.deg2rad(VIEW_DEG), **params)
    sensitivity = FULL_SCALE / float(max(unit.max(), white_unit.max()))
    v = sensitivity * unit
    white_v = sensitivity * white_unit
    m = len(ILLUMINATIONS)
    centre = np.hypot(u - 0.5, w - 0.5)
    falloff = np.stack(
        [
            (1.0 - 0.3 * centre**2) * (0.75 + 0.25 * np.cos(np.pi * (u - i / (m - 1))))
            for i in range(m)
        ]
    )
    dark = DARK_LEVEL + 20.0 * w
    signal = falloff * np.moveaxis(v, -1, 0)
    noisy = signal * (1.0 + NOISE_RELATIVE * rng.standard_normal(signal.shape))
    raw = np.rint(dark + noisy).clip(0, 65535).astype(np.uint16)
    white = np.rint(dark + falloff * white_v[:, None, None]).clip(0, 65535).astype(np.uint16)
    lights, domain = (DOME_LIGHTS, DOME_DOMAIN) if hemisphere else (ILLUMINATIONS, GRID)
    return SyntheticObject(
        params=params,
        brdf=brdf,
        sensitivity=sensitivity,
        H=system_matrix(lights, domain, sensitivity),
        v=v,
        falloff=falloff,
        raw=raw,
        dark=np.rint(dark).astype(np.uint16),
        white=white,
        domain=domain,
        lights=tuple(illumination_to_spec(light) for light in lights),
    )


def tiff_bytes(frames: np.ndarray) -> bytes:
    """A multi-page TIFF (one page per leading index) written by tifffile."""
    buffer = io.BytesIO()
    photometric = "rgb" if frames.ndim == 4 else "minisblack"
    with tifffile.TiffWriter(buffer) as writer:
        for frame in frames:
            writer.write(frame, photometric=photometric)
    return buffer.getvalue()


def png_bytes(frame: np.ndarray) -> bytes:
    """One PNG written by imagecodecs."""
    return bytes(imagecodecs.png_encode(frame))


def npy_bytes(array: np.ndarray) -> bytes:
    """A ``.npy`` written by numpy."""
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=False)
    return buffer.getvalue()


# --- the object tests' service side -------------------------------------------------

RIG_ID = "c" * 64
ESTIMATOR_ID = "d" * 64


def train_estimator(scene: SyntheticObject) -> Estimator:
    """A Wiener estimator of the scene's rig, trained in process."""
    if scene.hemisphere:  # Ward fields facing the camera on the rig's directions
        fields = training_samples(sample_set({"model": WARD, "parameters": TRAINING}), scene.domain)
        return train("wiener", scene.H, samples=fields, noise=RelativeNoise(NOISE_RELATIVE))
    samples = sample_brdfs(WARD, GRID, VIEW_DEG, TRAINING)
    return train(
        "wiener",
        scene.H,
        samples=samples,
        noise=RelativeNoise(NOISE_RELATIVE),
        angles_deg=GRID.degrees,
    )


def open_object_client(
    store_settings: dict, scene: SyntheticObject, estimator: Estimator, **settings: Any
) -> TestClient:
    """An entered client of an app whose store holds the scene's rig and the estimator."""
    app = create_app(Settings(**store_settings, **settings))
    client = TestClient(app, raise_server_exceptions=False)
    client.__enter__()
    store = app.state.store
    store.put_rig(StoredRig(RIG_ID, "synthetic", scene.rig_definition(), "", scene.H))
    arrays, metadata = estimator.to_stored()
    store.put_estimator(
        StoredEstimator(ESTIMATOR_ID, RIG_ID, {"method": "wiener"}, metadata, "", arrays)
    )
    return client


def object_files(scene: SyntheticObject, *, dark: bool = True, white: bool = True) -> list:
    """The multipart files of an upload: the stack, and its dark and white frames."""
    files = [("images", ("stack.tif", tiff_bytes(scene.raw), "image/tiff"))]
    if dark:
        files.append(("dark", ("dark.png", png_bytes(scene.dark), "image/png")))
    if white:
        files.append(("white", ("white.tif", tiff_bytes(scene.white), "image/tiff")))
    return files


def upload_object(client: TestClient, scene: SyntheticObject, **kwargs: Any) -> Any:
    """``POST /v1/objects`` of the scene (``estimator_id``, ``label``, ``dark``, ``white``)."""
    data = {
        "estimator_id": kwargs.pop("estimator_id", ESTIMATOR_ID),
        "label": kwargs.pop("label", "vase"),
    }
    return client.post("/v1/objects", files=object_files(scene, **kwargs), data=data)


def object_fixtures(height: int, width: int) -> tuple[Any, Any, Any]:
    """A test module's fixtures ``scene``, ``estimator`` and ``client`` of an object test.

    ``scene, estimator, client = object_fixtures(HEIGHT, WIDTH)`` at module level gives
    the synthetic object of that size and its estimator (once per module) and an entered
    client on the test's store holding both (per test).
    """

    @pytest.fixture(scope="module")
    def scene() -> SyntheticObject:
        return make_object(height=height, width=width)

    @pytest.fixture(scope="module")
    def estimator(scene: SyntheticObject) -> Estimator:
        return train_estimator(scene)

    @pytest.fixture
    def client(store_settings: dict, scene: SyntheticObject, estimator: Estimator) -> Iterator:
        client = open_object_client(store_settings, scene, estimator)
        yield client
        client.__exit__(None, None, None)

    return scene, estimator, client
