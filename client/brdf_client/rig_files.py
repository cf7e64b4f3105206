"""Readers of the light files people have, into hemisphere rig definitions.

Each reader turns one format into a `RigFile`: a hemisphere rig definition (issue 18)
(a dict ready for ``POST /v1/rigs``: ``label``, ``directions`` (the incidence domain)
and ``illuminations`` in the file's order) and what the file knew besides (the image
file names, in the same order, where the format has them). All work in the hemisphere
frame: x to the right of the image, y towards its top row, +z out of the object
towards the camera (that of RTI ``.lp`` files and of DiLiGenT).

- `parse_lp`, `read_lp`: RTI ``.lp`` files (a count, then ``filename x y z`` lines):
  directional lights of intensity 1.
- `parse_dome`, `read_dome`: relight's ``.dome`` JSON (cnr-isti-vclab/relight,
  ``src/dome.cpp``): directional lights, or point lights at the dome's positions.
- `read_diligent`: DiLiGenT's ``light_directions.txt`` and ``light_intensities.txt``
  (and ``filenames.txt``): directional lights with RGB intensities.
- `read_near_ps`: near_ps's ``light.mat`` (yqueau/near_ps): point LEDs with position,
  axis, anisotropy mu and RGB intensity. Needs SciPy (imported only by this reader).
- `RigFile`: what a reader returns; `RigFileError`: a file that is not of its format.

NumPy only (and SciPy for ``.mat``): the client distribution does not need the server.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "DEFAULT_DIRECTIONS",
    "RigFile",
    "RigFileError",
    "parse_dome",
    "parse_lp",
    "read_diligent",
    "read_dome",
    "read_lp",
    "read_near_ps",
]

DEFAULT_DIRECTIONS: Mapping[str, Any] = {"hemisphere": {"resolution_deg": 3.0}}
"""The incidence domain a reader puts in the rig unless told otherwise."""

PathLike = str | os.PathLike[str]

_LP_LINE = re.compile(r"^(?P<name>.*?\S)\s+(?P<x>\S+)\s+(?P<y>\S+)\s+(?P<z>\S+)$")


class RigFileError(ValueError):
    """A light file that does not follow its format (the message says where and why)."""


@dataclass(frozen=True)
class RigFile:
    """A rig definition read from a file, and what the file knew besides.

    Attributes
    ----------
    definition : dict
        The hemisphere rig (issue 18): ``label``, ``directions`` and
        ``illuminations`` (one per light, in the file's order), ready for
        ``POST /v1/rigs`` (`brdf_client.client.BRDFClient.register_rig`).
    filenames : tuple of str
        The image file of each illumination, in the same order; empty when the format
        names none.
    metadata : dict
        Other facts the file held (e.g. a dome's ``notes`` and ``lightConfiguration``).

    Examples
    --------
    >>> rig = parse_lp("1\\nimg 1.jpg 0 0 1\\n", label="demo")
    >>> rig.filenames, rig.definition["illuminations"]
    (('img 1.jpg',), [{'directional': {'direction': [0.0, 0.0, 1.0], 'intensity': 1.0}}])
    """

    definition: dict[str, Any]
    filenames: tuple[str, ...] = ()
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def illuminations(self) -> list[dict[str, Any]]:
        """list of dict: the rig's illuminations, in the file's order."""
        return self.definition["illuminations"]


def parse_lp(
    text: str | bytes,
    *,
    label: str = "lp",
    directions: Mapping[str, Any] | Sequence[Sequence[float]] = DEFAULT_DIRECTIONS,
) -> RigFile:
    """Read an RTI ``.lp`` light-position file.

    The first non-blank line holds the number of lights m; each of the next m non-blank
    lines ``filename x y z``. The file name may contain spaces: the last three fields are
    the direction. Blank lines, CRLF line ends and a UTF-8 byte-order mark are accepted;
    directions are normalised and must point above the object (z > 0).

    Parameters
    ----------
    text : str or bytes
        The file's content (bytes are decoded as UTF-8).
    label : str
        The rig's label.
    directions : mapping or sequence
        The rig's incidence domain (the rig JSON's ``directions``).

    Returns
    -------
    RigFile
        Directional lights of intensity 1, with the file names.

    Raises
    ------
    RigFileError
        If the count is missing or disagrees with the lines, a line has no name or no
        three numbers, or a direction is not finite, zero or not above the object.

    Examples
    --------
    >>> rig = parse_lp("2\\r\\nimage 01.jpg 0 0 2\\r\\nimage 02.jpg 3 0 4\\r\\n")
    >>> rig.filenames
    ('image 01.jpg', 'image 02.jpg')
    >>> rig.illuminations[1]["directional"]["direction"]
    [0.6, 0.0, 0.8]
    """
    lines = [(number, line.strip()) for number, line in enumerate(_text(text).splitlines(), 1)]
    lines = [(number, line) for number, line in lines if line]
    if not lines:
        raise RigFileError(".lp file is empty; expected a count of lights on its first line")
    count_line, count_text = lines[0]
    try:
        count = int(count_text)
    except ValueError:
        raise RigFileError(
            f".lp line {count_line}: expected the number of lights, got {count_text!r}"
        ) from None
    entries = lines[1:]
    if count != len(entries):
        raise RigFileError(
            f".lp file declares {count} lights on line {count_line} but lists "
            f"{len(entries)} light lines"
        )
    names: list[str] = []
    vectors: list[list[float]] = []
    for number, line in entries:
        match = _LP_LINE.match(line)
        if match is None:
            raise RigFileError(f".lp line {number}: expected 'filename x y z', got {line!r}")
        try:
            vector = [float(match[axis]) for axis in ("x", "y", "z")]
        except ValueError:
            raise RigFileError(
                f".lp line {number}: the last three fields must be numbers, got {line!r}"
            ) from None
        names.append(match["name"])
        vectors.append(vector)
    units = _unit_directions(vectors, [f".lp line {number}" for number, _ in entries])
    illuminations = [
        {"directional": {"direction": direction, "intensity": 1.0}} for direction in units
    ]
    return RigFile(_definition(label, directions, illuminations), tuple(names))


def read_lp(
    path: PathLike,
    *,
    label: str | None = None,
    directions: Mapping[str, Any] | Sequence[Sequence[float]] = DEFAULT_DIRECTIONS,
) -> RigFile:
    """Read an RTI ``.lp`` file from ``path`` (see `parse_lp`); the label defaults to its stem.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> scratch = tempfile.TemporaryDirectory()
    >>> folder = pathlib.Path(scratch.name)
    >>> _ = (folder / "dome.lp").write_text("1\\na.jpg 0 0 1\\n")
    >>> read_lp(folder / "dome.lp").definition["label"]
    'dome'
    >>> scratch.cleanup()
    """
    path = Path(path)
    return parse_lp(
        path.read_bytes(), label=path.stem if label is None else label, directions=directions
    )


def parse_dome(
    text: str | bytes,
    *,
    label: str | None = None,
    directions: Mapping[str, Any] | Sequence[Sequence[float]] = DEFAULT_DIRECTIONS,
) -> RigFile:
    """Read relight's ``.dome`` JSON (its ``Dome::toJson``).

    The keys read: ``directions`` (``[{"x", "y", "z"}, ...]``, one per light, in
    relight's frame, the hemisphere frame), ``lightConfiguration`` (``directional``,
    the default; ``spherical``: the lights at ``positionsSphere``; ``lights3d``: at
    ``positions3d``; positions in mm, converted to cm), ``ledAdjust``
    (``[{"r", "g", "b"}, ...]``, the factors relight multiplies each light's pixels by,
    so each light's relative intensity is their reciprocal), ``label`` and ``notes``.
    Point lights have no axis (they face the origin) and mu = 0: a dome file does not
    describe the LEDs' emission.

    Parameters
    ----------
    text : str or bytes
        The file's content.
    label : str, optional
        The rig's label; the dome's own ``label`` (or ``"dome"``) by default.
    directions : mapping or sequence
        The rig's incidence domain.

    Returns
    -------
    RigFile
        No file names (a dome does not name images); ``metadata`` holds the dome's
        ``notes``, ``lightConfiguration``, ``domeDiameter`` (mm), ``imageWidth`` (mm)
        and ``verticalOffset`` (mm) as the file gave them.

    Raises
    ------
    RigFileError
        If the JSON is not an object, a vector is not ``{x, y, z}`` of numbers, a
        direction is zero or not above the object, the configuration is unknown, or the
        arrays disagree in length.

    Examples
    --------
    >>> dome = '{"label": "A", "directions": [{"x": 0, "y": 0, "z": 1}, {"x": 1, "y": 0, "z": 1}]}'
    >>> rig = parse_dome(dome)
    >>> rig.definition["label"], rig.illuminations[1]["directional"]["direction"]
    ('A', [0.7071067811865475, 0.0, 0.7071067811865475])
    """
    try:
        dome = json.loads(_text(text))
    except json.JSONDecodeError as exc:
        raise RigFileError(f".dome file is not JSON: {exc}") from None
    if not isinstance(dome, dict):
        raise RigFileError(f".dome file must hold a JSON object, got {type(dome).__name__}")
    configuration = dome.get("lightConfiguration", "directional")
    keys = {"directional": "directions", "spherical": "positionsSphere", "lights3d": "positions3d"}
    if configuration not in keys:
        raise RigFileError(
            f".dome lightConfiguration must be one of {sorted(keys)}, got {configuration!r}"
        )
    key = keys[configuration]
    vectors = _dome_vectors(dome, key, ("x", "y", "z"))
    if not vectors:
        raise RigFileError(f".dome file has no lights: its {key!r} array is empty or missing")
    adjust = _dome_vectors(dome, "ledAdjust", ("r", "g", "b"))
    if adjust and len(adjust) != len(vectors):
        raise RigFileError(
            f".dome ledAdjust holds {len(adjust)} entries but {key} holds {len(vectors)} lights"
        )
    intensities: list[float | list[float]] = [1.0] * len(vectors)
    for index, factors in enumerate(adjust):
        if not all(math.isfinite(f) and f > 0.0 for f in factors):
            raise RigFileError(f".dome ledAdjust[{index}] must be positive, got {factors}")
        intensities[index] = [1.0 / f for f in factors]
    where = [f".dome {key}[{index}]" for index in range(len(vectors))]
    if configuration == "directional":
        illuminations = [
            {"directional": {"direction": direction, "intensity": intensity}}
            for direction, intensity in zip(
                _unit_directions(vectors, where), intensities, strict=True
            )
        ]
    else:
        positions = _above_object(vectors, where)
        illuminations = [
            {"point": {"position_cm": [c / 10.0 for c in p], "mu": 0.0, "intensity": i}}
            for p, i in zip(positions, intensities, strict=True)
        ]
    metadata = {
        name: dome[name]
        for name in ("notes", "lightConfiguration", "domeDiameter", "imageWidth", "verticalOffset")
        if name in dome
    }
    own_label = dome.get("label") if isinstance(dome.get("label"), str) else None
    chosen = label if label is not None else (own_label or "dome")
    return RigFile(_definition(chosen, directions, illuminations), (), metadata)


def read_dome(
    path: PathLike,
    *,
    label: str | None = None,
    directions: Mapping[str, Any] | Sequence[Sequence[float]] = DEFAULT_DIRECTIONS,
) -> RigFile:
    """Read relight's ``.dome`` file from ``path`` (see `parse_dome`).

    The label defaults to the dome's own, else the file's stem.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> scratch = tempfile.TemporaryDirectory()
    >>> path = pathlib.Path(scratch.name) / "small.dome"
    >>> _ = path.write_text('{"directions": [{"x": 0, "y": 0, "z": 1}]}')
    >>> read_dome(path).definition["label"]
    'small'
    >>> scratch.cleanup()
    """
    path = Path(path)
    content = path.read_bytes()
    if label is None:
        try:
            own = json.loads(_text(content)).get("label")
        except (json.JSONDecodeError, AttributeError):
            own = None  # parse_dome says what is wrong
        label = own if isinstance(own, str) and own else path.stem
    return parse_dome(content, label=label, directions=directions)


def read_diligent(
    light_directions: PathLike,
    light_intensities: PathLike | None = None,
    *,
    filenames: PathLike | None = None,
    label: str | None = None,
    directions: Mapping[str, Any] | Sequence[Sequence[float]] = DEFAULT_DIRECTIONS,
) -> RigFile:
    """Read DiLiGenT's ``light_directions.txt`` (and ``light_intensities.txt``).

    Each file holds one line per light of three numbers (separated by spaces, tabs or
    commas): a direction in DiLiGenT's frame (the hemisphere frame), normalised
    here, and the light's RGB intensity, the rig's per-channel intensity. The light
    counts of the files must agree. ``filenames.txt`` (one image name per line), when
    given, names the images in the same order.

    Parameters
    ----------
    light_directions : path
        ``light_directions.txt``.
    light_intensities : path, optional
        ``light_intensities.txt``; without it every light has intensity 1.
    filenames : path, optional
        ``filenames.txt``.
    label : str, optional
        The rig's label; the name of the folder holding the directions by default
        (DiLiGenT's object folders, e.g. ``ballPNG``).
    directions : mapping or sequence
        The rig's incidence domain.

    Returns
    -------
    RigFile

    Raises
    ------
    RigFileError
        If a line does not hold three numbers, a direction is zero or not above the
        object, an intensity is negative, or the files' counts disagree.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> scratch = tempfile.TemporaryDirectory()
    >>> folder = pathlib.Path(scratch.name) / "ballPNG"
    >>> folder.mkdir()
    >>> _ = (folder / "light_directions.txt").write_text("0 0 1\\n0.6 0 0.8\\n")
    >>> _ = (folder / "light_intensities.txt").write_text("1 0.9 0.8\\n2 2 2\\n")
    >>> rig = read_diligent(folder / "light_directions.txt", folder / "light_intensities.txt")
    >>> rig.definition["label"], rig.illuminations[0]["directional"]["intensity"]
    ('ballPNG', [1.0, 0.9, 0.8])
    >>> scratch.cleanup()
    """
    directions_path = Path(light_directions)
    vectors = _number_rows(directions_path)
    where = [f"{directions_path.name} line {number}" for number, _ in vectors]
    units = _unit_directions([row for _, row in vectors], where)
    intensities: list[float | list[float]] = [1.0] * len(units)
    if light_intensities is not None:
        intensity_path = Path(light_intensities)
        rows = _number_rows(intensity_path)
        if len(rows) != len(units):
            raise RigFileError(
                f"{intensity_path.name} lists {len(rows)} lights but {directions_path.name} "
                f"lists {len(units)}; they must agree"
            )
        for index, (number, row) in enumerate(rows):
            if any(value < 0.0 for value in row):
                raise RigFileError(
                    f"{intensity_path.name} line {number}: intensities must be >= 0, got {row}"
                )
            intensities[index] = row
    names: tuple[str, ...] = ()
    if filenames is not None:
        names_path = Path(filenames)
        names = tuple(
            line.strip() for line in _text(names_path.read_bytes()).splitlines() if line.strip()
        )
        if len(names) != len(units):
            raise RigFileError(
                f"{names_path.name} names {len(names)} images but {directions_path.name} "
                f"lists {len(units)} lights; they must agree"
            )
    illuminations = [
        {"directional": {"direction": direction, "intensity": intensity}}
        for direction, intensity in zip(units, intensities, strict=True)
    ]
    chosen = label if label is not None else (directions_path.resolve().parent.name or "diligent")
    return RigFile(_definition(chosen, directions, illuminations), names)


def read_near_ps(
    path: PathLike,
    *,
    object_distance_mm: float,
    label: str | None = None,
    directions: Mapping[str, Any] | Sequence[Sequence[float]] = DEFAULT_DIRECTIONS,
) -> RigFile:
    """Read near_ps's calibrated LEDs, ``light.mat`` (yqueau/near_ps, its README).

    Variables: ``S`` (m, 3), the LEDs' positions in mm in the camera's frame (x right,
    y down the image, z along the optical axis towards the scene), required; ``Dir``
    (m, 3), the LEDs' axes in the same frame (default: along the optical axis); ``mu``
    (m,) the anisotropy (default 0); ``Phi`` (m, C), the (RGB) intensities (default 1).
    Converted into the hemisphere frame, whose origin is the point of the object's
    plane on the optical axis at ``object_distance_mm`` from the camera:
    position_cm = (S_x, -S_y, d - S_z) / 10 and axis = (Dir_x, -Dir_y, -Dir_z).
    near_ps writes an LED's irradiance Phi (...)^mu / |x - S|^2 with distances in mm;
    intensity = Phi / 100 gives the same irradiance with distances in cm.

    near_ps's camera is a pinhole; the rig's default camera is orthographic along +z, so pair
    the rig with ``camera.pixel_size_cm`` at the object's distance and the principal
    point of near_ps's ``K`` (minus 1: MATLAB counts pixels from 1).

    Parameters
    ----------
    path : path
        ``light.mat``.
    object_distance_mm : float
        The distance from the camera centre to the object's plane along the optical
        axis, in mm (near_ps's depth initialisation z0; its demos use 500), > 0.
    label : str, optional
        The rig's label; the file's stem by default.
    directions : mapping or sequence
        The rig's incidence domain.

    Returns
    -------
    RigFile
        ``point`` lights; no file names (near_ps numbers its images
        ``photometric_sample_raw_0001.png`` and so on, in the order of ``S``).

    Raises
    ------
    RigFileError
        If SciPy is missing, ``S`` is missing or not (m, 3), ``Dir``, ``mu`` or ``Phi``
        have another number of rows, a value is not finite, an axis is zero, mu or an
        intensity is negative, or an LED is not above the object's plane.

    Examples
    --------
    >>> import pathlib, scipy.io, tempfile
    >>> scratch = tempfile.TemporaryDirectory()
    >>> path = pathlib.Path(scratch.name) / "light.mat"
    >>> scipy.io.savemat(path, {"S": [[100.0, -50.0, 0.0]], "Dir": [[0.0, 0.0, 1.0]],
    ...                         "mu": [[0.5]], "Phi": [[200.0, 100.0, 50.0]]})
    >>> light = read_near_ps(path, object_distance_mm=500).illuminations[0]["point"]
    >>> light["position_cm"], light["axis"], light["mu"], light["intensity"]
    ([10.0, 5.0, 50.0], [0.0, 0.0, -1.0], 0.5, [2.0, 1.0, 0.5])
    >>> scratch.cleanup()
    """
    try:
        import scipy.io
    except ImportError:
        raise RigFileError("reading near_ps's light.mat needs SciPy: pip install scipy") from None
    path = Path(path)
    distance = float(object_distance_mm)
    if not (math.isfinite(distance) and distance > 0.0):
        raise RigFileError(f"object_distance_mm must be a finite number > 0, got {distance!r}")
    try:
        content = scipy.io.loadmat(path)
    except (ValueError, TypeError, OSError, NotImplementedError) as exc:
        raise RigFileError(f"{path.name} is not a MATLAB .mat file scipy can read: {exc}") from None
    if "S" not in content:
        raise RigFileError(f"{path.name} has no variable S (the LEDs' positions in mm)")
    S = _mat_rows(content["S"], "S", path.name, width=3)
    m = S.shape[0]
    Dir = _mat_rows(content["Dir"], "Dir", path.name, width=3, rows=m) if "Dir" in content else None
    mu = (
        _mat_rows(content["mu"], "mu", path.name, rows=m).reshape(m, -1)
        if "mu" in content
        else None
    )
    Phi = _mat_rows(content["Phi"], "Phi", path.name, rows=m) if "Phi" in content else None
    if mu is not None and mu.shape[1] != 1:
        raise RigFileError(f"{path.name}: mu must be (m, 1), got shape {mu.shape}")
    if mu is not None and np.any(mu < 0.0):
        raise RigFileError(f"{path.name}: mu must be >= 0, got row {int(np.argmax(mu < 0))}")
    if Phi is not None and np.any(Phi < 0.0):
        bad = int(np.flatnonzero(np.any(Phi.reshape(m, -1) < 0.0, axis=1))[0])
        raise RigFileError(f"{path.name}: Phi must be >= 0, row {bad} is {Phi[bad].tolist()}")
    flip = np.array([1.0, -1.0, -1.0])
    positions = (S * flip + [0.0, 0.0, distance]) / 10.0
    low = np.flatnonzero(positions[:, 2] <= 0.0)
    if low.size:
        bad = int(low[0])
        raise RigFileError(
            f"{path.name}: LED {bad} at S = {S[bad].tolist()} mm is not above the object's "
            f"plane at {distance:g} mm from the camera"
        )
    illuminations = []
    for index in range(m):
        light: dict[str, Any] = {"position_cm": positions[index].tolist()}
        if Dir is not None:
            norm = float(np.linalg.norm(Dir[index]))
            if norm == 0.0:
                raise RigFileError(f"{path.name}: Dir row {index} is the zero vector")
            light["axis"] = (Dir[index] * flip / norm + 0.0).tolist()  # no -0.0
        light["mu"] = 0.0 if mu is None else float(mu[index, 0])
        if Phi is None:
            light["intensity"] = 1.0
        else:
            row = (Phi[index].reshape(-1) / 100.0).tolist()
            light["intensity"] = row[0] if len(row) == 1 else row
        illuminations.append({"point": light})
    chosen = label if label is not None else path.stem
    return RigFile(
        _definition(chosen, directions, illuminations),
        (),
        {"object_distance_mm": distance},
    )


def _text(content: str | bytes) -> str:
    if isinstance(content, bytes):
        try:
            content = content.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            raise RigFileError(f"light file is not UTF-8 text: {exc}") from None
    return content.removeprefix("\ufeff")


def _definition(
    label: str, directions: Mapping[str, Any] | Sequence[Sequence[float]], illuminations: list
) -> dict[str, Any]:
    domain = json.loads(json.dumps(directions))  # an own, JSON-able copy
    return {"label": label, "directions": domain, "illuminations": illuminations}


def _unit_directions(vectors: Sequence[Sequence[float]], where: Sequence[str]) -> list[list[float]]:
    units = []
    for vector, place in zip(vectors, where, strict=True):
        if not all(math.isfinite(c) for c in vector):
            raise RigFileError(f"{place}: direction {list(vector)} is not finite")
        norm = math.sqrt(sum(c * c for c in vector))
        if norm == 0.0:
            raise RigFileError(f"{place}: direction is the zero vector")
        if vector[2] <= 0.0:
            raise RigFileError(
                f"{place}: direction {list(vector)} does not point above the object (z must be > 0)"
            )
        units.append([c / norm for c in vector])
    return units


def _above_object(vectors: Sequence[Sequence[float]], where: Sequence[str]) -> list[list[float]]:
    for vector, place in zip(vectors, where, strict=True):
        if not all(math.isfinite(c) for c in vector):
            raise RigFileError(f"{place}: position {list(vector)} is not finite")
        if vector[2] <= 0.0:
            raise RigFileError(
                f"{place}: position {list(vector)} is not above the object (z must be > 0)"
            )
    return [list(vector) for vector in vectors]


def _dome_vectors(dome: dict, key: str, names: tuple[str, str, str]) -> list[list[float]]:
    values = dome.get(key, [])
    if not isinstance(values, list):
        raise RigFileError(f".dome {key} must be an array, got {type(values).__name__}")
    vectors = []
    for index, entry in enumerate(values):
        if not (
            isinstance(entry, dict)
            and all(
                isinstance(entry.get(n), int | float) and not isinstance(entry.get(n), bool)
                for n in names
            )
        ):
            raise RigFileError(
                f".dome {key}[{index}] must be an object with numbers {', '.join(names)}, "
                f"got {entry!r}"
            )
        vectors.append([float(entry[n]) for n in names])
    return vectors


def _number_rows(path: Path) -> list[tuple[int, list[float]]]:
    rows = []
    for number, line in enumerate(_text(path.read_bytes()).splitlines(), 1):
        fields = line.replace(",", " ").split()
        if not fields:
            continue
        try:
            values = [float(f) for f in fields]
        except ValueError:
            raise RigFileError(
                f"{path.name} line {number}: expected three numbers, got {line.strip()!r}"
            ) from None
        if len(values) != 3 or not all(math.isfinite(v) for v in values):
            raise RigFileError(
                f"{path.name} line {number}: expected three finite numbers, got {line.strip()!r}"
            )
        rows.append((number, values))
    if not rows:
        raise RigFileError(f"{path.name} holds no lights")
    return rows


def _mat_rows(
    value: Any, name: str, file: str, *, width: int | None = None, rows: int | None = None
) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise RigFileError(f"{file}: {name} must be a numeric matrix") from None
    if array.ndim == 1:
        array = array[:, None]
    if rows is not None and rows > 1 and array.shape == (1, rows):
        array = array.T  # a vector saved as a row (scipy.io.savemat's default for 1-D)
    if array.ndim != 2 or (width is not None and array.shape[1] != width) or array.shape[0] == 0:
        expected = f"(m, {width})" if width is not None else "(m, C)"
        raise RigFileError(f"{file}: {name} must be {expected}, got shape {array.shape}")
    if rows is not None and array.shape[0] != rows:
        raise RigFileError(
            f"{file}: {name} has {array.shape[0]} rows but S has {rows} LEDs; they must agree"
        )
    if not np.all(np.isfinite(array)):
        raise RigFileError(f"{file}: {name} holds NaN or inf")
    return array
