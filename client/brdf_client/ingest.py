"""``brdf-ingest``: estimate BRDF maps for a folder of photographed objects.

An archive pipeline's folder holds one subfolder per object::

    ROOT/
      vase-0017/
        vase_01.tif  vase_02.tif  ...  vase_07.tif   images; the last number in the
                                                     name is the illumination index
        dark.tif                                     optional: one dark frame, or
                                                     dark_01.tif .. dark_07.tif
        white_01.tif .. white_07.tif                 optional white-target frames

Every object is uploaded through `brdf_client.client.BRDFClient` to ``POST
/v1/estimators/{id}/estimate/images`` and its result written beside its images (or into
``--output``) as ``brdf-<estimator>.<ext>`` (``coefficients-<estimator>.npz`` for
``--format coefficients``, ``parameters-<estimator>.npz`` for ``--format parameters``
with a model-fit estimator; ``<estimator>`` is the first 12 characters of its id).
With ``--store`` every object is stored on the service instead (``POST /v1/objects``,
labelled with its folder's name) and its metadata, with the object's id, written as
``object-<estimator>.json``. Outputs are written to a temporary file in the same folder
and moved into place with `os.replace`, so a file under the final name is always
complete; a rerun therefore skips every object whose output exists (``--force`` redoes
them). Uploads run ``--parallel`` at a time; the client retries connection failures and
503s ``--retries`` times with
backoff. A progress bar shows the objects, and a summary at the end lists those done,
skipped and failed (with the reason) and the server's warnings about each (e.g. BRDFs far
above the physical range of a folder without white frames), which are also printed as
they arrive. The exit status is 1 when any object failed.

The estimator is looked up once before any upload: a prefix of its id (the 12 characters
of the output file names) is resolved to the one stored estimator it starts, and an id
that names none (or a prefix that names several) stops the run at once (exit status 2).
The service's URL is ``--url``, else ``$BRDF_URL``, else ``$BRDF`` (the README's
quickstart variable), else http://127.0.0.1:8000.

``--dask tcp://scheduler:8786`` (or ``--dask local:N``) runs the same per-object work on a
Dask cluster instead of through the service (the runner the server's distribution
registers under the entry-point group `RUNNERS_GROUP`, with its ``dask`` extra): the
estimator is fetched once from ``--url`` and broadcast, the workers read the frames from
the shared folder and write the outputs the same way; resume, summary and exit status are
the same.

Offers:

- `ObjectFolder`, `find_objects(root)`: the objects and their image, dark and white files
  (illumination indices checked to be unambiguous: 1..m or 0..m-1, each once).
- `IngestSummary`, `ingest(...)`: run it (the command's work, usable from Python).
- `resolve_estimator(client, id_or_prefix)`, `EstimatorLookupError`: the full id of the
  estimator a run uses, or a clear refusal.
- `default_url()`: the service URL from the environment.
- `plan(...)`: the objects a run has to do and those it skips or fails at once (shared
  by both ways of running); `progress_bar`, `write_atomically`: shared by both too.
- `main(argv)`: the command line.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
from collections.abc import Sequence
from concurrent.futures import CancelledError, ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

from brdf_client.client import BRDFClient, ClientError, ServiceUnreachableError
from brdf_client.wire import ESTIMATE_FORMATS, IMAGE_MEDIA_TYPES

__all__ = [
    "IMAGE_SUFFIXES",
    "EstimatorLookupError",
    "IngestSummary",
    "ObjectFolder",
    "default_url",
    "find_objects",
    "ingest",
    "main",
    "output_name",
    "plan",
    "progress_bar",
    "resolve_estimator",
    "write_atomically",
]

IMAGE_SUFFIXES = frozenset(IMAGE_MEDIA_TYPES)
_OUTPUT_PREFIXES = ("brdf-", "coefficients-", "parameters-")
_INDEX = re.compile(r"(\d+)(?!.*\d)")  # the last run of digits in a file stem


#: Where the service is when neither --url nor the environment says.
DEFAULT_URL = "http://127.0.0.1:8000"
#: The environment variables of the service's URL, in order: this command's own, then the
#: README quickstart's shell variable.
URL_VARIABLES = ("BRDF_URL", "BRDF")
#: The length of a full estimator id (SHA-256 hex).
_FULL_ID = 64


class LayoutError(ValueError):
    """An object folder whose files do not name their illuminations unambiguously."""


class EstimatorLookupError(LookupError):
    """The estimator of a run does not exist, or a prefix of its id is ambiguous."""


def default_url() -> str:
    """The service URL: ``$BRDF_URL``, else ``$BRDF``, else `DEFAULT_URL`."""
    for name in URL_VARIABLES:
        if os.environ.get(name):
            return os.environ[name]
    return DEFAULT_URL


def resolve_estimator(client: BRDFClient, estimator_id: str) -> str:
    """The full id of the estimator a run uses.

    Parameters
    ----------
    client : BRDFClient
    estimator_id : str
        A full id, or a prefix of one (the 12 characters in output file names).

    Returns
    -------
    str
        The full id.

    Raises
    ------
    EstimatorLookupError
        No stored estimator has that id (or starts with that prefix), or several do.
    """
    try:
        return str(client.get_estimator(estimator_id)["id"])
    except ClientError as exc:
        if exc.status != 404:
            raise
    if len(estimator_id) >= _FULL_ID or not re.fullmatch(r"[0-9a-f]+", estimator_id):
        raise EstimatorLookupError(f"estimator {estimator_id} does not exist on {client.base_url}")
    matches = sorted(
        estimator["id"]
        for rig in _pages(client.list_rigs)
        for estimator in _pages(partial(client.list_estimators, rig["id"]))
        if estimator["id"].startswith(estimator_id)
    )
    if not matches:
        raise EstimatorLookupError(
            f"no estimator id starts with {estimator_id} on {client.base_url}"
        )
    if len(matches) > 1:
        raise EstimatorLookupError(
            f"{len(matches)} estimator ids start with {estimator_id}: "
            f"{', '.join(matches)}; give more characters"
        )
    return matches[0]


def _pages(list_page: Any) -> Any:
    """Every item of a paged list (``list_page(limit=, offset=)`` gives one page)."""
    offset = 0
    while True:
        page = list_page(limit=None, offset=offset)
        yield from page["items"]
        offset += len(page["items"])
        if not page["items"] or offset >= page["total"]:
            return


@dataclass(frozen=True)
class ObjectFolder:
    """One object's files.

    Attributes
    ----------
    name : str
        The subfolder's name.
    path : Path
        The subfolder.
    images : tuple of Path
        In illumination order.
    dark : tuple of Path
        None, one, or one per illumination (in order).
    white : tuple of Path
        None, or one per illumination (in order).
    problem : str or None
        Why the folder cannot be uploaded (then the lists may be empty).
    """

    name: str
    path: Path
    images: tuple[Path, ...] = ()
    dark: tuple[Path, ...] = ()
    white: tuple[Path, ...] = ()
    problem: str | None = None


@dataclass
class IngestSummary:
    """What a run did.

    Attributes
    ----------
    done : list of str
        Objects estimated and written in this run.
    skipped : list of str
        Objects whose output already existed.
    failed : dict of str to str
        Objects that failed, with the reason.
    outputs : dict of str to Path
        The output file of every done or skipped object.
    warnings : dict of str to list of str
        The server's warnings about the objects done in this run, by object.
    """

    done: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    outputs: dict[str, Path] = field(default_factory=dict)
    warnings: dict[str, list[str]] = field(default_factory=dict)

    def format(self) -> str:
        """A human-readable summary."""
        lines = [
            f"objects done: {len(self.done)}, skipped (already done): {len(self.skipped)}, "
            f"failed: {len(self.failed)}, with warnings: {len(self.warnings)}"
        ]
        lines += [f"  FAILED {name}: {reason}" for name, reason in sorted(self.failed.items())]
        lines += [
            f"  WARNING {name}: {warning}"
            for name, warnings in sorted(self.warnings.items())
            for warning in warnings
        ]
        return "\n".join(lines)


class _Counter:
    """A plain progress line on stderr, for machines without tqdm."""

    def __init__(self, total: int, enabled: bool) -> None:
        self._total, self._done, self._enabled = total, 0, enabled and total > 0

    def update(self, count: int) -> None:
        self._done += count
        if self._enabled:
            print(f"\robjects: {self._done}/{self._total}", end="", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self._enabled:
            print(file=sys.stderr)


def progress_bar(total: int, enabled: bool) -> Any:
    """tqdm's bar over the objects when tqdm is installed (extra ``progress``), else a count."""
    try:
        from tqdm import tqdm
    except ImportError:
        return _Counter(total, enabled)
    return tqdm(total=total, unit="object", disable=not enabled, file=sys.stderr)


