"""The real server process, driven end to end by the client over loopback.

``python -m service --port <free> --data-dir <tmp>`` runs as a subprocess (via
`harness.process.ServerProcess`): the patent's experiment goes through it (register a rig of
source arrays, train a Wiener estimator from a Ward grid, simulate noisy pixels, estimate
over .npy, compare with the truth and with the same computation in-process), the process
stops cleanly on SIGTERM, and a restart on the same data directory (with two workers)
serves everything stored before.
"""

from __future__ import annotations

import os
import signal
import socket
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from brdf_client.client import BRDFClient
from harness.process import ServerProcess, patent_rig, ward_training_grid
from models.estimators import train
from models.grid import AngleGrid
from models.noise import RelativeNoise
from models.reflectance import sample_brdfs
from models.simulation import SimulationConfig
from models.system import system_matrix
from service.__main__ import BLAS_THREAD_VARIABLES, _settings_from, build_parser, main, share_cores

#: Grid spacing of the test rig (0..88 degrees: n = 45).
STEP_DEG = 2.0
#: The same numbers computed by the server and in-process differ by round-off only.
SAME_COMPUTATION_RTOL = 1e-9
#: One GEMM of m = 7 terms in float64.
GEMM_RTOL = 1e-12
#: Wiener from a Ward prior must beat guessing the prior mean by at least this factor.
IMPROVEMENT_OVER_PRIOR_MEAN = 5.0
#: Bound on the Wiener RMSE over the 120 test patterns with 2 % noise: the patent reports
#: 0.179 for its (lost) tables; these tables give about 0.15.
WIENER_RMSE_BOUND = 0.25

CONFIG = SimulationConfig()
#: The patent's 120 Ward test patterns (all combinations) and its training grid.
TEST_GRID = {name: list(values) for name, values in CONFIG.test_parameters.items()}
WARD_TRAINING_GRID = ward_training_grid()
WIENER_REQUEST = {
    "method": "wiener",
    "samples": {"model": "ward", "parameters": WARD_TRAINING_GRID},
    "noise": {"relative": 0.02},
}


@dataclass
class FirstRun:
    """What the first server process stored and answered."""

    data_dir: Path
    rig_id: str
    estimator_id: str
    H: np.ndarray
    W: np.ndarray
    rho: np.ndarray
    v: np.ndarray
    rho_hat: np.ndarray
    returncode: int | None
    log: str


@pytest.fixture(scope="module")
def first_run(tmp_path_factory: pytest.TempPathFactory) -> FirstRun:
    data_dir = tmp_path_factory.mktemp("server-data")
    log_path = data_dir.parent / f"{data_dir.name}.log"
    rig = patent_rig(STEP_DEG)
    grid = AngleGrid.from_spec(rig["angles_deg"])
    rho = sample_brdfs("ward", grid, rig["view_deg"], TEST_GRID)
    with log_path.open("w+b") as log, ServerProcess(data_dir, log=log, log_level="info") as server:
        with BRDFClient(server.url, retries=2) as client:
            rig_id = client.register_rig(rig).id
            estimator_id = client.train_estimator(rig_id, WIENER_REQUEST).id
            H = client.system_matrix(rig_id)
            W = client.estimator_matrix(estimator_id)
            v = client.simulate(
                rig_id, {"brdfs": rho.tolist(), "noise": {"relative": 0.02}, "seed": 11}
            )
            rho_hat = client.estimate(estimator_id, v)
        server.stop()
    return FirstRun(
        data_dir=data_dir,
        rig_id=rig_id,
        estimator_id=estimator_id,
        H=H,
        W=W,
        rho=rho,
        v=v,
        rho_hat=rho_hat,
        returncode=server.returncode,
        log=log_path.read_text(errors="replace"),
    )


class TestPatentExperiment:
    def test_system_matrix_is_the_models_one(self, first_run: FirstRun) -> None:
        grid = AngleGrid.from_range(0.0, 89.0, STEP_DEG)
        H = system_matrix(CONFIG.illuminations(), grid, sensitivity=1.0)
        assert first_run.H.shape == (7, 45)
        assert_allclose(first_run.H, H, rtol=SAME_COMPUTATION_RTOL)

    def test_wiener_matrix_is_the_models_one(self, first_run: FirstRun) -> None:
        grid = AngleGrid.from_range(0.0, 89.0, STEP_DEG)
        samples = sample_brdfs("ward", grid, 45.0, WARD_TRAINING_GRID)
        estimator = train("wiener", first_run.H, samples=samples, noise=RelativeNoise(0.02))
        assert_allclose(first_run.W, estimator.W, rtol=SAME_COMPUTATION_RTOL, atol=1e-14)

    def test_estimates_are_one_matrix_product(self, first_run: FirstRun) -> None:
        assert first_run.rho_hat.shape == first_run.rho.shape
        assert_allclose(first_run.rho_hat, first_run.v @ first_run.W.T, rtol=GEMM_RTOL)

    def test_noise_was_added(self, first_run: FirstRun) -> None:
        clean = first_run.rho @ first_run.H.T
        relative = (first_run.v - clean) / clean
        # 2 % relative noise over 840 values: the sample spread is near 0.02
        assert 0.015 < float(np.std(relative)) < 0.025

    def test_wiener_beats_the_prior_mean(self, first_run: FirstRun) -> None:
        grid = AngleGrid.from_range(0.0, 89.0, STEP_DEG)
        prior_mean = sample_brdfs("ward", grid, 45.0, WARD_TRAINING_GRID).mean(axis=0)
        rmse = float(np.sqrt(np.mean((first_run.rho_hat - first_run.rho) ** 2)))
        rmse_prior = float(np.sqrt(np.mean((prior_mean - first_run.rho) ** 2)))
        assert rmse * IMPROVEMENT_OVER_PRIOR_MEAN < rmse_prior
        assert rmse < WIENER_RMSE_BOUND

    def test_clean_shutdown(self, first_run: FirstRun) -> None:
        # uvicorn shuts down gracefully, then re-raises the SIGTERM it caught
        assert first_run.returncode in (0, -signal.SIGTERM), first_run.log
        assert "Application shutdown complete" in first_run.log
        assert "Traceback" not in first_run.log


