"""Tests of models.estimators.LinearOperator: the one way to apply a linear estimator."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from models.errors import OverflowRangeError
from models.estimators import Estimator, LinearOperator
from tests.rounding import assert_same_product

RTOL = {np.float32: 1e-5, np.float64: 1e-12}
"""Products against a float64 reference, per dtype (rounding of the GEMM)."""


def _map(seed: int, k: int = 5, m: int = 3) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.normal(size=(k, m)), rng.normal(size=k)


class TestApply:
    @settings(max_examples=20, deadline=None)
    @given(
        seed=st.integers(0, 2**31),
        count=st.integers(0, 300),
        dtype=st.sampled_from([np.float32, np.float64]),
        affine=st.booleans(),
    )
    def test_rows_and_columns_are_w_v_plus_b(
        self, seed: int, count: int, dtype: type, affine: bool
    ) -> None:
        W, b = _map(seed)
        b = b if affine else np.zeros_like(b)
        op = LinearOperator(W, b, dtype)
        v = np.random.default_rng(seed + 1).normal(size=(count, 3)).astype(dtype)
        expected = v.astype(np.float64) @ W.T + b
        rows = op.apply(v, np.empty((count, 5), dtype))
        columns = op.apply(np.ascontiguousarray(v.T), np.empty((5, count), dtype), layout="columns")
        assert rows.dtype == columns.dtype == dtype
        assert_allclose(rows, expected, rtol=RTOL[dtype], atol=RTOL[dtype])
        assert_allclose(columns.T, expected, rtol=RTOL[dtype], atol=RTOL[dtype])

    def test_threads_give_the_same_product(self) -> None:
        # the second thread's blocks start at another row, so BLAS may round them another
        # way (1 ulp on Haswell kernels): the same product within float32 rounding
        W, b = _map(3, k=90, m=7)
        op = LinearOperator(W, b, np.float32)
        v = np.random.default_rng(4).uniform(size=(70_000, 7)).astype(np.float32)
        one = op.apply(v, np.empty((70_000, 90), np.float32), workers=1)
        two = op.apply(v, np.empty((70_000, 90), np.float32), workers=2)
        W32, b32 = W.astype(np.float32), b.astype(np.float32)
        assert_same_product(two, one, v, W32, b32)
        assert_allclose(one, v.astype(np.float64) @ W.T + b, rtol=RTOL[np.float32], atol=1e-5)

    @pytest.mark.parametrize("affine", [False, True])
    @pytest.mark.parametrize("k", [90, 3000])
    def test_row_blocks_give_the_product(self, affine: bool, k: int) -> None:
        # k = 90: blocks under _SERIAL_MADDS (a few hundred rows, the last one partial);
        # k = 3000: too wide for them, the large multithreaded blocks
        W, b = _map(7, k=k, m=7)
        b = b if affine else np.zeros_like(b)
        op = LinearOperator(W, b, np.float32)
        v = np.random.default_rng(8).uniform(size=(10_001, 7)).astype(np.float32)
        out = op.apply(v, np.empty((10_001, k), np.float32))
        assert_allclose(out, v.astype(np.float64) @ W.T + b, rtol=RTOL[np.float32], atol=1e-5)

    def test_a_small_product_leaves_the_blas_pool_asleep(self) -> None:
        # the estimate of 10,000 pixels in one GEMM woke OpenBLAS's pool, whose threads
        # then spun ~0.1 s each time (12 CPU ms per request in the service): in blocks
        # under _SERIAL_MADDS they stay asleep. Measured in a fresh process, where the
        # only other threads are the pool's, as CPU ticks of those threads; the control
        # is the same product in one GEMM.
        code = textwrap.dedent(
            """
            import os, threading, time
            import numpy as np
            from models.estimators import LinearOperator

            def others():
                me, total = threading.get_native_id(), 0
                for tid in os.listdir("/proc/self/task"):
                    if int(tid) != me:
                        with open(f"/proc/self/task/{tid}/stat") as stat:
                            fields = stat.read().rsplit(")", 1)[1].split()
                        total += int(fields[11]) + int(fields[12])
                return total

            rng = np.random.default_rng(0)
            W = rng.normal(size=(90, 7))
            v = rng.uniform(size=(10_000, 7)).astype(np.float32)
            out = np.empty((10_000, 90), np.float32)
            operator = LinearOperator(W, None, np.float32)
            one_gemm = np.ascontiguousarray(W.T, dtype=np.float32)
            for name, product in [
                ("operator", lambda: operator.apply(v, out)),
                ("one_gemm", lambda: np.matmul(v, one_gemm, out=out)),
            ]:
                time.sleep(0.5)  # past the pool's spin after earlier calls
                before = others()
                for _ in range(30):
                    product()
                    time.sleep(0.01)
                print(name, others() - before)
            """
        )
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "2"}
        run = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
        )
        ticks = {
            name: int(value)
            for name, value in (line.split() for line in run.stdout.split("\n") if line)
        }
        if ticks["one_gemm"] < 5:
            pytest.skip(f"the one-GEMM control kept the BLAS pool idle too ({ticks})")
        assert ticks["operator"] <= 1 < ticks["one_gemm"], ticks

    def test_the_estimator_applies_through_it(self) -> None:
        W, b = _map(5)
        estimator = Estimator(W, b, np.arange(5.0), "wiener_affine", None, {}, np.eye(5))
        v = np.random.default_rng(6).normal(size=(4, 2, 3))
        assert_allclose(estimator.estimate(v), v @ W.T + b, rtol=1e-12)


class TestOverflowRule:
    @pytest.mark.parametrize("layout", ["rows", "columns"])
    @pytest.mark.parametrize("dtype", [np.float32, np.float64])
    def test_an_overflowing_product_is_inf_or_an_error(self, layout: str, dtype: type) -> None:
        huge = float(np.finfo(dtype).max) / 2  # three of them sum beyond the range
        op = LinearOperator(np.array([[1.0, 1.0, 1.0]]), None, dtype)
        v = np.full((3, 2), huge, dtype=dtype)  # columns: 2 vectors of 3 values
        v = v if layout == "columns" else np.ascontiguousarray(v.T)
        shape = (1, 2) if layout == "columns" else (2, 1)
        with np.errstate(over="ignore"):
            assert np.isinf(op.apply(v, np.empty(shape, dtype), layout=layout)).all()
        with pytest.raises(OverflowRangeError, match=f"magnitude .*{np.dtype(dtype).name}"):
            op.apply(v, np.empty(shape, dtype), layout=layout, overflow="raise")

    def test_a_failed_bound_with_finite_results_is_no_overflow(self) -> None:
        # |v| times the row sum exceeds the range, but the results cancel exactly
        op = LinearOperator(np.array([[1.0, -1.0]]), None, np.float64)
        v = np.full((3, 2), 1e308)
        assert_allclose(op.apply(v, np.empty((3, 1)), overflow="raise"), 0.0)

    def test_headroom_counts_a_later_gain(self) -> None:
        big = float(np.finfo(np.float32).max) / 8
        op = LinearOperator(np.eye(2), None, np.float32, headroom=16.0)
        with pytest.raises(OverflowRangeError):
            op.apply(np.full((2, 1), big, np.float32), np.empty((2, 1), np.float32),
                     layout="columns", overflow="raise")  # fmt: skip
        plain = LinearOperator(np.eye(2), None, np.float32)
        plain.apply(np.full((2, 1), big, np.float32), np.empty((2, 1), np.float32),
                    layout="columns", overflow="raise")  # fmt: skip

    def test_the_estimator_raises_on_request(self) -> None:
        estimator = Estimator(np.ones((4, 2)), np.zeros(4), np.arange(4.0), "wiener", None, {},
                              np.eye(4))  # fmt: skip
        v = np.full((1, 2), 1e308)
        with np.errstate(over="ignore"):
            assert np.isinf(estimator.estimate(v)).all()  # the documented default
        with pytest.raises(OverflowRangeError, match=r"1e\+308.*float64"):
            estimator.estimate(v, overflow="raise")
        assert_allclose(estimator.estimate(np.ones(2), overflow="raise"), 2.0)