def output_name(estimator_id: str, output_format: str) -> str:
    """The file name of an object's result, e.g. ``brdf-3fa9c21b0a1e.npy``."""
    prefix = f"{output_format}-" if output_format in ("coefficients", "parameters") else "brdf-"
    return f"{prefix}{estimator_id[:12]}{ESTIMATE_FORMATS[output_format]}"


def _ordered(paths: list[Path], role: str, allow_single: bool) -> tuple[Path, ...]:
    """Order files by the last number in their names; refuse gaps and duplicates."""
    if not paths:
        return ()
    if allow_single and len(paths) == 1:
        return (paths[0],)
    indexed: dict[int, Path] = {}
    for path in paths:
        match = _INDEX.search(path.stem)
        if match is None:
            raise LayoutError(
                f"{role} file {path.name} has no illumination number in its name; expected "
                "names like obj_01.tif"
            )
        index = int(match.group(1))
        if index in indexed:
            raise LayoutError(
                f"{role} files {indexed[index].name} and {path.name} both have illumination "
                f"number {index}"
            )
        indexed[index] = path
    first = min(indexed)
    expected = list(range(first, first + len(indexed)))
    if first not in (0, 1) or sorted(indexed) != expected:
        raise LayoutError(
            f"{role} files are numbered {sorted(indexed)}; expected consecutive illumination "
            f"numbers from 1 (or 0), one file each"
        )
    return tuple(indexed[i] for i in expected)


