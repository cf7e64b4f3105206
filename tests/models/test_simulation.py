"""Tests of models.simulation on a reduced configuration (8 test patterns, 250 samples)."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import types

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from models import simulation
from models.errors import InvalidInputError, RayOffGridError, UnknownNameError
from models.estimators import train
from models.reflectance import WARD, parameter_combinations, sample_brdfs
from models.simulation import PATENT_TABLE_6, SimulationConfig, gap_sweep, run_simulation
from models.simulation_report import main, to_json, write_plots
from models.system import simulate_exact, system_matrix

ROUNDING = 1e-12

SMALL = SimulationConfig(
    test_parameters={"rho_d": [0.2, 0.6], "rho_s": [0.4, 0.8], "alpha": [0.08, 0.15]},
    training_parameters={
        "rho_d": [0.05, 0.35, 0.65, 0.95],
        "rho_s": [0.05, 0.35, 0.65, 0.95],
        "alpha": [0.04, 0.06, 0.08, 0.1, 0.13, 0.16, 0.2, 0.25, 0.3, 0.4],
    },
    fit_starts=1,
    timing_repeats=1,
    gap_sweep_spacing_cm=(),
)
SMALL_ARGS = [
    "--test",
    "rho_d=0.2,0.6",
    "--test",
    "rho_s=0.4,0.8",
    "--test",
    "alpha=0.08,0.15",
    "--train",
    "rho_d=0.05,0.5,0.95",
    "--train",
    "rho_s=0.05,0.5,0.95",
    "--train",
    "alpha=0.04,0.08,0.12,0.2,0.3,0.4",
    "--fit-starts",
    "1",
    "--no-sweep",
]


@pytest.fixture(scope="module")
def small_run():
    return run_simulation(SMALL)


class TestRun:
    def test_conditions_and_their_rmse(self, small_run) -> None:
        names = [c.name for c in small_run.conditions]
        assert names[:3] == ["1", "2", "3"]
        assert small_run.truth.shape == (8, 90)
        assert small_run.pixels.shape == (8, 7)
        for c in small_run.conditions:
            assert c.brdf.shape == (8, 90)
            expected = math.sqrt(np.mean((c.brdf - small_run.truth) ** 2))
            assert_allclose(c.rmse, expected, rtol=ROUNDING)
            assert_allclose(c.pattern_rmse, np.sqrt(np.mean((c.brdf - small_run.truth) ** 2, 1)))
            assert c.seconds > 0.0

    def test_truth_pixels_and_rmse_against_the_closed_form(self, small_run) -> None:
        """The truth is docs/method.md, 'The Ward model' on the grid for every combination of the
        test table (first parameter slowest), the pixels carry the configured 2 %
        relative noise, and condition 3's RMSE is that of a Wiener estimator trained
        here against that truth: each figure computed without the module's own code."""
        theta, view = SMALL.grid().radians, math.radians(SMALL.view_deg)
        rows = []
        table = SMALL.test_parameters
        for rho_d, rho_s, alpha in itertools.product(
            table["rho_d"], table["rho_s"], table["alpha"]
        ):
            lobe = np.exp(-(np.tan((theta - view) / 2) ** 2) / alpha**2)
            rows.append(
                rho_d + rho_s * lobe / (4 * alpha**2 * np.sqrt(np.cos(theta) * np.cos(view)))
            )
        truth = np.array(rows)
        assert_allclose(small_run.truth, truth, rtol=1e-12)
        clean = simulate_exact(WARD, parameter_combinations(WARD, table), SMALL.illuminations(),
                               SMALL.view_deg, sensitivity=SMALL.sensitivity)  # fmt: skip
        relative = (small_run.pixels - clean) / clean
        assert 0.5 * SMALL.noise < np.sqrt(np.mean(relative**2)) < 2.0 * SMALL.noise
        H = system_matrix(SMALL.illuminations(), SMALL.grid(), SMALL.sensitivity)
        samples = sample_brdfs(WARD, SMALL.grid(), SMALL.view_deg, SMALL.training_parameters)
        W = train("wiener", H, samples, noise=SMALL.noise_model())
        rmse_3 = math.sqrt(np.mean((W.estimate(small_run.pixels) - truth) ** 2))
        assert_allclose(small_run.condition("3").rmse, rmse_3, rtol=1e-9)

    def test_seconds_are_the_measured_wall_times(self, monkeypatch) -> None:
        """With a clock whose intervals are known (5, 1, 2, 5, 1, 2, ... seconds between a
        start and its stop), a one-shot condition reports one interval and a repeated one
        the median of three (2, not the mean 2.67): the timing is what is reported."""
        calls = itertools.count()
        intervals = (5.0, 1.0, 2.0)

        def clock() -> float:
            call = next(calls)
            pair, stop = divmod(call, 2)
            return 100.0 * pair + (intervals[pair % 3] if stop else 0.0)

        monkeypatch.setattr(simulation, "time", types.SimpleNamespace(perf_counter=clock))
        run = run_simulation(dataclasses.replace(SMALL, timing_repeats=3))
        assert run.condition("3").training_seconds == 5.0
        assert (run.condition("1").seconds, run.condition("2").seconds) == (1.0, 2.0)
        assert run.condition("3").seconds == 2.0
        assert run.condition("model_fit").seconds == 2.0
        assert to_json(run)["conditions"][0]["speedup_vs_wiener"] == 0.5

    def test_wiener_condition_is_the_estimator(self, small_run) -> None:
        H = system_matrix(SMALL.illuminations(), SMALL.grid(), SMALL.sensitivity)
        samples = sample_brdfs(WARD, SMALL.grid(), SMALL.view_deg, SMALL.training_parameters)
        estimator = train("wiener", H, samples, noise=SMALL.noise_model())
        assert_allclose(
            small_run.condition("3").brdf, estimator.estimate(small_run.pixels), rtol=ROUNDING
        )

    def test_light_distribution_matters_at_the_stated_geometry(self, small_run) -> None:
        assert small_run.condition("1").rmse > small_run.condition("2").rmse

    def test_wider_arrays_widen_the_gap(self, small_run) -> None:
        wide = run_simulation(dataclasses.replace(SMALL, spacing_cm=0.68))
        gap = wide.condition("1").rmse / wide.condition("2").rmse
        stated = small_run.condition("1").rmse / small_run.condition("2").rmse
        assert gap > 2.0 * stated

    def test_fixed_seed_is_deterministic(self, small_run) -> None:
        again = run_simulation(SMALL)
        assert_array_equal(again.pixels, small_run.pixels)
        for a, b in zip(again.conditions, small_run.conditions, strict=True):
            assert a.rmse == b.rmse

    def test_seed_changes_the_noise(self, small_run) -> None:
        other = run_simulation(dataclasses.replace(SMALL, seed=SMALL.seed + 1))
        assert not np.array_equal(other.pixels, small_run.pixels)

    def test_noise_free_modelled_fit_is_exact(self) -> None:
        clean = run_simulation(dataclasses.replace(SMALL, noise=0.0))
        assert clean.condition("2").rmse < 1e-4

    def test_unknown_condition(self, small_run) -> None:
        with pytest.raises(UnknownNameError, match="'4'"):
            small_run.condition("4")

    def test_notes_compare_with_the_patent(self, small_run) -> None:
        notes = " ".join(small_run.notes)
        assert "0.633" in notes
        assert "faster than condition 2" in notes


