"""Tests of benchmarks.baseline: the "vs baseline" column on fixed numbers (no timing)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from benchmarks.baseline import (
    BASELINE_PATH,
    Baseline,
    guard,
    higher_is_better,
    load_baseline,
    record_baseline,
    versus,
)
from benchmarks.bench import Figure, format_figures


class TestVersus:
    def test_a_faster_rate_is_above_one(self) -> None:
        assert versus(100.0, 80.0) == "1.25x of 80"

    def test_a_slower_rate_is_marked(self) -> None:
        assert versus(60.0, 80.0) == "0.75x of 80 SLOWER"

    def test_within_the_noise_is_not_marked(self) -> None:
        assert versus(75.0, 80.0) == "0.94x of 80"

    def test_a_shorter_time_is_better(self) -> None:
        assert versus(2.0, 4.0, higher_is_better=False) == "2.00x of 4"
        assert versus(8.0, 4.0, higher_is_better=False) == "0.50x of 4 SLOWER"

    @pytest.mark.parametrize(("value", "base"), [(0.0, 80.0), (80.0, 0.0), (-1.0, 2.0)])
    def test_no_factor_without_positive_figures(self, value: float, base: float) -> None:
        assert versus(value, base) == "-"

    def test_units(self) -> None:
        assert higher_is_better("req/s") and higher_is_better("Mpx/s")
        assert higher_is_better("ratio")
        assert not higher_is_better("s") and not higher_is_better("rmse")


class TestRecordAndLoad:
    def test_round_trip_keeps_other_benchmarks(self, tmp_path: Path) -> None:
        path = tmp_path / "baseline.json"
        record_baseline("a", {"rate": 10.0}, {"pixels": 5}, path)
        record_baseline("b", {"time": 2.0}, {}, path)
        a = load_baseline("a", path)
        assert a is not None and a.figures == {"rate": 10.0}
        assert a.settings == {"pixels": 5}
        assert "commit" in a.where and "load" in a.where
        assert load_baseline("b", path) is not None
        assert load_baseline("c", path) is None

    def test_missing_file_is_no_baseline(self, tmp_path: Path) -> None:
        assert load_baseline("a", tmp_path / "none.json") is None

    def test_other_settings_do_not_match(self) -> None:
        base = Baseline({"rate": 10.0}, {"pixels": 5})
        assert base.matches({"pixels": 5, "dtype": "float32"})
        assert not base.matches({"pixels": 6})

    def test_unrecorded_figure_shows_a_dash(self) -> None:
        base = Baseline({"rate": 10.0})
        assert base.column("other", 3.0, "Mpx/s") == "-"
        assert base.column("rate", 5.0, "Mpx/s") == "0.50x of 10 SLOWER"


def test_format_figures_prints_the_column() -> None:
    figures = [
        Figure("apply", "estimate rate / copy rate", 0.45, "ratio"),
        Figure("apply", "unrecorded", 3.0, "Mpx/s"),
        Figure("train", "training", 1.0, "s"),
    ]
    table = format_figures(figures, {"apply": Baseline({"estimate rate / copy rate": 0.9})})
    lines = table.splitlines()
    assert "vs baseline" in lines[0]
    assert "0.50x of 0.9 SLOWER" in lines[1]
    assert lines[2].split()[-1] == "-" and lines[3].split()[-1] == "-"
    assert "vs baseline" not in format_figures(figures)


def test_the_committed_baseline_is_live() -> None:
    # what the benchmarks compare against by default: both files' entries load, and
    # bench_http's were measured with its default settings
    document = json.loads(BASELINE_PATH.read_text())
    assert {"bench_http", "bench.apply"} <= set(document)
    http = load_baseline("bench_http")
    assert http is not None and "HTTP .npy, lean client" in http.figures
    assert http.matches({"pixels": 10_000, "dtype": "float32", "step_deg": None})


class TestGuard:
    def test_compares_figures_of_the_same_settings(self, tmp_path: Path) -> None:
        path = tmp_path / "baseline.json"
        guard("b", {"rate": (4.0, "Mpx/s"), "upload": (6.0, "s")}, {"side": 9},
              record=True, path=path)  # fmt: skip
        lines = guard("b", {"rate": (2.0, "Mpx/s"), "upload": (3.0, "s")}, {"side": 9}, path=path)
        assert lines[0].startswith("vs baseline (above 1 better; recorded at commit")
        rate, upload = lines[2:]
        assert rate.split()[0] == "rate" and rate.endswith("0.50x of 4 SLOWER")
        assert upload.split()[0] == "upload" and upload.endswith("2.00x of 6")

    def test_other_settings_or_benchmarks_are_not_compared(self, tmp_path: Path) -> None:
        path = tmp_path / "baseline.json"
        guard("b", {"upload": (6.0, "s")}, {"side": 9}, record=True, path=path)
        for name, settings in [("b", {"side": 5}), ("c", {"side": 9})]:
            (line,) = guard(name, {"upload": (3.0, "s")}, settings, path=path)
            assert line.startswith(f"vs baseline: none recorded for {name}")

    def test_the_committed_file_guards_the_upload_images_and_training(self) -> None:
        for name in ("bench_images", "bench_objects.upload", "bench_prior_training"):
            base = load_baseline(name, BASELINE_PATH)
            assert base is not None and base.figures and "commit" in base.where
