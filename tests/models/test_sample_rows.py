"""The sample sets' fields made in one array (models.reflectance.hemisphere's
add_materials_normals, the lobes' compiled loops Lobe.add_rows) against the reference
evaluation: ReflectanceFamily.evaluate_directions in NumPy (the materials one batch),
one component and one lobe at a time, times the cosine."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from models.directions import hemisphere
from models.estimators import train
from models.normals import cap_normals
from models.reflectance import FAMILIES, get_family, reflectance_field
from models.reflectance.hemisphere import add_materials_normals, ray_scales
from models.sample_sets import GridSet, LayeredSet, PriorSet, RandomSet, SampleSet, sample_set

DOMAIN = hemisphere(15)
W = DOMAIN.vectors
CAMERAS = {"zenith": np.array([0.0, 0.0, 1.0]), "oblique": np.array([0.5, -0.3, 0.0])}
CAMERAS["oblique"][2] = np.sqrt(1.0 - 0.34)
# tilts to 85 degrees: rays at grazing incidence, hidden rays and a camera near the horizon
NORMALS = np.vstack([cap_normals(85.0, 9, seed=4), [[0.0, 0.0, 1.0]]])
RTOL = 1e-12
"""The compiled loop runs the lobes' formulas in the same order on the same float64 inputs;
it may differ from NumPy's vectorised exp and sqrt in the last bits (a few ulp), and a
field's entries are summed over at most three lobes."""

RANGES = {
    "lambert": {"rho_d": [0.0, 1.0]},
    "ward": {"rho_d": [0.0, 1.0], "rho_s": [0.0, 1.0], "alpha": {"log": [0.008, 1.0]}},
    "cook_torrance": {"rho_d": [0.0, 1.0], "rho_s": [0.0, 1.0], "m": {"log": [0.008, 1.0]},
                      "f0": [0.0, 1.0]},
    "ggx": {"rho_d": [0.0, 1.0], "rho_s": [0.0, 1.0], "alpha": {"log": [0.008, 1.0]},
            "f0": [0.0, 1.0]},
    "blinn_phong": {"rho_d": [0.0, 1.0], "rho_s": [0.0, 1.0], "shininess": [0.0, 2000.0]},
    "oren_nayar": {"rho_d": [0.0, 1.0], "sigma": [0.0, 1.5]},
}  # fmt: skip


def _reference_rho(s: SampleSet, normals: np.ndarray, camera: np.ndarray) -> np.ndarray:
    """The set's luminance factors, one material at a time, (N K, n)."""
    if isinstance(s, PriorSet):
        return np.concatenate([_reference_rho(c, normals, camera) for _, c in s.components])
    if isinstance(s, LayeredSet):
        lobes = [
            _per_material(lobe.family, values, normals, camera)
            for lobe, values in zip(s.lobes, s.parameters(), strict=True)
        ]
        return sum(lobes[1:], lobes[0])
    params = s.parameters() if isinstance(s, RandomSet) else s._combos  # type: ignore[attr-defined]
    return _per_material(s.family, params, normals, camera)  # type: ignore[attr-defined]


def _per_material(family, params, normals, camera) -> np.ndarray:  # type: ignore[no-untyped-def]
    """NumPy's evaluation, the materials a (N, 1) batch against the (K, n) rays."""
    batch = {k: np.asarray(v)[:, None] for k, v in params.items()}
    return family.evaluate_directions(W, normals, camera, **batch).reshape(-1, W.shape[0])


def _reference_fields(s: SampleSet, normals: np.ndarray, camera: np.ndarray) -> np.ndarray:
    rho = _reference_rho(s, normals, camera).reshape(-1, *normals.shape[:1], W.shape[0])
    return (rho * np.maximum(normals @ W.T, 0.0)).reshape(-1, W.shape[0])


def _close(got: np.ndarray, expected: np.ndarray) -> None:
    assert got.shape == expected.shape
    assert np.all(np.isfinite(got))
    assert_allclose(got, expected, rtol=RTOL, atol=RTOL * float(np.abs(expected).max()))
    assert_array_equal(got == 0.0, expected == 0.0)  # the hidden rays stay exactly 0