class TestSweep:
    def test_rows(self) -> None:
        rows = gap_sweep(SMALL, "spacing_cm", [0.17, 0.68])
        assert [row["spacing_cm"] for row in rows] == [0.17, 0.68]
        assert rows[1]["ray_spread_deg"] > 3.0 * rows[0]["ray_spread_deg"]
        assert rows[1]["gap"] > rows[0]["gap"]
        for row in rows:
            assert_allclose(row["gap"], row["rmse_1"] / row["rmse_2"], rtol=ROUNDING)

    def test_stops_at_the_patent_gap(self) -> None:
        rows = gap_sweep(SMALL, "spacing_cm", [1.0, 0.17], stop_at_patent_gap=True)
        assert len(rows) == 1
        assert rows[0]["gap"] >= PATENT_TABLE_6["1"]["rmse"] / PATENT_TABLE_6["2"]["rmse"]

    def test_automatic_sweep_reports_the_geometry(self) -> None:
        """The reduced patterns' gap at the stated geometry is small (about 2x), so the
        run sweeps the spacings and stops at the first with the patent's gap."""
        result = run_simulation(dataclasses.replace(SMALL, gap_sweep_spacing_cm=(0.68, 1.0)))
        assert [row["spacing_cm"] for row in result.sweep] == [0.68]
        assert any("appears at spacing_cm = 0.68" in note for note in result.notes)
        assert any("much smaller than the patent's" in note for note in result.notes)

    def test_no_automatic_sweep_when_the_gap_is_large(self) -> None:
        wide = dataclasses.replace(SMALL, spacing_cm=0.68, gap_sweep_spacing_cm=(1.0,))
        result = run_simulation(wide)
        assert result.sweep == ()
        assert not any("much smaller" in note for note in result.notes)

    def test_unknown_field(self) -> None:
        with pytest.raises(UnknownNameError, match="spacing_cm"):
            gap_sweep(SMALL, "seed", [1, 2])


