"""service.allocator: large answers reuse the heap instead of fresh, faulting mappings.

Each check runs in its own interpreter, so that the allocator starts as a server's does
and the test process's own is left alone.
"""

from __future__ import annotations

import platform
import subprocess
import sys
import textwrap

import pytest

# An estimate's shape of work: a worker thread writes a (10,000, 90) float32 answer and
# joins it into a body; the caller frees it. Minor page faults per request are printed.
_WORKLOAD = textwrap.dedent(
    """
    import resource, sys
    from concurrent.futures import ThreadPoolExecutor
    import numpy as np
    from service.allocator import keep_large_allocations

    applied = keep_large_allocations() if sys.argv[1] == "keep" else None
    pool = ThreadPoolExecutor(1)

    def answer():
        out = np.empty((10_000, 90), np.float32)
        out.fill(1.0)
        return b"".join((b"header", memoryview(out.reshape(-1).view(np.uint8))))

    for request in range(40):
        if request == 10:
            start = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        body = pool.submit(answer).result()
        del body
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - start
    print(applied, faults / 30)
    """
)

_PAGES_OF_ONE_ANSWER = 10_000 * 90 * 4 // 4096  # 878


def _faults_per_request(mode: str) -> tuple[str, float]:
    done = subprocess.run(
        [sys.executable, "-c", _WORKLOAD, mode], capture_output=True, text=True, check=True
    )
    applied, faults = done.stdout.split()
    return applied, float(faults)


_GLIBC = platform.libc_ver()[0] == "glibc"


@pytest.mark.skipif(not _GLIBC, reason="the thresholds are glibc's")
class TestKeepLargeAllocations:
    def test_applies_on_glibc(self) -> None:
        applied, _ = _faults_per_request("keep")
        assert applied == "True"

    def test_an_answer_costs_no_page_faults_once_kept(self) -> None:
        _, faults = _faults_per_request("keep")
        # a few pages of bookkeeping at most, not the answer's 878 pages (twice)
        assert faults < _PAGES_OF_ONE_ANSWER / 10

    def test_without_it_each_answer_is_mapped_fresh(self) -> None:
        # the failure keep_large_allocations removes (if glibc ever stops doing this, the
        # module is no longer needed and this test says so)
        _, faults = _faults_per_request("default")
        assert faults >= _PAGES_OF_ONE_ANSWER
