"""``brdf-ingest --dask`` on a real ``distributed.LocalCluster`` of 2 worker processes.

The service (the in-process uvicorn server of ``test_ingest``) holds the rig and the
estimator; the Dask run fetches it once and estimates on the workers. Checked: the
outputs are byte for byte those of the HTTP path, failures are reported per object as
the HTTP path reports them, a rerun skips what is done, the object of a worker killed
(SIGKILL) while it works on it is done by another worker, the object of a task whose
future fails (cancelled while it runs, or KilledWorker once the scheduler allows no lost
worker) is submitted again and done, and an output write that fails halfway (the
workers' RLIMIT_FSIZE: EFBIG after 4 KiB) leaves no file behind.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from brdf_client.client import BRDFClient
from brdf_client.ingest import ingest, main, output_name
from service.dask_ingest import DaskIngestError, ingest_on_dask
from tests.service import test_ingest

# the HTTP path's fixtures: its served estimator and its archive folder
scene, server, root = test_ingest.scene, test_ingest.server, test_ingest.root

distributed = pytest.importorskip("distributed")

WORKERS = 2
#: Bound on the wait for a task to reach a worker, and for a run to end.
WAIT_S = 60.0


@contextlib.contextmanager
def _local_cluster() -> Iterator[tuple[str, object]]:
    """(scheduler address, client) of a local cluster of 2 worker processes, all up."""
    local = distributed.LocalCluster(
        n_workers=WORKERS,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        host="127.0.0.1",
    )
    client = distributed.Client(local)
    try:
        client.wait_for_workers(WORKERS, timeout=WAIT_S)
        yield local.scheduler_address, client
    finally:
        client.close()
        local.close()


@pytest.fixture(scope="module")
def cluster() -> Iterator[tuple[str, object]]:
    """The module's cluster, for the tests that kill and cancel nothing."""
    with _local_cluster() as address_client:
        yield address_client


@pytest.fixture
def fresh_cluster() -> Iterator[tuple[str, object]]:
    """A cluster of its own, for a test that kills or cancels workers.

    A killed worker's nanny starts a new one only some time later (more than two minutes
    at load 14 on 2 cores): a test after it on the same cluster would find one worker,
    and the ``Client.run`` settings it makes on every worker (a held object, a file size
    limit) would miss the late one.
    """
    with _local_cluster() as address_client:
        yield address_client


def _outputs(folder: Path) -> dict[str, bytes]:
    return {path.parent.name: path.read_bytes() for path in sorted(folder.glob("*/*"))}


class TestDaskIngest:
    def test_outputs_equal_the_http_paths_and_a_rerun_skips_them(
        self, root: Path, server: tuple[str, str], cluster: tuple[str, object], tmp_path: Path
    ) -> None:
        url, estimator_id = server
        address, _ = cluster
        with BRDFClient(url, retries=1, timeout=60.0) as client:
            over_http = ingest(
                root, client, estimator_id, output_dir=tmp_path / "http", progress=False
            )
            on_dask = ingest_on_dask(
                root, client, estimator_id, address, output_dir=tmp_path / "dask", progress=False
            )
        assert on_dask.done == over_http.done == ["bowl", "vase"]
        assert set(on_dask.failed) == set(over_http.failed) == {"short", "muddled"}
        assert on_dask.failed["muddled"] == over_http.failed["muddled"]
        assert on_dask.failed["short"].startswith("422 ")
        assert "m = 7" in on_dask.failed["short"]
        http_files, dask_files = _outputs(tmp_path / "http"), _outputs(tmp_path / "dask")
        assert set(dask_files) == {"bowl", "vase"}
        assert dask_files == http_files  # byte for byte

        with BRDFClient(url, retries=1, timeout=60.0) as client:
            again = ingest_on_dask(
                root, client, estimator_id, address, output_dir=tmp_path / "dask", progress=False
            )
        assert again.done == []
        assert again.skipped == ["bowl", "vase"]
        assert set(again.failed) == {"short", "muddled"}

    def test_the_command_line_with_a_scheduler_address(
        self, root: Path, server: tuple[str, str], cluster: tuple[str, object], capsys
    ) -> None:
        url, estimator_id = server
        address, _ = cluster
        status = main(
            [str(root), "--estimator", estimator_id, "--url", url, "--dask", address, "--quiet"]
        )
        assert status == 1  # two objects cannot be estimated
        out = capsys.readouterr().out
        assert "objects done: 2, skipped (already done): 0, failed: 2" in out
        assert "FAILED short: 422" in out
        assert (root / "vase" / output_name(estimator_id, "npy")).is_file()

    def test_a_bad_scheduler_is_a_usage_error(
        self, root: Path, server: tuple[str, str], capsys
    ) -> None:
        url, estimator_id = server
        status = main([str(root), "--estimator", estimator_id, "--url", url, "--dask", "redis:1"])
        assert status == 2
        assert "expected a scheduler address such as tcp://host:8786" in capsys.readouterr().err
        with BRDFClient(url) as client, pytest.raises(DaskIngestError, match="404"):
            ingest_on_dask(root, client, "e" * 64, "local:1", progress=False)