class TestConfig:
    def test_defaults_are_the_patent_geometry(self) -> None:
        config = SimulationConfig()
        assert config.count == 5 and config.spacing_cm == 0.17 and config.distance_cm == 10.0
        assert len(config.positions_deg) == 7 and config.view_deg == 45.0
        assert config.noise == 0.02
        assert math.prod(len(v) for v in config.test_parameters.values()) == 120
        training = math.prod(len(v) for v in config.training_parameters.values())
        assert training > 120

    def test_tables_are_immutable(self) -> None:
        with pytest.raises(TypeError):
            SimulationConfig().test_parameters["alpha"] = (0.1,)  # type: ignore[index]

    def test_fit_bounds_span_the_training_table(self) -> None:
        assert SMALL.fit_bounds()["alpha"] == (0.04, 0.4)

    def test_invalid(self) -> None:
        with pytest.raises(InvalidInputError, match="noise"):
            SimulationConfig(noise=-0.1)
        with pytest.raises(InvalidInputError, match="fit_starts"):
            SimulationConfig(fit_starts=0)

    def test_rays_off_the_grid(self) -> None:
        with pytest.raises(RayOffGridError):
            run_simulation(dataclasses.replace(SMALL, positions_deg=(1.0, 45.0)))


class TestCommandLine:
    def test_json_structure_and_determinism(self, capsys) -> None:
        outputs = []
        for _ in range(2):
            assert main([*SMALL_ARGS, "--json"]) == 0
            outputs.append(json.loads(capsys.readouterr().out))
        first, second = outputs
        assert set(first) >= {"parameters", "conditions", "notes"}
        assert first["parameters"]["patterns"] == 8
        assert first["parameters"]["training_samples"] == 54
        assert first["parameters"]["spacing_cm"] == 0.17
        names = [c["name"] for c in first["conditions"]]
        assert names[:3] == ["1", "2", "3"]
        assert set(names) <= {"1", "2", "3", "model_fit"}
        for c in first["conditions"]:
            assert {"name", "method", "rmse", "seconds", "speedup_vs_wiener"} <= set(c)
            assert isinstance(c["method"], str) and c["rmse"] > 0.0 and c["seconds"] > 0.0
        assert [c["rmse"] for c in first["conditions"]] == [c["rmse"] for c in second["conditions"]]

    def test_geometry_options(self, capsys) -> None:
        args = [*SMALL_ARGS, "--spacing-cm", "0.5", "--count", "3", "--positions-deg", "30,45"]
        assert main([*args, "--distance-cm", "12", "--json"]) == 0
        parameters = json.loads(capsys.readouterr().out)["parameters"]
        assert parameters["spacing_cm"] == 0.5 and parameters["count"] == 3
        assert parameters["positions_deg"] == [30.0, 45.0]
        assert parameters["distance_cm"] == 12.0
        # 3 sources 0.5 cm apart at 12 cm: the outer rays are atan(0.5 / 12) off the centre
        assert_allclose(
            parameters["ray_spread_deg"], 2 * math.degrees(math.atan(0.5 / 12)), rtol=ROUNDING
        )

    def test_table(self, capsys) -> None:
        assert main(SMALL_ARGS) == 0
        out = capsys.readouterr().out
        assert "Wiener estimation" in out and "notes:" in out

    def test_bad_values_exit_with_a_message(self, capsys) -> None:
        assert main([*SMALL_ARGS, "--test", "beta=0.1"]) == 2
        assert "unknown Ward parameter 'beta'" in capsys.readouterr().err
        assert main([*SMALL_ARGS, "--test", "alpha=2"]) == 2
        assert "alpha" in capsys.readouterr().err


def test_plots(small_run, tmp_path) -> None:
    paths = write_plots(small_run, tmp_path / "figures")
    names = {p.name for p in paths}
    assert {"fig04_test_patterns.png", "fig09_worst_case.png", "fig10_worst_case_zoom.png"} <= names
    assert "fig05_condition_1.png" in names and "fig08_condition_3.png" in names
    for path in paths:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_json_of_a_run(small_run) -> None:
    data = to_json(small_run)
    json.dumps(data)  # JSON-able
    assert data["parameters"]["test_parameters"]["alpha"] == [0.08, 0.15]
