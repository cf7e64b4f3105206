"""Tests of models.grid: construction, validation, immutability and equality."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose, assert_array_equal

from models.errors import GridError, InvalidInputError
from models.grid import MAX_GRID_SIZE, AngleGrid, grid_size

EXACT = 0.0
ROUNDING = 1e-12


class TestFromRange:
    def test_stop_inclusive(self) -> None:
        grid = AngleGrid.from_range(0, 89, 1)
        assert grid.n == 90
        assert len(grid) == 90
        assert_array_equal(grid.degrees, np.arange(90.0))
        assert_allclose(grid.radians, np.deg2rad(np.arange(90.0)), rtol=ROUNDING)

    def test_stop_off_grid_is_excluded(self) -> None:
        grid = AngleGrid.from_range(-10, 10.5, 2)
        assert_array_equal(grid.degrees, np.arange(-10.0, 11.0, 2.0))

    def test_stop_within_tolerance_is_snapped(self) -> None:
        grid = AngleGrid.from_range(0.0, 0.3 - 1e-12, 0.1)
        assert grid.n == 4
        assert grid.degrees[-1] == 0.3 - 1e-12

    def test_no_accumulated_rounding(self) -> None:
        grid = AngleGrid.from_range(-80, 80, 0.1)
        assert grid.n == 1601
        assert_allclose(grid.degrees, -80 + 0.1 * np.arange(1601), rtol=EXACT, atol=ROUNDING)

    def test_single_angle(self) -> None:
        assert AngleGrid.from_range(5, 5, 1).to_spec() == [5.0]

    @pytest.mark.parametrize(
        ("start", "stop", "step", "match"),
        [
            (0, 10, 0, "step must be > 0"),
            (0, 10, -1, "step must be > 0"),
            (10, 0, 1, "must not be below start"),
            (0, 90, 1, "outside the open interval"),
            (-90, 0, 1, "outside the open interval"),
            (0, float("nan"), 1, "finite"),
            (0, 10, float("inf"), "finite"),
            ("0", 10, 1, "must be a number"),
            (-89, 89, 1e-4, "at most"),
        ],
    )
    def test_invalid(self, start: object, stop: object, step: object, match: str) -> None:
        with pytest.raises(GridError, match=match):
            AngleGrid.from_range(start, stop, step)  # type: ignore[arg-type]


class TestFromList:
    def test_values_kept(self) -> None:
        grid = AngleGrid.from_list([-30, 0, 12.5, 45])
        assert_array_equal(grid.degrees, [-30.0, 0.0, 12.5, 45.0])
        assert grid.degrees.dtype == np.float64

    @pytest.mark.parametrize(
        ("values", "match"),
        [
            ([], "at least one"),
            ([0, 0], "strictly increasing"),
            ([0, 2, 1], "strictly increasing"),
            ([0, float("nan")], "not finite"),
            ([0, 90], "outside"),
            ([[0, 1]], "one-dimensional"),
            (["a"], "list of numbers"),
            (np.zeros(MAX_GRID_SIZE + 1), "at most"),
        ],
    )
    def test_invalid(self, values: object, match: str) -> None:
        with pytest.raises(GridError, match=match):
            AngleGrid.from_list(values)  # type: ignore[arg-type]

    def test_grid_error_is_invalid_input(self) -> None:
        with pytest.raises(InvalidInputError):
            AngleGrid.from_list([1, 0])


class TestFromSpec:
    def test_mapping(self) -> None:
        assert AngleGrid.from_spec({"start": 0, "stop": 89, "step": 1}) == AngleGrid.from_range(
            0, 89, 1
        )

    def test_sequence(self) -> None:
        assert AngleGrid.from_spec([1, 2, 3]).to_spec() == [1.0, 2.0, 3.0]

    def test_grid_passes_through(self) -> None:
        grid = AngleGrid.from_list([1.0])
        assert AngleGrid.from_spec(grid) is grid

    @pytest.mark.parametrize(
        ("spec", "match"),
        [
            ({"start": 0, "stop": 1}, "missing \\['step'\\]"),
            ({"start": 0, "stop": 1, "step": 1, "unit": "deg"}, "unexpected \\['unit'\\]"),
            ("0:89:1", "string"),
        ],
    )
    def test_invalid(self, spec: object, match: str) -> None:
        with pytest.raises(GridError, match=match):
            AngleGrid.from_spec(spec)  # type: ignore[arg-type]

    @settings(max_examples=30, deadline=None)
    @given(
        st.lists(
            st.floats(min_value=-89.9, max_value=89.9, allow_nan=False),
            min_size=1,
            max_size=20,
            unique=True,
        )
    )
    def test_spec_round_trip(self, values: list[float]) -> None:
        grid = AngleGrid.from_list(sorted(values))
        assert AngleGrid.from_spec(grid.to_spec()) == grid


class TestValue:
    def test_read_only_arrays(self) -> None:
        grid = AngleGrid.from_range(0, 10, 1)
        with pytest.raises(ValueError, match="read-only"):
            grid.degrees[0] = 3.0
        with pytest.raises(ValueError, match="read-only"):
            grid.radians[0] = 3.0

    def test_immutable(self) -> None:
        grid = AngleGrid.from_range(0, 10, 1)
        with pytest.raises(AttributeError):
            grid._degrees = np.zeros(3)  # type: ignore[misc]

    def test_input_array_is_copied(self) -> None:
        source = np.array([0.0, 1.0])
        grid = AngleGrid.from_list(source)
        source[0] = -5.0
        assert grid.degrees[0] == 0.0

    def test_equality_and_hash(self) -> None:
        a = AngleGrid.from_range(0, 2, 1)
        b = AngleGrid.from_list([0.0, 1.0, 2.0])
        c = AngleGrid.from_list([0.0, 1.0, 2.5])
        assert a == b
        assert hash(a) == hash(b)
        assert a != c
        assert a != [0.0, 1.0, 2.0]
        assert "n=3" in repr(a)
        assert a.range_deg == (0.0, 2.0)


def test_pickle_and_deepcopy() -> None:
    import copy
    import pickle

    grid = AngleGrid.from_range(-30, 30, 0.5)
    assert pickle.loads(pickle.dumps(grid)) == grid
    assert copy.deepcopy(grid) == grid


class TestGridSize:
    """One count of a range grid, for the limit checks and for building it."""

    @settings(max_examples=200, deadline=None)
    @given(
        start=st.floats(-89.0, 0.0),
        steps=st.integers(0, 500),
        step=st.floats(0.001, 5.0),
        off=st.sampled_from([0.0, 1e-12, -1e-12, 0.3, 0.7]),
    )
    def test_is_the_size_of_the_grid_built(
        self, start: float, steps: int, step: float, off: float
    ) -> None:
        stop = start + (steps + off) * step
        if stop >= 90.0 or stop < start:
            return
        assert grid_size(start, stop, step) == AngleGrid.from_range(start, stop, step).n

    def test_a_stop_a_rounding_off_the_grid_counts(self) -> None:
        assert grid_size(0.0, 0.3, 0.1) == 4  # 0.3 / 0.1 = 2.9999999999999996
        assert grid_size(0.0, 0.29, 0.1) == 3
