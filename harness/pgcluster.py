"""A throwaway PostgreSQL server for the tests and the benchmarks: `PostgresCluster`.

It runs the server binaries of the machine (``initdb``, ``pg_ctl`` and ``postgres`` from
``pg_config --bindir``, or the newest ``/usr/lib/postgresql/*/bin``) on a temporary
directory, listening on a free loopback port only (no Unix socket), with trust
authentication for its one superuser ``brdf`` and durability off (``fsync``,
``synchronous_commit`` and ``full_page_writes``: a test database dies with its test run).
``initdb`` refuses to run as root, so as root every server command runs as the
unprivileged ``postgres`` account that Debian's package creates.

- `PostgresCluster()`: ``start()``, ``stop()``, ``restart()``, ``create_database(name)``
  (returns its URL), ``drop_database(name)``, ``url(database)``, ``cleanup()``; a context
  manager.
- `find_bindir()`: the directory of the server binaries, or None.
- `PostgresUnavailable`: no server binaries or account here (the tests skip on it, loudly).
"""

from __future__ import annotations

import glob
import os
import pwd
import shutil
import socket
import subprocess
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from types import TracebackType
from typing import Self

__all__ = ["PostgresCluster", "PostgresUnavailable", "find_bindir"]

SUPERUSER = "brdf"
_ACCOUNT = "postgres"


class PostgresUnavailable(RuntimeError):  # noqa: N818 - a condition, not a failure
    """No PostgreSQL server can be run on this machine."""


def find_bindir() -> Path | None:
    """Return the directory holding ``initdb``, ``pg_ctl`` and ``postgres``, or None."""
    candidates: list[str] = []
    if shutil.which("pg_config"):
        result = subprocess.run(
            ["pg_config", "--bindir"], capture_output=True, text=True, check=False
        )
        candidates.append(result.stdout.strip())
    candidates.extend(sorted(glob.glob("/usr/lib/postgresql/*/bin"), reverse=True))
    for candidate in candidates:
        path = Path(candidate)
        if candidate and all((path / tool).is_file() for tool in ("initdb", "pg_ctl", "postgres")):
            return path
    return None


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


class PostgresCluster:
    """A PostgreSQL server on a temporary directory and a free loopback port.

    Parameters
    ----------
    bindir : path, optional
        The server binaries (default `find_bindir`).
    base_dir : path, optional
        Where the temporary directory is made (default the system's temporary directory;
        it must be reachable by the ``postgres`` account when running as root).
    """

    def __init__(self, bindir: str | os.PathLike[str] | None = None, base_dir: str | None = None):
        found = Path(bindir) if bindir is not None else find_bindir()
        if found is None:
            raise PostgresUnavailable(
                "no PostgreSQL server binaries (initdb, pg_ctl, postgres) were found via "
                "pg_config --bindir or /usr/lib/postgresql/*/bin; scripts/setup-postgres "
                "installs Debian's postgresql package"
            )
        self.bindir = found
        self._user: str | None = None
        if os.geteuid() == 0:
            try:
                pwd.getpwnam(_ACCOUNT)
            except KeyError as exc:
                raise PostgresUnavailable(
                    f"running as root, and initdb refuses root, but there is no {_ACCOUNT!r} "
                    "account to run the server as (Debian's postgresql package creates it)"
                ) from exc
            self._user = _ACCOUNT
        self.root = Path(tempfile.mkdtemp(prefix="brdf-pg-", dir=base_dir))
        self.data = self.root / "data"
        self.log = self.root / "server.log"
        self.host = "127.0.0.1"
        self.port = _free_port()
        self._initialised = False
        self._dropper = ThreadPoolExecutor(1, thread_name_prefix="pg-drop")
        if self._user is not None:
            account = pwd.getpwnam(self._user)
            os.chown(self.root, account.pw_uid, account.pw_gid)

    def _run(self, *args: str, check: bool = True, timeout: float = 120.0) -> str:
        result = subprocess.run(
            [str(self.bindir / args[0]), *args[1:]],
            capture_output=True,
            text=True,
            check=False,
            timeout=timeout,
            user=self._user,
            cwd=self.root,  # the account may not be able to read the caller's directory
            env={**os.environ, "LC_ALL": "C.UTF-8", "LANG": "C.UTF-8"},
        )
        if check and result.returncode != 0:
            raise RuntimeError(
                f"{' '.join(args)} failed with status {result.returncode}:\n"
                f"{result.stdout}\n{result.stderr}\n{self.log_tail()}"
            )
        return result.stdout

    def log_tail(self, size: int = 3000) -> str:
        """The end of the server log (for failure messages)."""
        try:
            return self.log.read_text(errors="replace")[-size:]
        except OSError:
            return ""

    def url(self, database: str = "postgres") -> str:
        """The URL of ``database`` on this server."""
        return f"postgresql://{SUPERUSER}@{self.host}:{self.port}/{database}"

    def start(self) -> None:
        """Create the cluster on first use, then start the server and wait until it answers."""
        if not self._initialised:
            self._run(
                "initdb",
                "-D",
                str(self.data),
                "-U",
                SUPERUSER,
                "--auth=trust",
                "--encoding=UTF8",
                "--no-sync",
            )
            self._initialised = True
        options = " ".join(
            [
                f"-p {self.port}",
                f"-c listen_addresses={self.host}",
                "-c unix_socket_directories=''",
                "-c fsync=off",
                "-c synchronous_commit=off",
                "-c full_page_writes=off",
                "-c max_connections=200",
                "-c shared_buffers=32MB",
            ]
        )
        self._run("pg_ctl", "-D", str(self.data), "-l", str(self.log), "-o", options, "-w", "start")
        self._wait_until_answering()

    def _wait_until_answering(self, timeout_s: float = 30.0) -> None:
        import psycopg

        deadline = time.monotonic() + timeout_s
        while True:
            try:
                with psycopg.connect(self.url(), connect_timeout=2):
                    return
            except psycopg.OperationalError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)

    def stop(self, mode: str = "fast") -> None:
        """Stop the server (``fast``: roll back open transactions, disconnect clients)."""
        self._run("pg_ctl", "-D", str(self.data), "-m", mode, "-w", "stop", check=False)

    def restart(self, down_s: float = 0.0) -> None:
        """Stop the server, stay down ``down_s`` seconds, start it again on the same port."""
        self.stop()
        time.sleep(down_s)
        self.start()

    def create_database(self, name: str) -> str:
        """Create an empty database and return its URL."""
        import psycopg
        from psycopg import sql

        with psycopg.connect(self.url(), autocommit=True) as conn:
            conn.execute(sql.SQL("CREATE DATABASE {}").format(sql.Identifier(name)))
        return self.url(name)

    def drop_database(self, name: str, wait: bool = True) -> None:
        """Drop a database, disconnecting its clients first (``wait=False``: in the background)."""
        if not wait:
            self._dropper.submit(self.drop_database, name)
            return
        import psycopg
        from psycopg import sql

        with psycopg.connect(self.url(), autocommit=True) as conn:
            conn.execute(
                sql.SQL("DROP DATABASE IF EXISTS {} WITH (FORCE)").format(sql.Identifier(name))
            )

    def cleanup(self) -> None:
        """Stop the server and remove its directory."""
        self._dropper.shutdown(wait=True, cancel_futures=True)
        if self._initialised:
            self.stop("immediate")
        shutil.rmtree(self.root, ignore_errors=True)

    def __enter__(self) -> Self:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.cleanup()

    def __repr__(self) -> str:
        return f"PostgresCluster({self.url()!r}, bindir={str(self.bindir)!r})"