class TestAddMaterialsNormals:
    @pytest.mark.parametrize("camera", list(CAMERAS))
    @pytest.mark.parametrize("name", list(FAMILIES))
    def test_every_family_against_numpy(self, name: str, camera: str) -> None:
        s = RandomSet(name, RANGES[name], 24, seed=7)
        c = CAMERAS[camera]
        visible, cosine = ray_scales(W, NORMALS, c)
        expected = _reference_rho(s, NORMALS, c)
        assert (expected == 0.0).any()  # hidden rays are exercised
        if get_family(name).lobe is not None:
            assert expected.max() > 10.0  # and sharp lobes (peaks far above 1)
        rho = np.zeros((s.count, *visible.shape))
        add_materials_normals(rho, get_family(name), W, NORMALS, c, s.parameters(), visible)
        _close(rho.reshape(-1, W.shape[0]), expected)
        fields = np.zeros_like(rho)
        add_materials_normals(fields, get_family(name), W, NORMALS, c, s.parameters(), cosine)
        _close(fields.reshape(-1, W.shape[0]), _reference_fields(s, NORMALS, c))

    def test_adds_to_what_out_holds(self) -> None:
        s = RandomSet("ggx", RANGES["ggx"], 5, seed=1)
        c = CAMERAS["zenith"]
        visible, _ = ray_scales(W, NORMALS, c)
        start = np.random.default_rng(0).uniform(0.0, 1.0, (5, *visible.shape))
        out = start.copy()
        add_materials_normals(out, get_family("ggx"), W, NORMALS, c, s.parameters(), visible)
        expected = start.reshape(-1, W.shape[0]) + _reference_rho(s, NORMALS, c)
        assert_allclose(out.reshape(-1, W.shape[0]), expected, rtol=RTOL)

    def test_refuses_an_out_it_cannot_write_through(self) -> None:
        lobe = get_family("ward").lobe
        assert lobe is not None
        out = np.zeros((2, 3, 4))[:, :, ::2]
        with pytest.raises(ValueError, match="C-contiguous"):
            lobe.add_rows(out, np.ones((3, 2)), (np.zeros((3, 2)), np.ones((3, 2))),
                          np.zeros(2), np.zeros(2), [np.zeros(2)])  # fmt: skip


class TestSetFields:
    @pytest.mark.parametrize(
        "spec",
        [
            {"prior": "common-materials-2"},
            {"prior": "matte"},
            {"lobes": [{"model": "oren_nayar", "ranges": RANGES["oren_nayar"]},
                       {"model": "ggx", "ranges": {"rho_s": [0.1, 1.0], "alpha": [0.01, 0.3],
                                                   "f0": 0.04}},
                       {"model": "ward", "ranges": {"rho_s": [0.0, 0.2], "alpha": 0.2}}],
             "count": 16, "seed": 3},
            {"model": "cook_torrance", "parameters": {"rho_d": [0.1, 0.5], "rho_s": [0.3],
                                                      "m": [0.02, 0.2], "f0": [0.05, 0.9]}},
        ],
        ids=["common-materials-2", "matte", "layered", "grid"],
    )  # fmt: skip
    def test_fields_and_luminance_factors_against_the_reference(self, spec: dict) -> None:
        s = sample_set(spec)
        normals = NORMALS[-4:] if isinstance(s, PriorSet) else NORMALS
        c = CAMERAS["oblique"]
        _close(s.fields(W, normals, c), _reference_fields(s, normals, c))
        _close(s.evaluate_directions(W, normals, c), _reference_rho(s, normals, c))

    def test_a_grid_set_of_one_material(self) -> None:
        s = GridSet("ward", {"rho_d": [0.2], "rho_s": [0.4], "alpha": [0.1]})
        expected = reflectance_field("ward", W, NORMALS, rho_d=0.2, rho_s=0.4, alpha=0.1)
        _close(s.fields(W, NORMALS), expected)

    def test_an_estimator_trained_on_the_fields_is_the_reference_one(self) -> None:
        s = sample_set({"prior": "metals", "normals": {"max_tilt_deg": 60.0, "count": 2}})
        fields = s.fields(W)
        reference = _reference_fields(s.base, s._normals, CAMERAS["zenith"])  # type: ignore[attr-defined]
        rng = np.random.default_rng(5)
        H = rng.uniform(0.0, 1.0, (12, W.shape[0]))
        for method in ("wiener", "wiener_affine"):
            got = train(method, H, fields, {"relative": 0.02})
            expected = train(method, H, reference, {"relative": 0.02})
            scale = float(np.abs(expected.W).max())
            assert_allclose(got.W, expected.W, rtol=1e-9, atol=1e-9 * scale)
            assert_allclose(got.b, expected.b, rtol=1e-9, atol=1e-9 * float(np.abs(fields).max()))
