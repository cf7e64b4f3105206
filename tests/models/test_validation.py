"""models._validation.finite_array on large arrays (summed before their elements are
tested, `_SUM_FIRST`): every NaN and inf is still refused with its index, and finite
values whose sum overflows are still accepted."""

from __future__ import annotations

import numpy as np
import pytest

from models._validation import _SUM_FIRST, finite_array
from models.errors import NonFiniteError

SIZE = 4 * _SUM_FIRST


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("index", [0, SIZE - 1])
def test_a_large_array_with_one_bad_value_is_refused_with_its_index(bad: float, index: int) -> None:
    values = np.ones((4, SIZE // 4))
    values.flat[index] = bad
    where = np.unravel_index(index, values.shape)
    with pytest.raises(NonFiniteError, match=rf"first at index \({where[0]}, {where[1]}\)"):
        finite_array(values, "samples")


def test_opposite_infinities_are_refused() -> None:
    values = np.zeros(SIZE)
    values[[3, 7]] = [np.inf, -np.inf]
    with pytest.raises(NonFiniteError, match=r"first at index \(3,\)"):
        finite_array(values, "samples")


def test_finite_values_whose_sum_overflows_are_accepted() -> None:
    values = np.full(SIZE, 1e308)
    with np.errstate(all="raise"):
        checked = finite_array(values, "samples")
    assert checked is values


def test_small_and_integer_arrays_as_before() -> None:
    assert finite_array(np.arange(SIZE), "counts").dtype == np.float64
    with pytest.raises(NonFiniteError):
        finite_array([1.0, np.nan], "pair")
