"""Tests of the model fit's one stored form (models.model_fit.stored): both fit kinds
and model selection write the same layout, read it back, and refuse incomplete parts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from models.directions import hemisphere
from models.errors import InvalidInputError
from models.estimators import estimator_from_stored
from models.lights import DirectionalLight, SourceArray
from models.model_fit import train_model_fit

SHARED = {
    "kind", "method", "model", "sensitivity", "illumination_count", "bounds", "noise",
    "weighting", "residual_tolerance", "absolute_tolerance", "max_iterations",
    "predicted_rmse", "summary",
}  # fmt: skip
PLANE = [SourceArray(centre_deg=c, distance_cm=10.0) for c in range(15, 80, 10)]
DOME = [
    DirectionalLight((math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t)))
    for t in (0.3, 0.7, 1.1)
    for p in range(6)
]


@pytest.fixture(scope="module")
def fits() -> dict[str, object]:
    grid = {"start": 0, "stop": 89, "step": 1}
    return {
        "plane": train_model_fit("ward", PLANE, grid, 45.0, noise={"relative": 0.02},
                                 predict=False),
        "dome": train_model_fit("ward", DOME, hemisphere(20), predict=False),
    }  # fmt: skip


def test_one_layout_for_both_kinds(fits: dict[str, object]) -> None:
    plane_arrays, plane = fits["plane"].to_stored()  # type: ignore[attr-defined]
    dome_arrays, dome = fits["dome"].to_stored()  # type: ignore[attr-defined]
    assert set(plane) == SHARED | {"angles_deg", "view_deg"}
    assert set(dome) == SHARED | {"domain", "directions", "angles_deg", "max_tilt_deg"}
    assert set(plane_arrays) == {"ray_theta", "A", "table_alpha"}
    assert set(dome_arrays) == {"camera", "ray_w", "A", "table_alpha"}
    assert plane["noise"] == {"relative": 0.02} and dome["noise"] is None
    for fit in fits.values():
        again = estimator_from_stored(*fit.to_stored())  # type: ignore[attr-defined]
        assert again == fit and again is not fit


@pytest.mark.parametrize("kind", ["plane", "dome"])
@pytest.mark.parametrize("drop", ["sensitivity", "A", "table_alpha"])
def test_a_missing_part_is_refused(fits: dict[str, object], kind: str, drop: str) -> None:
    arrays, metadata = fits[kind].to_stored()  # type: ignore[attr-defined]
    arrays.pop(drop, None)
    metadata.pop(drop, None)
    with pytest.raises(InvalidInputError, match=drop):
        type(fits[kind]).from_stored(arrays, metadata)


def test_the_stored_arrays_are_copies(fits: dict[str, object]) -> None:
    fit = fits["dome"]
    arrays, _ = fit.to_stored()  # type: ignore[attr-defined]
    arrays["A"][0, 0] = -1.0
    assert np.all(fit.A >= 0.0)  # type: ignore[attr-defined]
