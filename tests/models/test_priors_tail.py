"""The default prior on the shiny tail (issue 18, item 5): held-out reference materials
from chalk to mirror (`benchmarks.materials`), the energy of mirror-like estimates, and
named priors with normals on hemisphere directions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from benchmarks.bench_accuracy import (
    NOISE,
    energy_ratio,
    instance_rmse,
    reference_renders,
)
from benchmarks.materials import REFERENCE_MATERIALS, SHINY
from models.estimators import MixtureEstimator, train
from models.priors import DEFAULT_PRIOR, get_prior
from models.sample_sets import NormalsSet, sample_set
from models.simulation import SimulationConfig
from models.system import system_matrix

CONFIG = SimulationConfig()
GRID = CONFIG.grid()
H = system_matrix(CONFIG.illuminations(), GRID, CONFIG.sensitivity)
Renders = dict[str, tuple[np.ndarray, np.ndarray]]

P90_BOUND = 10.0
"""The 90th percentile of the default's instance RMSEs on the reference materials, at most
(measured 7.1; common-materials gives 37, the Ward prior 37, a Wiener trained on the other
reference materials 29: `python -m benchmarks.bench_accuracy --tail-only`)."""

ENERGY_FACTOR = 1.25
"""A mirror-like estimate's energy within this factor of the truth's (measured 0.95-1.02
on chrome and polished silver; common-materials gives 1.77-1.91, the wrong scale)."""


@pytest.fixture(scope="module")
def renders() -> Renders:
    return reference_renders(CONFIG, np.random.default_rng(7))


def _mixture(name: str) -> MixtureEstimator:
    prior = get_prior(name)
    sets = [s.brdfs(GRID, CONFIG.view_deg) for _, s in prior.components]
    labels = [label for label, _ in prior.components]
    return train("wiener_mixture", H, sets, {"relative": NOISE}, GRID, labels=labels)


@pytest.fixture(scope="module")
def default_mixture() -> MixtureEstimator:
    return _mixture(DEFAULT_PRIOR)


@pytest.fixture(scope="module")
def old_mixture() -> MixtureEstimator:
    return _mixture("common-materials")


def _p90(estimator: MixtureEstimator, renders: Renders) -> float:
    rmse = np.concatenate([instance_rmse(estimator.estimate(v), t) for v, t in renders.values()])
    return float(np.percentile(rmse, 90))


class TestTheTail:
    def test_the_reference_materials_reach_the_mirror(self, renders: Renders) -> None:
        peaks = {name: float(truth.max()) for name, (_, truth) in renders.items()}
        assert len(peaks) == len(REFERENCE_MATERIALS) == 24
        assert 1000.0 <= peaks["chrome"] <= 2500.0 and peaks["polished silver"] >= 1000.0
        assert peaks["chalk"] <= 1.0
        assert all(peaks[name] > 50.0 for name in SHINY)

    def test_p90_of_the_default_on_held_out_materials(
        self,
        renders: Renders,
        default_mixture: MixtureEstimator,
        old_mixture: MixtureEstimator,
    ) -> None:
        assert DEFAULT_PRIOR == "common-materials-2"
        assert _p90(default_mixture, renders) <= P90_BOUND
        # the bound is one the prior before issue 18's item 5 misses by far
        assert _p90(old_mixture, renders) > 3 * P90_BOUND

    @pytest.mark.parametrize("material", ["chrome", "polished silver", "lacquer"])
    def test_mirror_like_estimates_keep_their_energy(
        self,
        renders: Renders,
        default_mixture: MixtureEstimator,
        old_mixture: MixtureEstimator,
        material: str,
    ) -> None:
        v, truth = renders[material]
        ratio = energy_ratio(default_mixture.estimate(v), truth)
        worst = {"chrome": ENERGY_FACTOR, "polished silver": ENERGY_FACTOR, "lacquer": 2.0}
        assert np.all(ratio <= worst[material]) and np.all(ratio >= 1.0 / worst[material]), ratio
        assert 1 / 1.1 <= np.median(ratio) <= 1.1
        # ... where the prior of resolvable lobes explains them with too much energy
        old = energy_ratio(old_mixture.estimate(v), truth)
        assert np.median(old) > 1.5

    def test_mirror_estimates_are_a_broadened_lobe(
        self,
        renders: Renders,
        default_mixture: MixtureEstimator,
    ) -> None:
        # the rig cannot resolve a lobe of roughness 0.01: the estimate is wider and lower
        # than the truth but peaks at the mirror angle, and is near zero far from it
        v, truth = renders["chrome"]
        estimate = np.asarray(default_mixture.estimate(v))
        mirror = int(np.argmin(np.abs(GRID.degrees - CONFIG.view_deg)))
        assert np.all(np.argmax(estimate, axis=1) == mirror)
        assert np.all(estimate.max(axis=1) <= 1.2 * truth.max(axis=1))

        def width(rho: np.ndarray) -> np.ndarray:
            return np.count_nonzero(rho > 0.5 * rho.max(axis=1, keepdims=True), axis=1)

        assert np.all(width(estimate) >= width(truth))
        far = np.abs(GRID.degrees - CONFIG.view_deg) > 20
        assert np.all(np.abs(estimate[:, far]) <= 0.02 * truth.max(axis=1, keepdims=True))


class TestShinyPriors:
    def test_roughness_is_log_uniform_down_to_the_mirror(self) -> None:
        components = dict(get_prior("polished").components)
        mirror, coat = components["mirror-metal"], components["glossy-coat"]
        assert mirror.log == {"alpha"} and mirror.ranges["alpha"] == (0.008, 0.035)
        assert coat.lobes[1].log == {"alpha"} and coat.lobes[1].ranges["alpha"][0] == 0.008
        # log-uniform: as many draws below the geometric middle of the range as above it
        for alpha, (low, high) in (
            (mirror.parameters()["alpha"], mirror.ranges["alpha"]),
            (coat.parameters()[1]["alpha"], coat.lobes[1].ranges["alpha"]),
        ):
            assert alpha.min() < 0.01 and alpha.max() <= high
            assert np.count_nonzero(alpha < math.sqrt(low * high)) == alpha.size // 2

    def test_the_old_priors_keep_their_samples(self) -> None:
        # stored estimators name them: common-materials is what it was, component by
        # component (its labels, its metal's spec and its size)
        old = get_prior("common-materials")
        assert [label for label, _ in old.components] == [
            "ward-patent", "dielectric-ggx", "dielectric-cook-torrance", "metal", "lambert",
            "rough-diffuse", "two-lobe",
        ]  # fmt: skip
        metal = dict(old.components)["metal"]
        assert metal.to_spec() == {
            "model": "ggx", "ranges": {"rho_d": 0.0, "rho_s": [0.2, 1.0], "alpha": [0.08, 0.5],
            "f0": [0.5, 1.0]}, "count": 1024, "seed": 12, "sampler": "sobol",
        }  # fmt: skip
        assert old.count == 1900 + 5 * 1024 + 256

    @pytest.mark.parametrize("name", ["polished", DEFAULT_PRIOR])
    def test_a_named_prior_takes_normals_on_the_hemisphere(self, name: str) -> None:
        spec = {"prior": name, "normals": {"max_tilt_deg": 30.0, "count": 4, "seed": 1}}
        samples = sample_set(spec)
        assert isinstance(samples, NormalsSet) and samples.count == 4 * get_prior(name).count
        assert samples.to_spec() == spec
        # in-plane directions, normal +z, camera at -45 degrees: the fields are the
        # in-plane BRDFs times cos theta (one code path for both kinds of rig)
        theta = np.radians(np.arange(0.0, 89.0, 4.0))
        w = np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], axis=1)
        view = math.radians(CONFIG.view_deg)
        camera = (-math.sin(view), 0.0, math.cos(view))
        plain = sample_set({"prior": name})
        fields = plain.fields(w, [[0.0, 0.0, 1.0]], camera)
        expected = plain.evaluate(theta, view) * np.cos(theta)
        scale = np.max(np.abs(expected), axis=1, keepdims=True)
        assert_allclose(fields / scale, expected / scale, rtol=0, atol=1e-9)
        tilted = samples.fields(w, camera=camera)
        assert tilted.shape == (samples.count, w.shape[0])
        assert np.all(np.isfinite(tilted)) and np.all(tilted >= 0.0)
