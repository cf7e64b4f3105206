"""A real server process for tests and benchmarks, and the patent's rig over HTTP.

Offers:

- `ServerProcess`: a real server subprocess (``python -m service``) on a free loopback
  port (a context manager), used by the tests that drive the real process and by the
  benchmarks in ``benchmarks/``.
- `free_port`: a free TCP port on loopback.
- `patent_rig`, `ward_training_grid`: the quickstart's rig and training set (the
  patent's experiment as `models.simulation.SimulationConfig` defines it).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Self

import httpx

from models.simulation import SimulationConfig

__all__ = [
    "ServerProcess",
    "free_port",
    "patent_rig",
    "ward_training_grid",
]

_ENV_PREFIX = "BRDF_"
_NPY_HEADER_BYTES = 65_536  # more than any .npy header the service writes


def ward_training_grid() -> dict[str, list[float]]:
    """The Ward parameter lists of the training set (`models.simulation.SimulationConfig`).

    Returns
    -------
    dict of str to list of float
        ``rho_d``, ``rho_s`` and ``alpha`` lists; the training BRDFs are all combinations.
    """
    return {name: list(values) for name, values in SimulationConfig().training_parameters.items()}


def patent_rig(step_deg: float | None = None) -> dict[str, Any]:
    """The patent's rig as a v1 rig definition, from `models.simulation.SimulationConfig`.

    Parameters
    ----------
    step_deg : float, optional
        Spacing of the incidence-angle grid (the configuration's, 1 degree, by default).

    Returns
    -------
    dict
        7 source arrays (5 point sources 0.17 cm apart, 10 cm from the point, centres at
        15, 25, ..., 75 degrees), view at 45 degrees, grid over 0..89 degrees,
        sensitivity 1.
    """
    config = SimulationConfig()
    start, stop, step = config.angles_deg
    if step_deg is not None:
        step = step_deg
    return {
        "label": "patent rig",
        "view_deg": config.view_deg,
        "angles_deg": {"start": start, "stop": stop, "step": step},
        "sensitivity": config.sensitivity,
        "illuminations": [
            {
                "source_array": {
                    "centre_deg": centre,
                    "distance_cm": config.distance_cm,
                    "count": config.count,
                    "spacing_cm": config.spacing_cm,
                }
            }
            for centre in config.positions_deg
        ],
    }


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that is free on ``host`` right now (the OS picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


#: Starts of `ServerProcess` on fresh ports when the port picked was taken meanwhile.
_BIND_ATTEMPTS = 3


class _PortTakenError(RuntimeError):
    """The server could not bind the port picked for it (another process took it)."""


class ServerProcess:
    """The real service as a subprocess (``python -m service``) on a loopback port.

    Parameters
    ----------
    data_dir : path
        The data directory to serve.
    workers : int
        Worker processes.
    env : mapping, optional
        Extra environment variables (``BRDF_*`` of the caller's environment are removed
        first, so the server runs on its defaults plus these).
    log : file, optional
        Where the server's output goes (default: discarded).
    ready_timeout_s : float
        Bound on the wait for ``/v1/ready`` (generous: a loaded 2-core machine takes over 30 s
        to start a worker; the bound only ends a server that never comes up).
    stop_timeout_s : float
        Bound on the wait for the exit after SIGTERM (then SIGKILL).
    log_level : str
        uvicorn's log level (``--log-level``).
    cwd : path, optional
        The server's working directory (default: the caller's). ``python -m service``
        imports from it before ``PYTHONPATH``: the directory of another checkout serves
        that checkout's code.

    Notes
    -----
    Entering starts the process and waits until ``/v1/ready`` answers 200; leaving sends
    SIGTERM and waits for the exit (killing it after ``stop_timeout_s``).
    """

    def __init__(
        self,
        data_dir: str | os.PathLike[str],
        workers: int = 1,
        env: Mapping[str, str] | None = None,
        log: IO[bytes] | None = None,
        ready_timeout_s: float = 180.0,
        stop_timeout_s: float = 15.0,
        log_level: str = "warning",
        cwd: str | os.PathLike[str] | None = None,
    ) -> None:
        self.data_dir = Path(data_dir)
        self.workers = workers
        self.host = "127.0.0.1"
        self.port = free_port(self.host)
        self.ready_timeout_s = ready_timeout_s
        self.stop_timeout_s = stop_timeout_s
        self._env = {
            key: value for key, value in os.environ.items() if not key.startswith(_ENV_PREFIX)
        }
        self._env.update(env or {})
        self._log = log
        self._output: IO[bytes] | None = None
        self.log_level = log_level
        self.cwd = cwd
        self.process: subprocess.Popen[bytes] | None = None
        self.returncode: int | None = None

    @property
    def url(self) -> str:
        """Root URL of the server."""
        return f"http://{self.host}:{self.port}"

    @property
    def command(self) -> list[str]:
        """The command line that starts the server."""
        return [
            sys.executable,
            "-m",
            "service",
            "--host",
            self.host,
            "--port",
            str(self.port),
            "--data-dir",
            str(self.data_dir),
            "--workers",
            str(self.workers),
            "--log-level",
            self.log_level,
        ]

    def start(self) -> None:
        """Start the process and wait until it is ready (bounded).

        The port is picked free, closed, then bound by the server: another process may
        take it in between. When the server exits because its port is in use, it is
        started again on a new port (at most `_BIND_ATTEMPTS` times in all).
        """
        for attempt in range(1, _BIND_ATTEMPTS + 1):
            try:
                self._start_once()
                return
            except _PortTakenError:
                if attempt == _BIND_ATTEMPTS:
                    raise
                self.port = free_port(self.host)

    def _start_once(self) -> None:
        # without a log of the caller's, keep the output in a temporary file (a pipe would
        # fill up and block the server) to show it if the server dies on start
        output = self._log if self._log is not None else tempfile.TemporaryFile()  # noqa: SIM115
        self._output = output
        self.process = subprocess.Popen(
            self.command, env=self._env, stdout=output, stderr=subprocess.STDOUT, cwd=self.cwd
        )
        deadline = time.monotonic() + self.ready_timeout_s
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                tail = self._output_tail()
                self._close_output()
                taken = "address already in use" in tail.lower()
                raise (_PortTakenError if taken else RuntimeError)(
                    f"the server exited with status {self.process.returncode} before it "
                    f"was ready: {' '.join(self.command)}\n{tail}"
                )
            try:
                if httpx.get(f"{self.url}/v1/ready", timeout=1.0).status_code == 200:
                    return
            except httpx.TransportError:
                pass  # not listening yet
            time.sleep(0.05)
        self.stop()
        raise TimeoutError(f"the server was not ready within {self.ready_timeout_s} s")

    def _output_tail(self, size: int = 4000) -> str:
        """The end of the server's output, when it went to a file that can be read."""
        try:
            self._output.flush()
            self._output.seek(0, os.SEEK_END)
            end = self._output.tell()
            self._output.seek(max(0, end - size))
            return self._output.read().decode(errors="replace")
        except (OSError, ValueError, AttributeError):
            return "(the server's output is not readable here)"

    def stop(self) -> int:
        """Send SIGTERM, wait for the exit (bounded), return the exit status.

        After a graceful shutdown uvicorn re-raises the SIGTERM it caught, so a clean stop
        gives ``-SIGTERM`` (``0`` if the process had already exited by itself).
        """
        if self.process is None:
            raise RuntimeError("the server was not started")
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(self.stop_timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(self.stop_timeout_s)
        self.returncode = self.process.returncode
        self._close_output()
        return self.returncode

    def _close_output(self) -> None:
        if self._log is None and self._output is not None:
            self._output.close()

    def __enter__(self) -> Self:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if self.process is not None and self.returncode is None:
            self.stop()
