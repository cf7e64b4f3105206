"""``brdf-ingest --dask``: the batch ingest of a folder of objects on a Dask cluster.

The same run as `brdf_client.ingest.ingest` (same folders, same outputs, same resume,
same summary and exit status), but the estimation happens on Dask workers instead of in
the service:

1. the estimator and its rig are fetched once from the service, by id, through the
   client (`fetch_context`: metadata, ``W`` and ``b``, the rig's system matrix and
   sensitivities) and broadcast to every worker (``Client.scatter(broadcast=True)``);
2. every object not done yet becomes one task: the worker opens the object's frames in
   the shared folder, runs the service's own image pipeline on them in its process
   (`service.images.service.estimate_images`, so the bytes equal the HTTP path's) and
   writes the result atomically (`brdf_client.ingest.write_atomically`);
3. the results are collected as they complete, with the progress bar of the HTTP path.

Dask reschedules the tasks of a worker that dies on another worker (up to the
scheduler's ``allowed-failures``); a task that still fails is reported for its object.
Workers must see ``ROOT`` (and ``--output``) under the same path as the client, and have
this distribution installed (``pip install 'brdf-estimation[dask]'``).

Linear estimators only: a model-fit estimator's fitted family is not exported by the HTTP
API, so those run through the service (``brdf-ingest`` without ``--dask``).

Offers:

- `ingest_on_dask(root, client, estimator_id, scheduler, ...)`: the run.
- `fetch_context(client, estimator_id)`: the estimator and rig as an `ImageContext`.
- `connect(scheduler)`: a ``distributed.Client`` for ``tcp://...`` or ``local:N``.
- `DaskIngestError`: the run cannot start (bad scheduler, model-fit estimator, ...).
- `main(args, client)`: ``brdf-ingest --dask`` (registered as the ``dask`` runner of the
  entry-point group ``brdf_client.ingest_runners`` in ``pyproject.toml``, so the client's
  distribution never imports this module by name).
"""

from __future__ import annotations

import argparse
import contextlib
import http
import io
import logging
import re
import sys
import uuid
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

from brdf_client.client import BRDFClient, ClientError
from brdf_client.ingest import IngestSummary, ObjectFolder, plan, progress_bar, write_atomically
from service.images.decode import FrameSource, ImageError
from service.images.service import ImageContext, Uploads, estimate_images

__all__ = ["DaskIngestError", "connect", "fetch_context", "ingest_on_dask"]

_LOCAL = re.compile(r"^local(?::(\d+))?$")
#: Submissions of one object before its loss (with its worker) is reported as a failure.
_ATTEMPTS = 3
logger = logging.getLogger("service.dask_ingest")


def _lost_errors() -> tuple[type[BaseException], ...]:
    from concurrent.futures import CancelledError

    from distributed.scheduler import KilledWorker

    return (CancelledError, KilledWorker)


class DaskIngestError(RuntimeError):
    """A Dask ingest that cannot start (its message says why and what was expected)."""


def fetch_context(client: BRDFClient, estimator_id: str) -> ImageContext:
    """Fetch what the image pipeline needs of an estimator and its rig, from the service.

    Parameters
    ----------
    client : BRDFClient
        The service's client.
    estimator_id : str
        A linear estimator.

    Returns
    -------
    ImageContext
        The linear estimator of ``W`` (n, m), ``b`` (n,) and the grid, with the rig's
        ``H`` (m, n) and sensitivities, as the service holds them (float64, bit-exact).

    Raises
    ------
    DaskIngestError
        If the estimator does not exist or has no linear matrix (a model fit).
    """
    try:
        estimator = client.get_estimator(estimator_id)
    except ClientError as exc:
        raise DaskIngestError(
            f"estimator {estimator_id!r} cannot be fetched: {exc.status} {exc.detail}"
        ) from exc
    try:
        matrix = client.estimator_matrix_json(estimator_id)
    except ClientError as exc:  # 409: a model fit has no matrix W
        raise DaskIngestError(
            f"estimator {estimator_id!r} ({estimator.get('method')}) has no linear matrix, and "
            f"--dask runs linear estimators only ({exc.detail}); ingest it without --dask"
        ) from exc
    rig = client.get_rig(estimator["rig_id"])
    H = client.system_matrix(estimator["rig_id"])
    channels = rig.get("channel_sensitivity")
    # the linear estimator W v + b on its grid (`ImageContext`'s form of a bare linear map)
    return ImageContext(
        estimator_id,
        np.asarray(matrix["W"], dtype=np.float64),
        np.asarray(matrix["b"], dtype=np.float64),
        np.asarray(matrix["angles_deg"], dtype=np.float64),
        H=np.asarray(H, dtype=np.float64),
        sensitivity=float(rig["sensitivity"]),
        channel_sensitivity=tuple(float(g) for g in channels) if channels else None,
    )