def _scan(path: Path) -> ObjectFolder:
    images: list[Path] = []
    dark: list[Path] = []
    white: list[Path] = []
    for entry in sorted(path.iterdir()):
        name = entry.name.lower()
        if (
            not entry.is_file()
            or name.startswith(".")
            or entry.suffix.lower() not in IMAGE_SUFFIXES
            or name.startswith(_OUTPUT_PREFIXES)
        ):
            continue
        if name.startswith("dark"):
            dark.append(entry)
        elif name.startswith(("white", "flat")):
            white.append(entry)
        else:
            images.append(entry)
    try:
        if not images:
            raise LayoutError("no image files (.tif, .tiff, .png, .npy) in the folder")
        return ObjectFolder(
            name=path.name,
            path=path,
            images=_ordered(images, "image", allow_single=True),
            dark=_ordered(dark, "dark", allow_single=True),
            white=_ordered(white, "white", allow_single=True),
        )
    except LayoutError as exc:
        return ObjectFolder(name=path.name, path=path, problem=str(exc))


def find_objects(root: Path) -> list[ObjectFolder]:
    """The object subfolders of ``root`` (sorted by name; hidden folders ignored).

    Parameters
    ----------
    root : Path
        The folder with one subfolder per object.

    Returns
    -------
    list of ObjectFolder
        Each with its files in illumination order, or with a `problem`.
    """
    return [
        _scan(entry)
        for entry in sorted(Path(root).iterdir())
        if entry.is_dir() and not entry.name.startswith(".")
    ]


def write_atomically(destination: Path, content: bytes) -> None:
    """Write ``content`` under ``destination`` so that the name only ever holds all of it."""
    destination.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(
        prefix=f".{destination.name}.", suffix=".partial", dir=destination.parent
    )
    try:
        with os.fdopen(handle, "wb") as file:
            file.write(content)
            file.flush()
            os.fsync(file.fileno())
        os.replace(temporary, destination)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def _store(
    client: BRDFClient,
    estimator_id: str,
    folder: ObjectFolder,
    destination: Path,
    white_reflectance: float | None,
) -> list[str]:
    stored = client.create_object(
        estimator_id,
        list(folder.images),
        dark=list(folder.dark) or None,
        white=list(folder.white) or None,
        label=folder.name,
        white_reflectance=white_reflectance,
    )
    write_atomically(destination, json.dumps(stored.body, indent=1).encode() + b"\n")
    return [str(warning) for warning in stored.body.get("warnings") or ()]


def _process(
    client: BRDFClient,
    estimator_id: str,
    folder: ObjectFolder,
    destination: Path,
    output_format: str,
    angles_deg: Sequence[float] | None,
    white_reflectance: float | None,
) -> list[str]:
    result = client.estimate_images(
        estimator_id,
        list(folder.images),
        dark=list(folder.dark) or None,
        white=list(folder.white) or None,
        white_reflectance=white_reflectance,
        format=output_format,
        angles_deg=angles_deg,
    )
    write_atomically(destination, result.content)
    return result.warnings


