"""Tests of the one estimator interface (models.estimators.kinds): every kind answers the
same calls, and rebuilds from its stored form through the registry."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from models.errors import InvalidInputError
from models.estimators import KINDS, BrdfEstimator, Estimation, estimator_from_stored, train
from models.grid import AngleGrid
from models.lights import SourceArray
from models.model_fit import train_model_fit
from models.reflectance import sample_brdfs
from models.system import system_matrix

ROUNDING = 1e-12  # float64 round-off of one product on values of order 1
GRID = AngleGrid.from_range(0, 88, 4)
RIG = [SourceArray(centre_deg=c, distance_cm=10.0) for c in range(15, 80, 10)]
H = system_matrix(RIG, GRID)
VALUES = {"rho_d": [0.1, 0.5, 0.9], "rho_s": [0.1, 0.5], "alpha": [0.1, 0.3]}
SAMPLES = sample_brdfs("ward", GRID, 45.0, VALUES)
V = SAMPLES[:5] @ H.T


def _kinds() -> dict[str, BrdfEstimator]:
    noise = {"relative": 0.02}
    return {
        "wiener": train("wiener", H, SAMPLES, noise, angles_deg=GRID),
        "wiener_mixture": train(
            "wiener_mixture", H, [SAMPLES[:6], SAMPLES[6:]], noise, angles_deg=GRID
        ),
        "model_fit": train_model_fit("ward", RIG, GRID, 45.0, predict=False),
        "auto": train_model_fit("auto", RIG, GRID, 45.0, families=["ward"], predict=False),
    }


ESTIMATORS = _kinds()


def test_the_registry_holds_every_shipped_kind() -> None:
    assert set(KINDS) >= {"linear", "mixture", "model_fit"}


@pytest.mark.parametrize("name", list(ESTIMATORS))
def test_every_kind_implements_the_interface(name: str) -> None:
    estimator = ESTIMATORS[name]
    assert isinstance(estimator, BrdfEstimator)
    assert KINDS[estimator.kind] is not None
    result = estimator.estimation(V)
    assert isinstance(result, Estimation)
    assert result.brdf.shape == (5, GRID.n)
    assert set(result.extras) <= set(estimator.outputs) | {"components"}


@pytest.mark.parametrize("name", list(ESTIMATORS))
def test_the_stored_form_round_trips_through_the_registry(name: str) -> None:
    estimator = ESTIMATORS[name]
    rebuilt = estimator_from_stored(*estimator.to_stored())
    assert type(rebuilt) is type(estimator)
    assert rebuilt == estimator
    assert_allclose(rebuilt.estimation(V).brdf, estimator.estimation(V).brdf, atol=ROUNDING)


def test_a_linear_estimation_is_its_operator_applied() -> None:
    wiener = ESTIMATORS["wiener"]
    expected = V @ wiener.W.T + wiener.b
    assert_allclose(wiener.estimation(V).brdf, expected, atol=ROUNDING)
    rows = np.array([0, 3, 7])
    operator = wiener.linear_operator(np.float64, rows)
    out = operator.apply(V, np.empty((5, rows.size)))
    assert_allclose(out, expected[:, rows], atol=ROUNDING)


def test_only_linear_kinds_have_an_operator() -> None:
    assert ESTIMATORS["wiener"].linear_operator() is not None
    for name in ("wiener_mixture", "model_fit", "auto"):
        assert ESTIMATORS[name].linear_operator() is None


def test_the_mixture_gives_its_posterior_extras_when_asked() -> None:
    mixture = ESTIMATORS["wiener_mixture"]
    result = mixture.estimation(V, include=frozenset({"weights", "error_std"}))
    posterior = mixture.posterior(V)
    assert_allclose(result.brdf, posterior.brdf, atol=ROUNDING)
    assert_allclose(result["weights"], posterior.weights, atol=ROUNDING)
    assert_allclose(result["error_std"], posterior.error_std, atol=ROUNDING)
    assert result["components"] == list(mixture.labels)
    assert "weights" not in mixture.estimation(V)


def test_a_model_fit_always_gives_its_fit() -> None:
    fit = ESTIMATORS["model_fit"]
    result = fit.estimation(V)
    direct = fit.estimate(V)
    assert_allclose(result.brdf, direct.brdf, atol=ROUNDING)
    assert set(result["parameters"]) == {"rho_d", "rho_s", "alpha"}
    assert result["converged"].shape == (5,)
    assert "family" in ESTIMATORS["auto"].estimation(V)


@pytest.mark.parametrize(
    ("name", "options", "fragment"),
    [
        ("wiener", {"saturation": 1.0}, "saturation applies to model_fit"),
        ("wiener_mixture", {"saturation": 1.0}, "saturation applies to model_fit"),
        ("wiener", {"include": frozenset({"weights"})}, "applies to wiener_mixture"),
    ],
)
def test_options_a_kind_does_not_take_are_refused(name: str, options: dict, fragment: str) -> None:
    with pytest.raises(InvalidInputError, match=fragment):
        ESTIMATORS[name].estimation(V, **options)


def test_an_unknown_kind_is_read_as_linear_and_refused() -> None:
    arrays, metadata = ESTIMATORS["wiener"].to_stored()
    with pytest.raises(InvalidInputError, match="kind 'hemisphere'"):
        estimator_from_stored(arrays, {**metadata, "kind": "hemisphere"})
