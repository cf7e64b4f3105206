"""Tests of models.sample_sets (random, layered, grid, explicit and prior sets) and
models.priors (the named priors)."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from models.errors import InvalidInputError, ParameterRangeError, ShapeError, UnknownNameError
from models.grid import AngleGrid
from models.priors import PRIORS, get_prior
from models.reflectance import sample_brdfs
from models.sample_sets import (
    BrdfSet,
    GridSet,
    LayeredSet,
    PriorSet,
    RandomSet,
    sample_set,
)

GRID = AngleGrid.from_range(0, 89, 1)
VIEW = 45.0
GGX_RANGES = {"rho_d": [0.0, 0.5], "rho_s": [0.1, 0.9], "alpha": [0.05, 0.5], "f0": 0.04}


class TestRandomSet:
    @pytest.mark.parametrize("sampler", ["sobol", "lhs"])
    def test_reproducible_by_seed_and_inside_the_ranges(self, sampler: str) -> None:
        spec = {"model": "ggx", "ranges": GGX_RANGES, "count": 500, "seed": 1, "sampler": sampler}
        first = sample_set(spec)
        assert isinstance(first, RandomSet) and first.count == 500
        params = first.parameters()
        assert_array_equal(params["alpha"], sample_set(spec).parameters()["alpha"])
        other = sample_set({**spec, "seed": 2}).parameters()
        assert not np.array_equal(params["alpha"], other["alpha"])
        for name, value in GGX_RANGES.items():
            low, high = (value, value) if np.isscalar(value) else value
            assert params[name].min() >= low and params[name].max() <= high
        assert np.all(params["f0"] == 0.04)
        # a quasi-random sequence fills the box: every tenth of each free range is hit
        for name in ("rho_d", "rho_s", "alpha"):
            low, high = GGX_RANGES[name]
            counts = np.histogram(params[name], bins=10, range=(low, high))[0]
            assert counts.min() >= 35, (name, counts)
        brdfs = first.brdfs(GRID, VIEW)
        assert brdfs.shape == (500, GRID.n) and np.all(np.isfinite(brdfs))
        expected = [
            sample_brdfs("ggx", GRID, VIEW, {k: [float(v[i])] for k, v in params.items()})[0]
            for i in range(3)
        ]
        assert_allclose(brdfs[:3], np.stack(expected), rtol=1e-12)

    def test_lhs_is_stratified(self) -> None:
        params = RandomSet("ward", {"rho_d": [0, 1], "rho_s": [0, 1], "alpha": [0.1, 0.2]}, 50,
                           seed=3, sampler="lhs").parameters()  # fmt: skip
        assert_array_equal(np.sort(np.floor(params["rho_d"] * 50)), np.arange(50))

    def test_spec_round_trips(self) -> None:
        spec = {"model": "ward", "ranges": {"rho_d": [0.1, 0.2], "rho_s": 0.5, "alpha": [0.1, 0.3]},
                "count": 8, "seed": 4, "sampler": "sobol"}  # fmt: skip
        assert sample_set(spec).to_spec() == spec
        assert sample_set(sample_set(spec).to_spec()).brdfs(GRID, VIEW).tolist() == (
            sample_set(spec).brdfs(GRID, VIEW).tolist()
        )

    def test_a_log_range_is_uniform_in_the_logarithm(self) -> None:
        spec = {"model": "ggx", "ranges": {"rho_d": 0.0, "rho_s": [0.2, 1.0],
                "alpha": {"log": [0.01, 1.0]}, "f0": 0.9}, "count": 1024, "seed": 7,
                "sampler": "sobol"}  # fmt: skip
        samples = sample_set(spec)
        alpha = samples.parameters()["alpha"]
        assert alpha.min() >= 0.01 and alpha.max() <= 1.0
        # every decade of [0.01, 1] holds half the draws, every tenth of log10 a tenth
        counts = np.histogram(np.log10(alpha), bins=10, range=(-2.0, 0.0))[0]
        assert counts.min() >= 95 and counts.max() <= 105, counts
        # rho_s stays uniform: its draws are not in the logarithm
        counts = np.histogram(samples.parameters()["rho_s"], bins=10, range=(0.2, 1.0))[0]
        assert counts.min() >= 95, counts
        assert samples.to_spec() == spec
        assert_array_equal(sample_set(samples.to_spec()).brdfs(GRID, VIEW),
                           samples.brdfs(GRID, VIEW))  # fmt: skip
        # a log range of one value is a fixed value
        fixed = sample_set({**spec, "ranges": {**spec["ranges"], "alpha": {"log": [0.1, 0.1]}}})
        assert fixed.to_spec()["ranges"]["alpha"] == 0.1
        assert np.all(fixed.parameters()["alpha"] == 0.1)

    def test_a_layered_lobe_takes_a_log_range(self) -> None:
        lobes = [{"model": "lambert", "ranges": {"rho_d": [0.0, 0.5]}},
                 {"model": "ggx", "ranges": {"rho_s": 0.5, "alpha": {"log": [0.01, 0.1]},
                                             "f0": 0.04}}]  # fmt: skip
        layered = sample_set({"lobes": lobes, "count": 512, "seed": 1})
        _, coat = layered.parameters()
        assert np.count_nonzero(coat["alpha"] < math.sqrt(0.01 * 0.1)) == 256
        assert layered.to_spec()["lobes"] == lobes

    @pytest.mark.parametrize(
        ("change", "error", "match"),
        [
            ({"ranges": {"rho_d": [0, 1], "rho_s": [0, 1]}}, UnknownNameError, "lack 'alpha'"),
            ({"ranges": {"rho_d": 0, "rho_s": 0, "alpha": {"log": [0, 0.1]}}}, InvalidInputError,
             "low > 0"),
            ({"ranges": {"rho_d": 0, "rho_s": 0, "alpha": {"log": 0.1}}}, InvalidInputError,
             "low <= high"),
            ({"ranges": {"rho_d": 0, "rho_s": 0, "alpha": {"exp": [0.1, 0.2]}}},
             InvalidInputError, "log"),
            ({"ranges": {"rho_d": 0, "rho_s": 0, "alpha": {"log": [1e-4, 0.1]}}},
             InvalidInputError, "valid range"),
            ({"ranges": {"rho_d": [0, 1], "rho_s": [0, 1], "alpha": [0, 2]}}, InvalidInputError,
             "valid range"),
            ({"ranges": {"rho_d": [1, 0], "rho_s": 0, "alpha": 0.1}}, InvalidInputError,
             "low <= high"),
            ({"ranges": {"rho_d": 0, "rho_s": 0, "alpha": 0.1, "beta": 1}}, UnknownNameError,
             "beta"),
            ({"count": 0}, InvalidInputError, "count"),
            ({"count": 2.5}, InvalidInputError, "count"),
            ({"seed": -1}, InvalidInputError, "seed"),
            ({"sampler": "halton"}, UnknownNameError, "sampler"),
            ({"model": "phong"}, UnknownNameError, "family"),
            ({"extra": 1}, InvalidInputError, "unknown"),
        ],
    )  # fmt: skip
    def test_refuses_bad_specs(self, change: dict, error: type, match: str) -> None:
        spec = {"model": "ward", "ranges": {"rho_d": [0, 1], "rho_s": [0, 1], "alpha": [0.1, 0.3]},
                "count": 10, "seed": 0} | change  # fmt: skip
        with pytest.raises(error, match=match):
            sample_set(spec)


LAYERED = {
    "lobes": [
        {"model": "lambert", "ranges": {"rho_d": [0.1, 0.5]}},
        {"model": "ward", "ranges": {"rho_s": [0.1, 0.4], "alpha": [0.2, 0.4]}},
        {"model": "ggx", "ranges": {"rho_s": [0.1, 0.4], "alpha": [0.05, 0.1], "f0": 0.04}},
    ],
    "count": 64,
    "seed": 5,
}


class TestLayeredSet:
    def test_is_the_sum_of_its_lobes(self) -> None:
        layered = sample_set(LAYERED)
        assert isinstance(layered, LayeredSet) and layered.count == 64
        diffuse, base, coat = layered.parameters()
        assert np.all(base["rho_d"] == 0.0) and np.all(coat["rho_d"] == 0.0)
        theta = np.radians(GRID.degrees)
        view = math.radians(VIEW)
        expected = np.empty((64, GRID.n))
        for i in range(64):
            expected[i] = (
                diffuse["rho_d"][i]
                + sample_brdfs("ward", GRID, VIEW, {k: [v[i]] for k, v in base.items()})[0]
                + sample_brdfs("ggx", GRID, VIEW, {k: [v[i]] for k, v in coat.items()})[0]
            )
        assert_allclose(layered.evaluate(theta, view), expected, rtol=1e-12)
        # one joint draw: the lobes' parameters are not copies of one another
        assert not np.allclose(base["rho_s"], coat["rho_s"])

    def test_spec_round_trips(self) -> None:
        spec = sample_set(LAYERED).to_spec()
        assert spec["lobes"][1] == LAYERED["lobes"][1]
        assert_array_equal(
            sample_set(spec).brdfs(GRID, VIEW), sample_set(LAYERED).brdfs(GRID, VIEW)
        )

    @pytest.mark.parametrize(
        ("lobes", "match"),
        [
            ([{"model": "lambert", "ranges": {"rho_d": 0.5}}], "one or two specular"),
            ([{"model": "lambert", "ranges": {"rho_d": 0.5}},
              {"model": "oren_nayar", "ranges": {"rho_d": 0.5, "sigma": 0.2}},
              {"model": "ward", "ranges": {"rho_s": 0.5, "alpha": 0.2}}], "at most one diffuse"),
            ([{"model": "ward", "ranges": {"rho_s": 0.5, "alpha": 0.2}}] * 3, "one or two"),
            ([{"model": "ward", "ranges": {"rho_s": 0.5}}], "lack 'alpha'"),
            ([{"model": "ward"}], "lobe 0 must be"),
            ("ward", "list"),
        ],
    )  # fmt: skip
    def test_refuses_bad_lobes(self, lobes: object, match: str) -> None:
        with pytest.raises(InvalidInputError, match=match):
            sample_set({"lobes": lobes, "count": 4})


class TestOtherSets:
    def test_grid_and_brdfs(self) -> None:
        values = {"rho_d": [0.1, 0.5], "rho_s": [0.2], "alpha": [0.1, 0.2, 0.3]}
        grid_set = sample_set({"model": "ward", "parameters": values})
        assert isinstance(grid_set, GridSet) and grid_set.count == 6
        assert_array_equal(grid_set.brdfs(GRID, VIEW), sample_brdfs("ward", GRID, VIEW, values))
        explicit = sample_set({"brdfs": np.ones((3, GRID.n))})
        assert isinstance(explicit, BrdfSet) and explicit.count == 3
        with pytest.raises(ShapeError, match="n = 90"):
            sample_set({"brdfs": np.ones((3, 5))}).brdfs(GRID, VIEW)
        with pytest.raises(InvalidInputError, match="cannot be evaluated"):
            explicit.evaluate(np.zeros(3), 0.5)
        with pytest.raises(ParameterRangeError):
            sample_set({"model": "ward", "parameters": {**values, "rho_d": [2.0]}})

    def test_prior_set_pools_its_components(self) -> None:
        pooled = sample_set({"prior": "matte"})
        assert isinstance(pooled, PriorSet)
        parts = [s.brdfs(GRID, VIEW) for _, s in get_prior("matte").components]
        assert_array_equal(pooled.brdfs(GRID, VIEW), np.concatenate(parts))
        assert pooled.count == sum(len(p) for p in parts)
        with pytest.raises(UnknownNameError, match="unknown prior 'shiny'"):
            sample_set({"prior": "shiny"})

    def test_unknown_form(self) -> None:
        with pytest.raises(InvalidInputError, match="must be"):
            sample_set({"values": [1]})


class TestPriors:
    def test_the_named_priors(self) -> None:
        assert set(PRIORS) >= {
            "ward-patent", "dielectrics", "metals", "matte", "layered", "common-materials",
        }  # fmt: skip
        for name, prior in PRIORS.items():
            assert prior.name == name
            assert prior.description and "\n" not in prior.description
            for _, samples in prior.components:
                brdfs = samples.brdfs(GRID, VIEW)
                assert np.all(np.isfinite(brdfs)) and np.all(brdfs >= 0.0)
            spec = prior.to_spec()
            assert spec["sample_count"] == prior.count
        first = ("ward-patent", "dielectrics", "metals", "matte", "layered")
        labels = {name: [label for label, _ in p.components] for name, p in PRIORS.items()}
        assert labels["common-materials"] == [x for name in first for x in labels[name]]
        assert labels["common-materials-2"] == labels["common-materials"] + labels["polished"]

    def test_ward_patent_is_the_simulation_grid(self) -> None:
        from models.simulation import SimulationConfig

        ((_, ward),) = get_prior("ward-patent").components
        expected = sample_brdfs("ward", GRID, VIEW, SimulationConfig().training_parameters)
        assert_array_equal(ward.brdfs(GRID, VIEW), expected)
        assert ward.count == 1900

    def test_unknown(self) -> None:
        with pytest.raises(UnknownNameError, match="expected one of ward-patent"):
            get_prior("velvet")


def _lobes(samples: object) -> list[tuple[str, dict, dict]]:
    """(family, ranges, drawn parameters) of each lobe of a random or layered set."""
    if isinstance(samples, RandomSet):
        return [(samples.family.name, dict(samples.ranges), samples.parameters())]
    assert isinstance(samples, LayeredSet)
    drawn = samples.parameters()
    return [
        (lobe.family.name, dict(lobe.ranges), d)
        for lobe, d in zip(samples.lobes, drawn, strict=True)
    ]


#: What each named prior's description promises, component by component: each lobe's
#: family and the ranges the description names (a number means a parameter held there).
PROMISED = {
    "dielectrics": {  # "diffuse plus a Fresnel-weak microfacet lobe (GGX or Cook-Torrance)"
        "dielectric-ggx": [("ggx", {"f0": (0.02, 0.1)})],
        "dielectric-cook-torrance": [("cook_torrance", {"f0": (0.02, 0.1)})],
    },
    "metals": {"metal": [("ggx", {"rho_d": 0.0, "f0": (0.5, 1.0)})]},  # "no diffuse term"
    "matte": {
        "lambert": [("lambert", {})],
        "rough-diffuse": [("oren_nayar", {}), ("ward", {})],  # "with a weak sheen"
    },
    "layered": {"two-lobe": [("lambert", {}), ("ward", {}), ("ward", {})]},
}
#: A draw's distance from a range's end, relative to its width: 1024 scrambled Sobol
#: points (256 for Lambert) leave gaps of about 1/count at the ends.
REACH = 0.01


class TestPriorsKeepTheirDescriptions:
    """Each named prior's ranges are the ones its description promises, and its draws
    fill them (a range shrunk, or draws scaled short of it, fails here)."""

    def test_numbers_in_the_descriptions_are_the_promised_ranges(self) -> None:
        for name, components in PROMISED.items():
            for match in re.finditer(r"\b(f0) ([\d.]+)-([\d.]+)", get_prior(name).description):
                promised = (float(match[2]), float(match[3]))
                for lobes in components.values():
                    assert any(ranges.get(match[1]) == promised for _, ranges in lobes), name

    @pytest.mark.parametrize("name", sorted(PROMISED))
    def test_ranges_and_draws_are_the_promised_ones(self, name: str) -> None:
        prior = get_prior(name)
        assert [label for label, _ in prior.components] == list(PROMISED[name])
        for label, samples in prior.components:
            lobes = _lobes(samples)
            assert [family for family, _, _ in lobes] == [f for f, _ in PROMISED[name][label]]
            for (_, ranges, drawn), (_, promised) in zip(lobes, PROMISED[name][label], strict=True):
                for parameter, expected in promised.items():
                    low, high = (expected, expected) if isinstance(expected, float) else expected
                    assert ranges[parameter] == (low, high), (label, parameter)
                for parameter, (low, high) in ranges.items():
                    values = drawn[parameter]
                    assert values.shape == (samples.count,)
                    assert values.min() >= low and values.max() <= high, (label, parameter)
                    gap = REACH * (high - low)
                    assert values.min() - low <= gap and high - values.max() <= gap, (
                        f"{label}'s {parameter} draws span [{values.min():.4g}, "
                        f"{values.max():.4g}], short of its range [{low}, {high}]"
                    )

    def test_sheen_is_weak_and_layers_broad_and_sharp(self) -> None:
        _, sheen = dict(get_prior("matte").components)["rough-diffuse"].lobes
        assert sheen.ranges["rho_s"][1] <= 0.1  # "a weak sheen"
        ((_, layered),) = get_prior("layered").components
        _, broad, sharp = layered.lobes
        assert broad.ranges["alpha"][0] > sharp.ranges["alpha"][1]  # "a broad and a sharp"
        assert layered.lobes[0].ranges["rho_d"][1] > 0  # "diffuse base"
        for label, samples in get_prior("dielectrics").components:
            assert _lobes(samples)[0][1]["rho_d"][1] > 0, label  # "diffuse plus ..."