def _pid_of_worker_running(client: object, name: str) -> int:
    """Wait until the task of object ``name`` is on a worker; return that worker's pid."""
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        processing = client.processing()  # type: ignore[attr-defined]
        for worker, keys in processing.items():
            if any(f"brdf-ingest-{name}-" in str(key) for key in keys):
                pids = client.run(os.getpid, workers=[worker])  # type: ignore[attr-defined]
                return int(pids[worker])
        time.sleep(0.05)
    raise TimeoutError(f"the task of {name!r} never reached a worker")


def _hold_object(folder_name: str, release: str) -> None:
    """Run on every worker: its task for ``folder_name`` waits until ``release`` exists."""
    import service.dask_ingest as module

    original = module.estimate_images

    def held(context, uploads, **options):  # type: ignore[no-untyped-def]
        if f"/{folder_name}/" in str(getattr(uploads.images[0].file, "name", "")):
            while not os.path.exists(release):
                time.sleep(0.01)
        return original(context, uploads, **options)

    module.estimate_images = held


@pytest.mark.slow
class TestKilledWorker:
    def test_its_object_is_done_by_another_worker(
        self,
        root: Path,
        server: tuple[str, str],
        fresh_cluster: tuple[str, object],
        tmp_path: Path,
    ) -> None:
        url, estimator_id = server
        address, dask_client = fresh_cluster
        # "held": a copy of vase whose task waits on its worker until the test releases it,
        # so that the worker can be killed while it holds the object
        held = root / "held"
        held.mkdir()
        for path in sorted((root / "vase").iterdir()):
            (held / path.name).write_bytes(path.read_bytes())
        release = tmp_path / "release"
        dask_client.run(_hold_object, "held", str(release))  # type: ignore[attr-defined]
        result: dict[str, object] = {}

        def run() -> None:
            with BRDFClient(url, retries=1, timeout=60.0) as client:
                result["summary"] = ingest_on_dask(
                    root, client, estimator_id, address, output_dir=tmp_path, progress=False
                )

        runner = threading.Thread(target=run, daemon=True)
        runner.start()
        victim = _pid_of_worker_running(dask_client, "held")
        time.sleep(0.3)  # it is now waiting inside the task
        os.kill(victim, signal.SIGKILL)
        release.touch()  # the rescheduled task may go on, on whichever worker gets it
        runner.join(WAIT_S)
        assert not runner.is_alive(), "the run did not end after the worker was killed"
        summary = result["summary"]
        assert summary.done == ["bowl", "held", "vase"], summary.format()  # type: ignore[attr-defined]
        name = output_name(estimator_id, "npy")
        assert (tmp_path / "held" / name).read_bytes() == (tmp_path / "vase" / name).read_bytes()
        alive = dask_client.run(os.getpid)  # type: ignore[attr-defined]
        assert victim not in alive.values()


def _copy_object(root: Path, source: str, name: str) -> None:
    (root / name).mkdir()
    for path in sorted((root / source).iterdir()):
        (root / name / path.name).write_bytes(path.read_bytes())


def _cancel_when_running(client: object, name: str) -> None:
    """Wait until the task of ``name`` is on a worker; cancel it for every client."""
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        for keys in client.processing().values():  # type: ignore[attr-defined]
            for key in keys:
                if f"brdf-ingest-{name}-" in str(key):
                    future = distributed.Future(key, client=client)
                    client.cancel([future], force=True)  # type: ignore[attr-defined]
                    return
        time.sleep(0.05)
    raise TimeoutError(f"the task of {name!r} never reached a worker")


class TestLostTask:
    def test_a_cancelled_task_is_submitted_again_and_its_object_done(
        self,
        root: Path,
        server: tuple[str, str],
        fresh_cluster: tuple[str, object],
        tmp_path: Path,
    ) -> None:
        url, estimator_id = server
        address, dask_client = fresh_cluster
        # "cancelled": a copy of vase whose task waits on its worker until released, so that
        # it can be cancelled (its future fails with CancelledError) while it runs
        _copy_object(root, "vase", "cancelled")
        release = tmp_path / "release"
        dask_client.run(_hold_object, "cancelled", str(release))  # type: ignore[attr-defined]
        result: dict[str, object] = {}

        def run() -> None:
            with BRDFClient(url, retries=1, timeout=60.0) as client:
                result["summary"] = ingest_on_dask(
                    root, client, estimator_id, address, output_dir=tmp_path, progress=False
                )

        runner = threading.Thread(target=run, daemon=True)
        runner.start()
        try:
            _cancel_when_running(dask_client, "cancelled")
        finally:
            release.touch()
        runner.join(WAIT_S)
        assert not runner.is_alive(), "the run did not end after its task was cancelled"
        summary = result["summary"]
        assert summary.done == ["bowl", "cancelled", "vase"], summary.format()  # type: ignore[attr-defined]
        name = output_name(estimator_id, "npy")
        redone = (tmp_path / "cancelled" / name).read_bytes()
        assert redone == (tmp_path / "vase" / name).read_bytes()


