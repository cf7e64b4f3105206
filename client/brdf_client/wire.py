"""The wire format shared by the service and its client: media types, formats, JSON, .npy.

One home for each fact of the HTTP contract that both sides need. It imports only the
standard library and NumPy (orjson when installed), so the client installs without the
server's dependencies, and the service imports its constants from here.

Offers:

- Media types: `JSON_MEDIA_TYPE`, `NPY_MEDIA_TYPE`, `NPZ_MEDIA_TYPE`, `TIFF_MEDIA_TYPE`,
  `PNG_MEDIA_TYPE`, `ZIP_MEDIA_TYPE`, `MULTIPART_MEDIA_TYPE`;
  `IMAGE_MEDIA_TYPES` (file suffix -> media type of an uploaded image).
- `media_type(content_type)`: a ``Content-Type`` value without parameters, lower case.
- `ESTIMATE_FORMATS`, `RELIGHT_FORMATS`: the output formats of the image endpoints, each
  with the file suffix of its answer.
- `json_default(value)`: the one fallback for NumPy values in JSON (orjson and json).
- `dumps_json(value)`, `loads_json(content)`: JSON with orjson when installed.
- `encode_npy(array)`, `decode_npy(content)`: the ``.npy`` format (never pickled);
  `npy_parts(array)`: its header and the array's bytes apart (no copy of the data).
"""

from __future__ import annotations

import io
import json
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

try:  # orjson is a dependency of the service; the client uses it when it is installed
    import orjson
except ImportError:  # pragma: no cover - exercised by the import-blocking client test
    orjson = None  # type: ignore[assignment]

__all__ = [
    "ESTIMATE_FORMATS",
    "IMAGE_MEDIA_TYPES",
    "JSON_MEDIA_TYPE",
    "MULTIPART_MEDIA_TYPE",
    "NPY_MEDIA_TYPE",
    "NPZ_MEDIA_TYPE",
    "PNG_MEDIA_TYPE",
    "RELIGHT_FORMATS",
    "TIFF_MEDIA_TYPE",
    "ZIP_MEDIA_TYPE",
    "decode_npy",
    "dumps_json",
    "encode_npy",
    "json_default",
    "loads_json",
    "media_type",
    "npy_parts",
]

JSON_MEDIA_TYPE = "application/json"
#: NumPy ``.npy`` bodies (one array).
NPY_MEDIA_TYPE = "application/x-npy"
#: NumPy ``.npz`` archives (several named arrays).
NPZ_MEDIA_TYPE = "application/x-npz"
TIFF_MEDIA_TYPE = "image/tiff"
PNG_MEDIA_TYPE = "image/png"
ZIP_MEDIA_TYPE = "application/zip"
MULTIPART_MEDIA_TYPE = "multipart/form-data"

#: The media type of an uploaded image file, by its (lower-case) suffix.
IMAGE_MEDIA_TYPES: Mapping[str, str] = {
    ".tif": TIFF_MEDIA_TYPE,
    ".tiff": TIFF_MEDIA_TYPE,
    ".png": PNG_MEDIA_TYPE,
    ".jpg": "image/jpeg",
    ".jpeg": "image/jpeg",
    ".npy": NPY_MEDIA_TYPE,
}

#: Output formats of ``POST /v1/estimators/{id}/estimate/images``, with the suffix of the
#: file each answers (the first is the default).
ESTIMATE_FORMATS: Mapping[str, str] = {
    "npy": ".npy",
    "tiff": ".tif",
    "npz": ".npz",
    "coefficients": ".npz",
    "parameters": ".npz",
    "class": ".png",
    "class_npy": ".npy",
    "weights": ".npy",
    "uncertainty": ".npy",
}
#: Output formats of ``POST /v1/estimators/{id}/relight`` (a PNG answer of several
#: targets is a zip of PNGs).
RELIGHT_FORMATS: Mapping[str, str] = {"png": ".png", "tiff": ".tif", "npy": ".npy"}


def media_type(content_type: str | None) -> str:
    """Return a ``Content-Type`` value's media type: no parameters, lower case.

    Parameters
    ----------
    content_type : str or None
        The header's value (``"application/json; charset=utf-8"``).

    Returns
    -------
    str
        ``"application/json"``; ``""`` when the header is absent or empty.
    """
    return (content_type or "").split(";", 1)[0].strip().lower()


def json_default(value: Any) -> Any:
    """Return a JSON-serialisable form of a NumPy value (for ``default=`` of a JSON encoder).

    orjson serialises C-contiguous arrays natively (``OPT_SERIALIZE_NUMPY``); this
    fallback takes the rest (other arrays, NumPy scalars) for orjson and for ``json``.

    Raises
    ------
    TypeError
        For any other type (as JSON encoders expect of ``default``).
    """
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON-serialisable")


def dumps_json(value: Any) -> bytes:
    """Serialise ``value`` (NumPy arrays included) as compact UTF-8 JSON."""
    if orjson is not None:
        return orjson.dumps(value, default=json_default, option=orjson.OPT_SERIALIZE_NUMPY)
    return json.dumps(value, default=json_default, separators=(",", ":"), allow_nan=False).encode()


def loads_json(content: bytes | str) -> Any:
    """Parse JSON; a `ValueError` (``json.JSONDecodeError`` or orjson's) if it is not."""
    if orjson is not None:
        return orjson.loads(content)
    return json.loads(content)


def npy_parts(array: ArrayLike) -> tuple[bytes, memoryview]:
    """The ``.npy`` header of an array and its data bytes, without copying the data.

    Parameters
    ----------
    array : array_like
        Numeric array; object arrays are refused (`ValueError`).

    Returns
    -------
    header : bytes
        The ``.npy`` header (format 1.0, as ``numpy.save`` writes it).
    data : memoryview
        The array's bytes in C order (a view of ``array`` when it is C-contiguous), to
        follow the header as they are, e.g. as the second piece of a response body.
    """
    values = np.ascontiguousarray(array)
    if values.dtype.hasobject:
        raise ValueError("object arrays cannot be written as .npy without pickles")
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, np.lib.format.header_data_from_array_1_0(values))
    return header.getvalue(), memoryview(values.reshape(-1).view(np.uint8))


def encode_npy(array: ArrayLike) -> bytes:
    """Serialise an array as ``.npy`` bytes (never pickled).

    Parameters
    ----------
    array : array_like
        Numeric array; object arrays are refused (`ValueError`).

    Returns
    -------
    bytes
        The ``.npy`` file contents (format 1.0, as ``numpy.save`` writes them): the
        `npy_parts` joined, one copy of the data and none into an intermediate buffer.
    """
    return b"".join(npy_parts(array))


def decode_npy(content: bytes) -> NDArray[Any]:
    """Read ``.npy`` bytes into an array (pickled data is refused).

    Parameters
    ----------
    content : bytes
        The ``.npy`` file contents.

    Returns
    -------
    ndarray
        The array, with the dtype and shape of the file.
    """
    return np.load(io.BytesIO(content), allow_pickle=False)