def connect(scheduler: str) -> Any:
    """Return a ``distributed.Client`` for ``tcp://host:port`` (or ``local[:N]``).

    ``local:N`` starts a local cluster of N worker processes, one thread each (the
    estimation is a BLAS product per tile: processes, not threads, scale it); it is
    closed with the client.

    Raises
    ------
    DaskIngestError
        For a scheduler address of another form, or one that does not answer.
    """
    from distributed import Client, LocalCluster

    local = _LOCAL.match(scheduler.strip())
    if local is not None:
        workers = int(local.group(1) or 2)
        if workers < 1:
            raise DaskIngestError(f"--dask {scheduler}: expected local:N with N >= 1")
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            host="127.0.0.1",
        )
        client = Client(cluster)
        client._brdf_owned_cluster = cluster  # closed with the client (see _closing)
        return client
    if not re.match(r"^(tcp|tls|inproc|ucx)://", scheduler):
        raise DaskIngestError(
            f"--dask {scheduler!r}: expected a scheduler address such as tcp://host:8786, or "
            "local:N for N local worker processes"
        )
    try:
        return Client(scheduler, timeout=30)
    except OSError as exc:
        raise DaskIngestError(f"the Dask scheduler {scheduler} does not answer: {exc}") from exc


@contextlib.contextmanager
def _closing(client: Any) -> Iterator[Any]:
    try:
        yield client
    finally:
        cluster = getattr(client, "_brdf_owned_cluster", None)
        client.close()
        if cluster is not None:
            cluster.close()


def _seekable(stack: contextlib.ExitStack, path: Path) -> IO[bytes]:
    """The file opened for reading; read into memory when it cannot seek (a pipe)."""
    file = stack.enter_context(path.open("rb"))
    return file if file.seekable() else io.BytesIO(file.read())


def _estimate_object(
    context: ImageContext,
    folder: ObjectFolder,
    destination: Path,
    output_format: str,
    angles_deg: Sequence[float] | None,
    white_reflectance: float | None,
) -> str:
    """One task: the object's frames from the shared folder to its output file.

    Returns ``""`` when done, else the reason it failed (as the HTTP path reports it).
    """
    with contextlib.ExitStack() as stack:

        def sources(role: str, paths: Sequence[Path]) -> list[FrameSource]:
            return [
                FrameSource(f"{role}[{i + 1}] ({path.name!r})", _seekable(stack, path))
                for i, path in enumerate(paths)
            ]

        try:
            uploads = Uploads(
                images=sources("images", folder.images),
                dark=sources("dark", folder.dark),
                white=sources("white", folder.white),
            )
            result = estimate_images(
                context,
                uploads,
                output_format=output_format,
                angles_deg=angles_deg,
                white_reflectance=1.0 if white_reflectance is None else white_reflectance,
            )
            content = b"".join(result.chunks)
        except ImageError as exc:
            status = int(getattr(exc, "status", 422))
            return f"{status} {http.HTTPStatus(status).phrase}: {exc}"
        except OSError as exc:
            return f"{type(exc).__name__}: {exc}"
    write_atomically(destination, content)
    return ""