def ingest(
    root: Path,
    client: BRDFClient,
    estimator_id: str,
    *,
    output_dir: Path | None = None,
    output_format: str = "npy",
    angles_deg: Sequence[float] | None = None,
    white_reflectance: float | None = None,
    parallel: int = 2,
    force: bool = False,
    progress: bool = True,
    store: bool = False,
) -> IngestSummary:
    """Estimate every object under ``root`` that is not done yet.

    Parameters
    ----------
    root : Path
        One subfolder per object.
    client : BRDFClient
        The service's client (its retries apply to every upload).
    estimator_id : str
        The estimator to use.
    output_dir : Path, optional
        Where results go (as ``OUTPUT_DIR/<object>/<name>``); beside the images if None.
    output_format : {"npy", "tiff", "npz", "coefficients", "parameters"}
        The output format.
    angles_deg : sequence of float, optional
        Subset of grid angles.
    white_reflectance : float, optional
        Luminance factor of the white target.
    parallel : int
        Concurrent uploads.
    force : bool
        Redo objects whose output exists.
    progress : bool
        Show a progress bar.
    store : bool
        Store each object on the service (``POST /v1/objects``, labelled with its folder's
        name) instead of estimating it: its metadata (with the object's id) is written as
        ``object-<estimator>.json``; ``output_format`` and ``angles_deg`` do not apply.

    Returns
    -------
    IngestSummary
    """
    if parallel < 1:
        raise ValueError(f"parallel must be at least 1, got {parallel}")
    summary, pending = plan(root, estimator_id, output_dir, output_format, force, store=store)
    bar = progress_bar(len(pending), progress)
    with ThreadPoolExecutor(max_workers=parallel) as pool:
        futures = {
            (
                pool.submit(_store, client, estimator_id, folder, destination, white_reflectance)
                if store
                else pool.submit(
                    _process,
                    client,
                    estimator_id,
                    folder,
                    destination,
                    output_format,
                    angles_deg,
                    white_reflectance,
                )
            ): (folder, destination)
            for folder, destination in pending
        }
        gone: str | None = None  # the estimator vanished mid-run: do no more folders
        for future in as_completed(futures):
            folder, destination = futures[future]
            try:
                warnings = future.result()
            except ClientError as exc:
                summary.failed[folder.name] = f"{exc.status} {exc.title}: {exc.detail}"
                if exc.status == 404 and gone is None and _estimator_gone(client, estimator_id):
                    gone = f"not attempted: estimator {estimator_id} no longer exists"
                    for other in futures:
                        other.cancel()
            except CancelledError:
                summary.failed[folder.name] = gone or "cancelled"
            except (ServiceUnreachableError, OSError) as exc:
                summary.failed[folder.name] = f"{type(exc).__name__}: {exc}"
            else:
                summary.done.append(folder.name)
                summary.outputs[folder.name] = destination
                if warnings:
                    summary.warnings[folder.name] = warnings
                    for warning in warnings:
                        print(f"brdf-ingest: WARNING {folder.name}: {warning}", file=sys.stderr)
            bar.update(1)
    bar.close()
    summary.done.sort()
    summary.skipped.sort()
    return summary


def _estimator_gone(client: BRDFClient, estimator_id: str) -> bool:
    """Whether a 404 meant the estimator itself (not, say, a vanished rig)."""
    try:
        client.get_estimator(estimator_id)
    except ClientError as exc:
        return exc.status == 404
    except ServiceUnreachableError:
        return False
    return False


def plan(
    root: Path,
    estimator_id: str,
    output_dir: Path | None,
    output_format: str,
    force: bool,
    store: bool = False,
) -> tuple[IngestSummary, list[tuple[ObjectFolder, Path]]]:
    """What a run has to do: the objects to estimate, each with its output file.

    With ``store`` the output file is the object's metadata (``object-<id>.json``, the
    objects are stored on the service instead of estimated).

    Objects whose output exists are skipped (unless ``force``) and folders that cannot be
    read are failed, both recorded in the returned summary; every way of running an
    ingest (over HTTP here, on Dask in the server's distribution) starts from this.

    Returns
    -------
    summary : IngestSummary
        With the skipped and failed objects.
    pending : list of (ObjectFolder, Path)
        The objects to estimate and their output files.
    """
    if output_format not in ESTIMATE_FORMATS:
        raise ValueError(
            f"unknown format {output_format!r}; expected one of {sorted(ESTIMATE_FORMATS)}"
        )
    summary = IngestSummary()
    name = f"object-{estimator_id[:12]}.json" if store else output_name(estimator_id, output_format)
    pending: list[tuple[ObjectFolder, Path]] = []
    for folder in find_objects(root):
        destination = (output_dir / folder.name if output_dir else folder.path) / name
        if folder.problem is not None:
            summary.failed[folder.name] = folder.problem
        elif destination.exists() and not force:
            summary.skipped.append(folder.name)
            summary.outputs[folder.name] = destination
        else:
            pending.append((folder, destination))
    return summary, pending