class TestRestart:
    def test_serves_what_was_stored(self, first_run: FirstRun) -> None:
        with (
            ServerProcess(first_run.data_dir, workers=2) as server,
            BRDFClient(server.url, retries=2) as client,
        ):
            assert client.get_rig(first_run.rig_id)["id"] == first_run.rig_id
            assert client.get_estimator(first_run.estimator_id)["method"] == "wiener"
            listed = client.list_estimators(first_run.rig_id)["items"]
            assert [item["id"] for item in listed] == [first_run.estimator_id]
            assert_array_equal(client.estimator_matrix(first_run.estimator_id), first_run.W)
            assert_array_equal(
                client.estimate(first_run.estimator_id, first_run.v), first_run.rho_hat
            )
            again = client.train_estimator(first_run.rig_id, WIENER_REQUEST)
            assert (again.id, again.created) == (first_run.estimator_id, False)
        assert server.returncode in (0, -signal.SIGTERM)


class TestServerProcess:
    def test_a_taken_port_is_replaced(self, tmp_path: Path) -> None:
        with socket.create_server(("127.0.0.1", 0)) as taken:
            server = ServerProcess(tmp_path)
            server.port = taken.getsockname()[1]
            with server, BRDFClient(server.url, retries=0) as client:
                assert server.port != taken.getsockname()[1]
                assert client.ready() == {"status": "ok"}


class TestCommandLine:
    def test_options_override_the_environment(
        self, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
    ) -> None:
        monkeypatch.setenv("BRDF_PORT", "9001")
        monkeypatch.setenv("BRDF_WORKERS", "3")
        args = build_parser().parse_args(["--port", "9002", "--data-dir", str(tmp_path)])
        settings = _settings_from(args)
        assert (settings.port, settings.workers) == (9002, 3)
        assert settings.data_dir == tmp_path

    def test_defaults_without_options_or_environment(self, monkeypatch: pytest.MonkeyPatch) -> None:
        for name in ("BRDF_HOST", "BRDF_PORT", "BRDF_DATA_DIR", "BRDF_WORKERS"):
            monkeypatch.delenv(name, raising=False)
        settings = _settings_from(build_parser().parse_args([]))
        assert (settings.host, settings.port, settings.workers) == ("127.0.0.1", 8000, 1)
        assert settings.data_dir == Path("data")

    def test_invalid_settings_exit_with_status_2(
        self, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
    ) -> None:
        monkeypatch.delenv("BRDF_PORT", raising=False)
        with pytest.raises(SystemExit) as caught:
            main(["--port", "0"])
        assert caught.value.code == 2
        assert "--port / BRDF_PORT: Input should be greater than or equal to 1 (got 0)" in (
            capsys.readouterr().err
        )

    def test_invalid_environment_names_the_variable(
        self, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
    ) -> None:
        monkeypatch.setenv("BRDF_MAX_BODY_BYTES", "lots")
        with pytest.raises(SystemExit) as caught:
            main([])
        assert caught.value.code == 2
        assert "BRDF_MAX_BODY_BYTES: Input should be a valid integer" in capsys.readouterr().err

    def test_a_malformed_key_list_is_not_echoed(
        self, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
    ) -> None:
        monkeypatch.setenv("BRDF_API_KEYS", '["s3cret-key", ')
        with pytest.raises(SystemExit) as caught:
            main([])
        assert caught.value.code == 2
        err = capsys.readouterr().err
        assert "BRDF_API_KEYS:" in err
        assert "s3cret" not in err

    def test_data_dir_that_cannot_be_created(
        self, tmp_path: Path, capsys: pytest.CaptureFixture[str]
    ) -> None:
        occupied = tmp_path / "a-file"
        occupied.write_text("not a directory")
        with pytest.raises(SystemExit) as caught:
            main(["--data-dir", str(occupied)])
        assert caught.value.code == 2
        assert f"cannot create the data directory {occupied}" in capsys.readouterr().err


class TestBlasThreads:
    def test_workers_share_the_cores(self) -> None:
        environ: dict[str, str] = {}
        share_cores(2, environ)
        cores = len(os.sched_getaffinity(0))
        assert environ == dict.fromkeys(BLAS_THREAD_VARIABLES, str(max(1, cores // 2)))

    def test_never_below_one_thread(self) -> None:
        environ: dict[str, str] = {}
        share_cores(10_000, environ)
        assert set(environ.values()) == {"1"}

    def test_one_worker_keeps_every_core(self) -> None:
        environ: dict[str, str] = {}
        share_cores(1, environ)
        assert environ == {}

    def test_an_explicit_setting_wins(self) -> None:
        environ = {"OMP_NUM_THREADS": "3"}
        share_cores(4, environ)
        assert environ == {"OMP_NUM_THREADS": "3"}