def ingest_on_dask(
    root: Path,
    client: BRDFClient,
    estimator_id: str,
    scheduler: str,
    *,
    output_dir: Path | None = None,
    output_format: str = "npy",
    angles_deg: Sequence[float] | None = None,
    white_reflectance: float | None = None,
    force: bool = False,
    progress: bool = True,
) -> IngestSummary:
    """Estimate every object under ``root`` that is not done yet, on a Dask cluster.

    Parameters
    ----------
    root : Path
        One subfolder per object (the same path on every worker).
    client : BRDFClient
        The service's client: the estimator is fetched through it, once.
    estimator_id : str
        A linear estimator.
    scheduler : str
        ``tcp://host:port`` of a running scheduler, or ``local:N``.
    output_dir, output_format, angles_deg, white_reflectance, force, progress
        As for `brdf_client.ingest.ingest`.

    Returns
    -------
    IngestSummary
        Done, skipped and failed objects, as the HTTP path reports them.

    Raises
    ------
    DaskIngestError
        If the scheduler or the estimator cannot be used.
    """
    summary, pending = plan(root, estimator_id, output_dir, output_format, force)
    if not pending:
        return summary
    context = fetch_context(client, estimator_id)
    from distributed import as_completed

    _LOST = _lost_errors()

    with _closing(connect(scheduler)) as dask:
        shared = [dask.scatter(context, broadcast=True, hash=False)]
        run = uuid.uuid4().hex[:12]
        attempts: dict[str, int] = {}

        def submit(folder: ObjectFolder, destination: Path) -> Any:
            attempts[folder.name] = attempts.get(folder.name, 0) + 1
            return dask.submit(
                _estimate_object,
                shared[0],
                folder,
                destination,
                output_format,
                angles_deg,
                white_reflectance,
                key=f"brdf-ingest-{folder.name}-{run}-{attempts[folder.name]}",
                pure=False,
            )

        futures = {
            submit(folder, destination): (folder, destination) for folder, destination in pending
        }
        bar = progress_bar(len(futures), progress)
        completed = as_completed(list(futures))
        for future in completed:
            folder, destination = futures.pop(future)
            try:
                problem = future.result()
            except _LOST as exc:
                # its worker died and the scheduler gave the task (or the broadcast
                # estimator it needs) up: submit it again, with the estimator again
                if attempts[folder.name] < _ATTEMPTS:
                    logger.warning(
                        "object %s lost with its worker (%s); retrying", folder.name, exc
                    )
                    shared[0] = dask.scatter(context, broadcast=True, hash=False)
                    retry = submit(folder, destination)
                    futures[retry] = (folder, destination)
                    completed.add(retry)
                    continue
                problem = f"{type(exc).__name__}: {exc}"
            except Exception as exc:  # the task itself failed (e.g. its workers kept dying)
                problem = f"{type(exc).__name__}: {exc}"
            if problem:
                summary.failed[folder.name] = problem
            else:
                summary.done.append(folder.name)
                summary.outputs[folder.name] = destination
            bar.update(1)
        bar.close()
    summary.done.sort()
    summary.skipped.sort()
    return summary


def main(args: argparse.Namespace, client: BRDFClient) -> int:
    """``brdf-ingest --dask``: run the parsed command line on Dask; returns the exit status.

    Parameters
    ----------
    args : argparse.Namespace
        ``brdf-ingest``'s parsed arguments (``root``, ``estimator``, ``dask``, ``output``,
        ``format``, ``angles``, ``white_reflectance``, ``force``, ``quiet``).
    client : BRDFClient
        The service's client the command opened.

    Returns
    -------
    int
        0 when every object was done or skipped, 1 when one failed, 2 when the run could
        not start (printed on stderr).
    """
    try:
        summary = ingest_on_dask(
            args.root,
            client,
            args.estimator,
            args.dask,
            output_dir=args.output,
            output_format=args.format,
            angles_deg=args.angles,
            white_reflectance=args.white_reflectance,
            force=args.force,
            progress=not args.quiet,
        )
    except DaskIngestError as exc:
        print(f"brdf-ingest: {exc}", file=sys.stderr)
        return 2
    print(summary.format())
    return 1 if summary.failed else 0
