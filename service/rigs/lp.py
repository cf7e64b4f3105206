"""RTI ``.lp`` light files as the body of ``POST /v1/rigs`` (``Content-Type: text/x-lp``).

An ``.lp`` file (the light positions of RTI captures, as RTIBuilder and relight write
them) holds the number of lights m on its first non-blank line, then one line
``filename x y z`` per light: the image's file name (which may contain spaces: the last
three fields are the direction) and the direction towards the light in the hemisphere
frame (issue 18, DESIGN 5). Each becomes a directional light of intensity 1, in file
order; directions are normalised.

Offers:

- `LP_MEDIA_TYPE`: ``text/x-lp``.
- `lp_definition(body, label, resolution_deg)`: the rig definition (JSON form) of an
  ``.lp`` body, or a `BadRequest` / `Unprocessable` problem naming the line at fault.

The service reads the format itself (it may not import the client, whose
`brdf_client.rig_files.parse_lp` reads the same files into the same definition: a rig
posted either way has one id).
"""

from __future__ import annotations

import math
import re
from typing import Any

from service.errors import BadRequest, Unprocessable
from service.limits import too_large

__all__ = ["LP_MEDIA_TYPE", "lp_definition"]

LP_MEDIA_TYPE = "text/x-lp"

_LINE = re.compile(r"^(?P<name>.*?\S)\s+(?P<x>\S+)\s+(?P<y>\S+)\s+(?P<z>\S+)$")


def _text(body: bytes) -> str:
    try:
        return body.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise BadRequest(f"the .lp body is not UTF-8 text: {exc}") from None


def _count(lines: list[tuple[int, str]], max_lights: int) -> int:
    if not lines:
        raise Unprocessable(".lp body is empty; expected the number of lights on its first line")
    number, text = lines[0]
    try:
        count = int(text)
    except ValueError:
        raise Unprocessable(
            f".lp line {number}: expected the number of lights, got {text[:80]!r}"
        ) from None
    if count < 1:
        raise Unprocessable(f".lp line {number}: the number of lights must be >= 1, got {count}")
    if count > max_lights:
        raise too_large("lights in the .lp body", count, max_lights, "max_illuminations")
    if count != len(lines) - 1:
        raise Unprocessable(
            f".lp body declares {count} lights on line {number} but lists {len(lines) - 1} "
            "light lines"
        )
    return count


def _direction(number: int, line: str) -> list[float]:
    match = _LINE.match(line)
    if match is None:
        raise Unprocessable(f".lp line {number}: expected 'filename x y z', got {line[:80]!r}")
    try:
        vector = [float(match[axis]) for axis in ("x", "y", "z")]
    except ValueError:
        raise Unprocessable(
            f".lp line {number}: the last three fields must be numbers, got {line[:80]!r}"
        ) from None
    if not all(math.isfinite(c) for c in vector):
        raise Unprocessable(f".lp line {number}: direction {vector} is not finite")
    norm = math.sqrt(sum(c * c for c in vector))
    if norm == 0.0:
        raise Unprocessable(f".lp line {number}: the direction is the zero vector")
    if vector[2] <= 0.0:
        raise Unprocessable(
            f".lp line {number}: direction {vector} does not point above the object (z must be > 0)"
        )
    return [c / norm for c in vector]


def lp_definition(
    body: bytes, label: str | None, resolution_deg: float, max_lights: int
) -> dict[str, Any]:
    """The hemisphere rig definition of an ``.lp`` body.

    Parameters
    ----------
    body : bytes
        The file's content (UTF-8, with or without a byte-order mark; CRLF line ends and
        blank lines are accepted).
    label : str or None
        The rig's label.
    resolution_deg : float
        The resolution of the rig's hemisphere domain, degrees.
    max_lights : int
        The most lights (``max_illuminations``), checked before the lines are read.

    Returns
    -------
    dict
        ``{"label", "directions": {"hemisphere": {"resolution_deg": r}},
        "illuminations": [{"directional": {"direction": [x, y, z], "intensity": 1.0}}, ...]}``
        (validated afterwards as a `service.rigs.schemas.RigDefinition`).

    Raises
    ------
    BadRequest
        A body that is not UTF-8 text.
    PayloadTooLarge
        A count over ``max_lights``.
    Unprocessable
        A missing or non-integer count, a count that disagrees with the light lines, a line
        without a name and three numbers, a direction that is not finite, zero or not above
        the object (z <= 0).
    """
    lines = [(number, line.strip()) for number, line in enumerate(_text(body).splitlines(), 1)]
    lines = [(number, line) for number, line in lines if line]
    _count(lines, max_lights)
    illuminations = [
        {"directional": {"direction": _direction(number, line), "intensity": 1.0}}
        for number, line in lines[1:]
    ]
    definition: dict[str, Any] = {
        "directions": {"hemisphere": {"resolution_deg": resolution_deg}},
        "illuminations": illuminations,
    }
    if label is not None:
        definition["label"] = label
    return definition