#: Bytes a worker may write to one file while its writes are made to fail (RLIMIT_FSIZE):
#: less than one output (an npy of 16 x 24 x 9 float32), so each write fails halfway.
WRITE_LIMIT = 4096


def _limit_file_size(limit: int | None) -> None:
    """Run on every worker: writes past ``limit`` bytes fail with EFBIG (None: no limit)."""
    import resource

    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # an OSError, not the process's death
    _, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (hard if limit is None else limit, hard))


class TestFailedWrite:
    def test_a_write_that_fails_halfway_leaves_no_file_and_a_rerun_does_it(
        self,
        root: Path,
        server: tuple[str, str],
        cluster: tuple[str, object],
        tmp_path: Path,
    ) -> None:
        url, estimator_id = server
        address, dask_client = cluster
        with BRDFClient(url, retries=1, timeout=60.0) as client:
            ingest(root, client, estimator_id, output_dir=tmp_path / "http", progress=False)
        expected = _outputs(tmp_path / "http")
        assert min(len(content) for content in expected.values()) > 2 * WRITE_LIMIT
        output = tmp_path / "dask"
        dask_client.run(_limit_file_size, WRITE_LIMIT)  # type: ignore[attr-defined]
        try:
            with BRDFClient(url, retries=1, timeout=60.0) as client:
                failed = ingest_on_dask(
                    root, client, estimator_id, address, output_dir=output, progress=False
                )
        finally:
            dask_client.run(_limit_file_size, None)  # type: ignore[attr-defined]
        assert failed.done == []
        assert {"bowl", "vase"} <= set(failed.failed), failed.format()
        assert "File too large" in failed.failed["vase"]
        # neither the output's name nor a temporary beside it holds part of an output
        assert sorted(path for path in output.rglob("*") if path.is_file()) == []

        with BRDFClient(url, retries=1, timeout=60.0) as client:
            again = ingest_on_dask(
                root, client, estimator_id, address, output_dir=output, progress=False
            )
        assert again.done == ["bowl", "vase"], again.format()
        assert _outputs(output) == expected


def _set_allowed_failures(dask_scheduler: object, count: int) -> int:
    """Run on the scheduler: tasks err (KilledWorker) after ``count`` lost workers."""
    before = dask_scheduler.allowed_failures  # type: ignore[attr-defined]
    dask_scheduler.allowed_failures = count  # type: ignore[attr-defined]
    return int(before)


@pytest.mark.slow
class TestKilledWorkerError:
    def test_a_task_that_fails_with_killed_worker_is_submitted_again(
        self,
        root: Path,
        server: tuple[str, str],
        fresh_cluster: tuple[str, object],
        tmp_path: Path,
    ) -> None:
        url, estimator_id = server
        address, dask_client = fresh_cluster
        # the scheduler gives a task up at its first lost worker: its future fails with
        # KilledWorker, and only the ingest's own resubmission can still do the object
        _copy_object(root, "vase", "killed")
        release = tmp_path / "release"
        dask_client.run(_hold_object, "killed", str(release))  # type: ignore[attr-defined]
        before = dask_client.run_on_scheduler(_set_allowed_failures, count=0)  # type: ignore[attr-defined]
        result: dict[str, object] = {}

        def run() -> None:
            with BRDFClient(url, retries=1, timeout=60.0) as client:
                result["summary"] = ingest_on_dask(
                    root, client, estimator_id, address, output_dir=tmp_path, progress=False
                )

        runner = threading.Thread(target=run, daemon=True)
        runner.start()
        try:
            victim = _pid_of_worker_running(dask_client, "killed")
            time.sleep(0.3)  # it is now waiting inside the task
            os.kill(victim, signal.SIGKILL)
        finally:
            release.touch()
            runner.join(WAIT_S)
            dask_client.run_on_scheduler(_set_allowed_failures, count=before)  # type: ignore[attr-defined]
        assert not runner.is_alive(), "the run did not end after the worker was killed"
        summary = result["summary"]
        assert summary.done == ["bowl", "killed", "vase"], summary.format()  # type: ignore[attr-defined]
        name = output_name(estimator_id, "npy")
        redone = (tmp_path / "killed" / name).read_bytes()
        assert redone == (tmp_path / "vase" / name).read_bytes()
