"""The sample sets' fields made in one array (models.reflectance.hemisphere's
add_materials_normals, the lobes' compiled loops Lobe.add_rows) against the reference
evaluation: ReflectanceFamily.evaluate_directions in NumPy (the materials one batch),
one component and one lobe at a time, times the cosine; the same rows made block by block
(models.sample_rows.SampleRows), and the Wiener training summed over those blocks
(models.estimators.moments) against the closed form on the whole array."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from models import sample_rows
from models.directions import hemisphere
from models.errors import InvalidInputError
from models.estimators import train
from models.estimators.moments import sample_moments
from models.noise import noise_from_spec
from models.normals import cap_normals
from models.reflectance import FAMILIES, get_family, reflectance_field
from models.reflectance.hemisphere import add_materials_normals, ray_scales
from models.sample_rows import SampleRows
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


# --- rows made block by block (models.sample_rows) and training summed over them ------

LARGE = hemisphere(4.5)
"""n = 1061 > FULL_COVARIANCE_MAX_N: the Wiener methods sum the rows (moments), the
coarsest domain that takes that path."""


def _prior_rows(domain, count: int = 3, **options):  # type: ignore[no-untyped-def]
    normals = {"max_tilt_deg": 60.0, "count": count, "seed": 2}
    specs = [{**s.to_spec(), "normals": normals} for _, s in PriorSet("dielectrics").components]
    return SampleRows(specs, domain, **options), specs


def _reference_wiener(method: str, H: np.ndarray, F: np.ndarray, noise) -> tuple:  # type: ignore[no-untyped-def,type-arg]
    """The large-domain MMSE estimator in closed form on the whole (N, n) array, as the
    tree before the streamed sums computed it (models.estimators.methods at f777dbb)."""
    N = F.shape[0]
    mu = F.mean(axis=0)
    G = F @ H.T
    R_v = G.T @ G / N
    R_nn = noise.covariance(np.eye(H.shape[0]), R_v)
    if method == "wiener_affine":
        G = G - G.mean(axis=0)
        S, HS = G.T @ G / N, G.T @ F / N
        variance = ((F - mu) ** 2).sum(axis=0) / N
        b = None
    else:
        S, HS = R_v, G.T @ F / N
        variance = (F * F).sum(axis=0) / N
    W = np.linalg.solve(S + R_nn, HS).T
    b = mu - W @ (H @ mu) if method == "wiener_affine" else np.zeros(H.shape[1])
    return W, b, variance - np.einsum("ij,ji->i", W, HS)


class TestSampleRows:
    def test_blocks_are_the_rows_of_the_sets_fields(self) -> None:
        rows, specs = _prior_rows(DOMAIN)
        expected = np.concatenate([sample_set(s).fields(W) for s in specs])
        blocks = rows.blocks(10)  # 3 normals a material: 9 rows; a set's 1024 = 3 * 341 + 1
        assert blocks[0] == (0, 9) and (3069, 3072) in blocks and (3072, 3081) in blocks
        assert [hi - lo for lo, hi in blocks].count(3) == 2  # each set's last, short block
        for lo, hi in blocks[::97] + blocks[-3:]:
            out = np.full((hi - lo, rows.n), np.nan)
            rows.fill(out, lo, hi)
            assert_allclose(out, expected[lo:hi], rtol=RTOL, atol=0.0)
        assert_allclose(rows.array(), expected, rtol=RTOL, atol=0.0)

    def test_in_plane_rows_are_the_sets_brdfs_unchanged(self) -> None:
        from models.grid import AngleGrid

        grid = AngleGrid.from_range(-80, 80, 5)
        rows = SampleRows([s for _, s in PriorSet("common-materials-2").components], grid,
                          view_deg=30.0)  # fmt: skip
        expected = np.concatenate([s.brdfs(grid, 30.0) for s in rows.sets])
        assert_array_equal(rows.array(), expected)  # the same evaluation, in its place

    def test_a_block_beyond_the_limit_or_splitting_a_material_is_refused(self) -> None:
        rows, _ = _prior_rows(DOMAIN, limit=2.0)  # the sharp lobes peak far above 2
        with pytest.raises(InvalidInputError, match=r"beyond \+-2 on this rig's domain"):
            rows.array()
        with pytest.raises(ValueError, match="split a material of 3 rows"):
            rows.fill(np.empty((4, rows.n)), 0, 4)

    @pytest.mark.parametrize("method", ["wiener", "wiener_affine"])
    def test_training_summed_over_blocks_is_the_closed_form_on_the_array(
        self, method: str, monkeypatch: pytest.MonkeyPatch
    ) -> None:
        rows, _ = _prior_rows(LARGE)
        F = rows.array()
        rng = np.random.default_rng(5)
        H = np.zeros((12, LARGE.n))
        for i in range(12):  # a few directions each, as a rig's lights are split
            H[i, rng.choice(LARGE.n, 3, replace=False)] = rng.uniform(0.2, 1.0, 3)
        noise = noise_from_spec({"relative": 0.02})
        W_ref, b_ref, E_ref = _reference_wiener(method, H, F, noise)
        monkeypatch.setattr(sample_rows, "_BLOCK_ROWS", 1000)  # 333 materials: splits both sets
        assert rows.blocks()[3] == (2997, 3072) and len(rows.blocks()) == 8  # 4 a set
        for samples in (rows, F):
            got = train(method, H, samples, noise)
            assert_allclose(got.W, W_ref, rtol=1e-9, atol=1e-9 * float(np.abs(W_ref).max()))
            assert_allclose(got.b, b_ref, rtol=1e-9, atol=1e-9 * float(np.abs(F).max()))
            assert_allclose(got.error_covariance, E_ref, rtol=1e-7, atol=1e-9 * float(E_ref.max()))
        assert train("pseudo_inverse", H, rows).summary["sample_count"] == rows.count

    def test_column_moments_do_not_cancel(self) -> None:
        # values of 1e6 +- 1: sums of squares would lose the variance to rounding
        F = 1e6 + np.random.default_rng(1).standard_normal((3000, 40))
        moments = sample_moments(F, np.eye(2, 40))
        assert_allclose(moments.mean, F.mean(axis=0), rtol=1e-13)
        assert_allclose(moments.squares, ((F - F.mean(axis=0)) ** 2).sum(axis=0), rtol=1e-9)
        G = (F - F.mean(axis=0))[:, :2]
        assert_allclose(moments.seen_squares, G.T @ G, rtol=1e-9)
