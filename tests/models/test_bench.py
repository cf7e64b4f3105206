"""Tests of benchmarks.bench: the figures it reports and side-effect-free plugin discovery.

Timings are never asserted (they belong to the benchmark's output); only what the
figures are and how they relate.
"""

from __future__ import annotations

import subprocess
import sys

import pytest
from numpy.testing import assert_allclose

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
