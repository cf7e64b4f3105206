"""Tests of benchmarks.bench: the figures it reports and side-effect-free plugin discovery.

Timings are never asserted (they belong to the benchmark's output); only what the
figures are and how they relate.
"""

from __future__ import annotations

import itertools
import subprocess
import sys
import types

import pytest
from numpy.testing import assert_allclose

from benchmarks import bench
from benchmarks.bench import BENCHMARKS, BenchConfig, format_figures, main, plugin_names, run

TINY = BenchConfig(repeat=1, pixels=2_000, samples=500, seed=1)


@pytest.fixture(scope="module")
def figures() -> list:
    return run(None, TINY)


def test_default_run_is_the_built_in_benchmarks(figures: list) -> None:
    assert list(BENCHMARKS) == ["apply", "train"]
    assert {f.benchmark for f in figures} == {"apply", "train"}
    for f in figures:
        assert f.value > 0.0, f


def test_apply_reports_the_ratio_to_the_memory_bound_copy(figures: list) -> None:
    apply = {f.name: f for f in figures if f.benchmark == "apply"}
    estimate = next(f for name, f in apply.items() if name.startswith("estimate, wiener, float32"))
    assert "P=2000, n=90, m=7" in estimate.name and estimate.unit == "Mpx/s"
    copy = apply["memory-bound copy of the output bytes (np.copyto)"]
    ratio = apply["estimate rate / copy rate"]
    assert ratio.unit == "ratio" and ratio.goal == ">= 0.5"
    assert_allclose(ratio.value, estimate.value / copy.value, rtol=1e-12)
    assert ratio.met == (ratio.value >= 0.5)


def test_train_reports_seconds_against_the_goal(figures: list) -> None:
    train = [f for f in figures if f.benchmark == "train"]
    assert [f.name for f in train] == [
        "train wiener, N=500, n=181, m=16",
        "train wiener_affine, N=500, n=181, m=16",
    ]
    for f in train:
        assert f.unit == "s" and f.goal == "< 1" and f.met == (f.value < 1.0)
    assert "train wiener_affine" in format_figures(figures)


def test_unknown_benchmark() -> None:
    with pytest.raises(KeyError, match=r"'nothing'.*built-in: \['apply', 'train'\]"):
        run(["nothing"], TINY)
    with pytest.raises(SystemExit):
        main(["--only", "nothing"])


def test_plugins_are_found_without_being_imported() -> None:
    """Listing and the default run import no plugin (a plugin's import may be costly or
    change the process); selecting a plugin imports it. Run in a fresh interpreter so
    this process's environment and modules stay untouched."""
    assert "model_fit" in plugin_names()
    code = (
        "import os, sys\n"
        "from benchmarks.bench import BenchConfig, main, plugin_names, run\n"
        "before = dict(os.environ)\n"
        "assert 'model_fit' in plugin_names()\n"
        "assert main(['--list']) == 0\n"
        "run(['apply'], BenchConfig(repeat=1, pixels=100))\n"
        "assert 'benchmarks.bench_model_fit' not in sys.modules\n"
        "assert dict(os.environ) == before\n"
        "try:\n"
        "    run(['model_fit'], BenchConfig(repeat=1, pixels=100))\n"
        "except KeyError as exc:\n"
        "    assert 'defines no BENCHMARKS' in str(exc), exc\n"
        "assert 'benchmarks.bench_model_fit' in sys.modules\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
    )
    assert done.returncode == 0, done.stderr
    assert "model_fit (plugin)" in done.stdout


def _clock(intervals: list[float]) -> types.SimpleNamespace:
    """A perf_counter whose k-th start-stop pair is ``intervals[k]`` seconds apart."""
    calls = itertools.count()

    def perf_counter() -> float:
        pair, stop = divmod(next(calls), 2)
        return 1000.0 * pair + (intervals[pair] if stop else 0.0)

    return types.SimpleNamespace(perf_counter=perf_counter)


class TestFiguresFromAKnownClock:
    """The figures are the timed callables' rates under the right labels: with a clock
    whose intervals are known, every figure has a value computed here by hand."""

    def test_best_times_takes_each_callables_best_round(self, monkeypatch) -> None:
        # two rounds of (a, b): a takes 3 then 1 s, b 2 then 4 s
        monkeypatch.setattr(bench, "time", _clock([3.0, 2.0, 1.0, 4.0]))
        assert bench.best_times({"a": lambda: None, "b": lambda: None}, 2) == {"a": 1.0, "b": 2.0}

    def test_apply_rates_bandwidth_and_ratio(self, monkeypatch) -> None:
        # one round of copy, write, wiener, affine, single_gemm, then the allocating run
        monkeypatch.setattr(bench, "time", _clock([0.5, 0.25, 1.0, 2.0, 4.0, 8.0]))
        P = 2_000
        figures = bench.bench_apply(BenchConfig(repeat=1, pixels=P))
        values = {f.name.split(",")[0].strip(): f for f in figures}
        rates = [f.value for f in figures if f.unit == "Mpx/s"]
        # wiener, affine, allocating, single GEMM, copy, write: P pixels / seconds / 1e6
        assert rates == pytest.approx([P / t / 1e6 for t in (1.0, 2.0, 8.0, 4.0, 0.5, 0.25)])
        bandwidth = next(f for f in figures if f.unit == "GB/s")
        assert bandwidth.value == pytest.approx(2 * P * 90 * 4 / 1e9 / 0.5)  # read + write
        ratio = values["estimate rate / copy rate"]
        assert ratio.value == pytest.approx(0.5) and ratio.met  # 1 s against the copy's 0.5 s

    def test_train_seconds_and_goal(self, monkeypatch) -> None:
        monkeypatch.setattr(bench, "time", _clock([0.5, 1.5]))
        wiener, affine = bench.bench_train(BenchConfig(repeat=1, samples=200))
        assert (wiener.value, wiener.met) == (0.5, True)
        assert (affine.value, affine.met) == (1.5, False)