def _angles(text: str) -> list[float]:
    try:
        return [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a comma-separated list of angles in degrees"
        ) from None


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="brdf-ingest",
        description="Estimate BRDF maps for every object folder under ROOT through the service.",
    )
    parser.add_argument("root", type=Path, help="folder with one subfolder per object")
    parser.add_argument(
        "--estimator",
        required=True,
        help="estimator id to use, or a prefix of it (e.g. the 12 characters in output names)",
    )
    parser.add_argument(
        "--url",
        default=default_url(),
        help=f"service root URL (default: $BRDF_URL, else $BRDF as the README's quickstart "
        f"sets it, else {DEFAULT_URL})",
    )
    parser.add_argument(
        "--api-key",
        default=os.environ.get("BRDF_API_KEY"),
        help="API key (default: $BRDF_API_KEY)",
    )
    parser.add_argument("--output", type=Path, help="output folder (default: beside the images)")
    parser.add_argument(
        "--format", default="npy", choices=sorted(ESTIMATE_FORMATS), help="output format"
    )
    parser.add_argument("--angles", type=_angles, help="subset of grid angles, e.g. 0,30,45")
    parser.add_argument("--white-reflectance", type=float, help="white target's luminance factor")
    parser.add_argument("--parallel", type=int, default=2, help="concurrent uploads (default 2)")
    parser.add_argument("--retries", type=int, default=3, help="retries per upload (default 3)")
    parser.add_argument("--timeout", type=float, default=300.0, help="seconds per attempt")
    parser.add_argument("--force", action="store_true", help="redo objects already done")
    parser.add_argument(
        "--store",
        action="store_true",
        help="store each object on the service (POST /v1/objects) instead of estimating it; "
        "writes object-<estimator>.json with its id",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument(
        "--dask",
        metavar="SCHEDULER",
        help=(
            "run the estimation on a Dask cluster instead of through the service: "
            "tcp://host:8786 or local:N (N local worker processes). The estimator is "
            "fetched once from --url; the workers read ROOT and write the outputs, so ROOT "
            "(and --output) must be the same path on every worker. Needs the server's "
            "distribution with its dask extra (pip install 'brdf-estimation[dask]')"
        ),
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``brdf-ingest``; returns the exit status (1 when an object failed)."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.store and args.dask is not None:
        parser.error("--store and --dask do not go together (--dask estimates on the cluster)")
    if not args.root.is_dir():
        print(f"brdf-ingest: {args.root} is not a folder", file=sys.stderr)
        return 2
    with BRDFClient(
        args.url, api_key=args.api_key, timeout=args.timeout, retries=args.retries
    ) as client:
        try:
            args.estimator = resolve_estimator(client, args.estimator)
        except (EstimatorLookupError, ClientError, ServiceUnreachableError) as exc:
            print(f"brdf-ingest: {exc}; no folder was uploaded", file=sys.stderr)
            return 2
        if args.dask is not None:
            return _main_dask(args, client)
        summary = ingest(
            args.root,
            client,
            args.estimator,
            output_dir=args.output,
            output_format=args.format,
            angles_deg=args.angles,
            white_reflectance=args.white_reflectance,
            parallel=args.parallel,
            force=args.force,
            store=args.store,
            progress=not args.quiet,
        )
    print(summary.format())
    return 1 if summary.failed else 0


#: Entry-point group of the other ways to run an ingest; the server's distribution
#: (``brdf-estimation``) registers ``dask`` there (``service.dask_ingest.main``), so this
#: distribution never names a module of the server.
RUNNERS_GROUP = "brdf_client.ingest_runners"


def _main_dask(args: argparse.Namespace, client: BRDFClient) -> int:
    """``--dask``: the same run on a Dask cluster, by the runner the server registers."""
    from importlib.metadata import entry_points

    needs = "--dask needs the server's distribution with its dask extra"
    runners = entry_points(group=RUNNERS_GROUP, name="dask")
    if not runners:
        print(f"brdf-ingest: {needs} (pip install 'brdf-estimation[dask]')", file=sys.stderr)
        return 2
    try:
        run = next(iter(runners)).load()
    except ImportError as exc:
        print(f"brdf-ingest: {needs} (pip install 'brdf-estimation[dask]'): {exc}", file=sys.stderr)
        return 2
    return int(run(args, client))


if __name__ == "__main__":
    sys.exit(main())
