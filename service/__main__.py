"""Command line entry of the service: ``python -m service`` (console script ``brdf-service``).

Starts uvicorn on the application factory `service.app.get_app`. Every option defaults to
the `service.settings.Settings` value, which itself comes from the ``BRDF_*`` environment
(``BRDF_HOST``, ``BRDF_PORT``, ``BRDF_DATA_DIR``, ``BRDF_WORKERS``, ...); an option given
on the command line wins over the environment. Without ``--data-dir`` (and without
``BRDF_DATA_DIR``) the data lives in ``./data``; ``--database-url`` (``BRDF_DATABASE_URL``)
puts it in a PostgreSQL database instead, shared by every replica that names it. Invalid
settings, from an option or from the environment, end the command with status 2 and one
line per problem naming the option and the variable.

Secure by default: on an address other than loopback (``--host 0.0.0.0``, as in the
Docker image) without API keys, every write would be open to anyone who reaches it; the
command refuses to start then (status 2, one line) unless ``BRDF_ALLOW_OPEN_WRITES=1``
says that is intended.

With several workers, each worker's BLAS thread pool gets an equal share of the usable
cores (``OPENBLAS_NUM_THREADS``, ``OMP_NUM_THREADS`` and ``MKL_NUM_THREADS`` set to
cores // workers, at least 1) unless one of those variables is already set: otherwise
every process starts one BLAS thread per core, and N workers oversubscribe the cores N
times during training and large estimations. One worker keeps every core.

Offers:

- `build_parser`: the argument parser.
- `main`: parse the arguments, validate the settings and run the server.
- `share_cores`, `BLAS_THREAD_VARIABLES`: the BLAS thread share of each worker.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import MutableMapping, Sequence
from pathlib import Path

import uvicorn
from pydantic import SecretStr, ValidationError

from service.auth import OpenWritesError, check_open_writes
from service.http_protocol import HTTP_PROTOCOL
from service.settings import Settings

__all__ = ["BLAS_THREAD_VARIABLES", "build_parser", "main", "share_cores"]

#: Import string of the application factory: uvicorn imports it in each worker process.
APP_FACTORY = "service.app:get_app"

#: Command line options and the settings field (and ``BRDF_*`` variable) each one sets.
_OPTION_FIELDS = {
    "host": "host",
    "port": "port",
    "data_dir": "data_dir",
    "database_url": "database_url",
    "workers": "workers",
}

#: Bound on the wait for in-flight requests after SIGTERM, seconds.
_GRACEFUL_SHUTDOWN_S = 20

_LOG_LEVELS = ("critical", "error", "warning", "info", "debug", "trace")

#: Thread-pool sizes of the BLAS builds NumPy and SciPy may link (OpenBLAS, OpenMP, MKL).
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``python -m service``.

    Returns
    -------
    argparse.ArgumentParser
        Options left out are ``None`` so that the settings (and the environment) decide.
    """
    parser = argparse.ArgumentParser(
        prog="brdf-service",
        description=(
            "Run the BRDF estimation HTTP service. Options default to the BRDF_* "
            "environment variables, then to the built-in settings."
        ),
    )
    parser.add_argument("--host", help="interface to bind (BRDF_HOST; default 127.0.0.1)")
    parser.add_argument("--port", type=int, help="TCP port to listen on (BRDF_PORT; default 8000)")
    parser.add_argument(
        "--data-dir",
        type=Path,
        help="directory holding the SQLite store (BRDF_DATA_DIR; default ./data)",
    )
    parser.add_argument(
        "--database-url",
        help=(
            "PostgreSQL database shared by several replicas, postgresql://user:password@"
            "host:port/db (BRDF_DATABASE_URL; wins over --data-dir). Prefer the variable "
            "for a URL with a password: a command line is visible to every local user"
        ),
    )
    parser.add_argument(
        "--workers",
        type=int,
        help="number of worker processes (BRDF_WORKERS; default 1)",
    )
    parser.add_argument(
        "--log-level",
        choices=_LOG_LEVELS,
        default="info",
        help="uvicorn log level (default info)",
    )
    return parser


def _settings_from(args: argparse.Namespace) -> Settings:
    """Build the settings: the environment, overridden by the options that were given."""
    overrides = {
        field: getattr(args, option)
        for option, field in _OPTION_FIELDS.items()
        if getattr(args, option) is not None
    }
    return Settings(**overrides)


def _is_secret(field: str) -> bool:
    info = Settings.model_fields.get(field)
    return info is not None and "SecretStr" in str(info.annotation)


def _describe(error: ValidationError) -> str:
    """One line per invalid setting, naming its option (if any) and its variable."""
    options = {field: f"--{name.replace('_', '-')} / " for name, field in _OPTION_FIELDS.items()}
    lines = []
    for problem in error.errors():
        field = str(problem["loc"][0]) if problem["loc"] else "settings"
        where = f"{options.get(field, '')}BRDF_{field.upper()}"
        # never echo what was given for a secret (a malformed BRDF_API_KEYS holds keys)
        got = "" if _is_secret(field) else f" (got {problem.get('input')!r})"
        lines.append(f"{where}: {problem['msg']}{got}")
    return "\n".join(lines)


def _usable_cores() -> int:
    """Cores this process may run on (its CPU affinity where the platform tells it)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def share_cores(workers: int, environ: MutableMapping[str, str] = os.environ) -> None:
    """Size each worker's BLAS thread pool to its share of the cores (see the module doc).

    Parameters
    ----------
    workers : int
        Number of worker processes.
    environ : mutable mapping of str to str
        The environment the workers inherit (``os.environ``); changed in place.
    """
    if workers <= 1 or any(name in environ for name in BLAS_THREAD_VARIABLES):
        return
    threads = str(max(1, _usable_cores() // workers))
    for name in BLAS_THREAD_VARIABLES:
        environ[name] = threads


def _export(settings: Settings) -> None:
    """Put the effective settings into the environment that the worker processes inherit.

    uvicorn builds the application in each worker from the factory, which reads the
    settings from ``BRDF_*``; exporting them makes every worker see the command line.
    """
    for field in _OPTION_FIELDS.values():
        value = getattr(settings, field)
        if value is None:
            continue
        if field == "data_dir":
            value = Path(value).resolve()
        if isinstance(value, SecretStr):
            value = value.get_secret_value()
        os.environ[f"BRDF_{field.upper()}"] = str(value)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the service until it is stopped (SIGINT or SIGTERM).

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments without the program name; ``sys.argv[1:]`` when omitted.

    Returns
    -------
    int
        The exit status: 0 after a clean shutdown, 2 for invalid settings.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        settings = _settings_from(args)
    except ValidationError as error:
        parser.error(f"invalid settings:\n{_describe(error)}")
    try:
        check_open_writes(settings)
    except OpenWritesError as error:
        parser.exit(2, f"{parser.prog}: error: {error}\n")
    try:
        if settings.database_url is None:
            Path(settings.data_dir).mkdir(parents=True, exist_ok=True)
    except OSError as error:
        parser.error(f"cannot create the data directory {settings.data_dir}: {error.strerror}")
    _export(settings)
    # before uvicorn spawns the workers, which import NumPy with this environment
    share_cores(settings.workers)
    uvicorn.run(
        APP_FACTORY,
        factory=True,
        host=settings.host,
        port=settings.port,
        workers=settings.workers,
        log_level=args.log_level,
        # the application logs one JSON line per request (service.observability)
        access_log=False,
        timeout_graceful_shutdown=_GRACEFUL_SHUTDOWN_S,
        # over-long URLs and headers, and requests the parser refuses, answer problems
        http=HTTP_PROTOCOL,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
