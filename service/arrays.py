"""Arrays over HTTP: JSON through orjson, ``application/x-npy`` both ways, negotiation.

Offers:

- `NPY_CONTENT`: the OpenAPI ``content`` of an ``.npy`` body (the media types themselves
  are `brdf_client.wire`'s, shared with the client).
- `OrjsonResponse`: the one response layer of JSON bodies: renders pydantic response
  models (the fields that were set; NumPy arrays in them written natively, not validated
  into lists) and plain values with orjson (NaN -> null); the application's default
  response class. Endpoints return their response model in it, so each shape is
  written once, by its model.
- `read_body`: dependency returning the raw body (its size is capped by
  `service.limits.BodyLimitMiddleware`).
- `request_media_type(request)`: the body's media type without parameters
  (`brdf_client.wire.media_type` of its ``Content-Type``).
- `require_json`: dependency of JSON-only endpoints: a body of another media type is a 415.
- `load_json(body, expected)`: orjson-decode a body (400 if it is not JSON).
- `numeric_matrix(rows, name, what)`: decoded JSON rows -> strict 2-D float64 array.
- `written_as_float32(values)`: whether decoded JSON numbers were float32 written in
  their shortest round-trip form (as NumPy and orjson write float32), so that an answer
  computed from them is float32 too.
- `parse_json(body, model)`: orjson-decode and validate against a pydantic model; a
  malformed document is a 400, a schema mismatch the usual 422 validation problem.
- `read_npy_header(stream)`: the one reader of untrusted ``.npy`` headers (versions 1.0
  to 3.0, bounded size, shape checked; any failure a `ValueError`), also used for
  uploaded image stacks.
- `npy_extent_error(shape, dtype, present)`: the one rule of an ``.npy`` document's data:
  exactly the bytes its header declares (none missing, no trailing bytes), also used for
  uploaded image stacks.
- `parse_npy(body, what)`: read one ``.npy`` document without pickles and without trusting
  its header: float32 or float64 (any byte order), the declared shape must match the
  bytes present. Malformed input is a 400, a wrong dtype a 422.
- `negotiate(request, offers)`: pick the response media type from ``Accept`` (q-values,
  wildcards); 406 when none is acceptable. JSON wins ties and is the default.
- `npy_response(array)`: an ``application/x-npy`` response (`NpyResponse`): the header,
  then the array's own bytes (`brdf_client.wire.npy_parts`), never a copy of them.
- `npy_chunks(array)`, `npy_length(array)`: the ``.npy`` encoding of an array as byte
  chunks (the array's own memory is streamed, never copied whole), and its length.
- `npz_chunks(arrays)`: an uncompressed ``.npz`` archive of named arrays, streamed as byte
  chunks (the estimate answers and the image downloads).
- `immutable_response(request, identity, media, build)`: the ``ETag`` of an array
  representation of a content-addressed object, answered by `service.conditional`.
- `body_openapi(model, npy)`: document a body that the endpoint parses itself (JSON, and
  optionally .npy); `register_openapi_schema` and `extra_openapi_schemas` are those of
  `service.openapi_parts`, re-exported.
"""

from __future__ import annotations

import io
import json
import math
import zipfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import IO, Any, TypeVar

import numpy as np
import orjson
from fastapi import Request
from fastapi.exceptions import RequestValidationError
from pydantic import BaseModel, ValidationError
from starlette.responses import JSONResponse, Response
from starlette.types import Receive, Scope, Send

from brdf_client.wire import JSON_MEDIA_TYPE, NPY_MEDIA_TYPE, json_default, media_type, npy_parts
from service.conditional import conditional_response
from service.errors import BadRequest, NotAcceptable, Unprocessable, UnsupportedMediaType
from service.openapi_parts import (
    binary_content,
    extra_openapi_schemas,
    json_content,
    register_openapi_schema,
)
from service.schemas import holds_bool

__all__ = [
    "NPY_CONTENT",
    "NpyResponse",
    "OrjsonResponse",
    "body_openapi",
    "extra_openapi_schemas",
    "immutable_response",
    "is_json_media_type",
    "load_json",
    "negotiate",
    "npy_chunks",
    "npy_extent_error",
    "npy_length",
    "npy_response",
    "npz_chunks",
    "numeric_matrix",
    "parse_json",
    "parse_npy",
    "read_body",
    "read_npy_header",
    "register_openapi_schema",
    "request_media_type",
    "require_json",
    "validate_document",
    "written_as_float32",
]

#: The OpenAPI ``content`` of a binary ``.npy`` body or answer.
NPY_CONTENT: dict[str, Any] = binary_content(NPY_MEDIA_TYPE)

_ACCEPTED_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))
_NPY_MAX_HEADER = 10_000

M = TypeVar("M", bound=BaseModel)


def _plain(value: Any) -> Any:
    """A response model as the values orjson writes: its set fields, models within too.

    Arrays stay arrays (orjson writes them natively) and other values are left as they
    are, so a model made with ``model_construct`` around large arrays costs nothing here.
    """
    if isinstance(value, BaseModel):
        fields_set = value.model_fields_set
        plain = {
            name: _plain(getattr(value, name))
            for name in type(value).model_fields
            if name in fields_set
        }
        # members of models that allow more than they declare (extra="allow")
        plain.update((name, _plain(item)) for name, item in (value.model_extra or {}).items())
        return plain
    if isinstance(value, list) and value and isinstance(value[0], BaseModel):
        return [_plain(item) for item in value]
    return value


class OrjsonResponse(JSONResponse):
    """JSON response rendered by orjson: a response model or plain values (NumPy natively).

    A pydantic model is written as its fields that were set (``exclude_unset``), nested
    models likewise; arrays inside are written by orjson without a copy into lists.
    """

    def render(self, content: Any) -> bytes:
        return orjson.dumps(
            _plain(content),
            default=json_default,
            option=orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS,
        )


async def read_body(request: Request) -> bytes:
    """Dependency: the raw request body (capped by the body-limit middleware)."""
    return await request.body()


def request_media_type(request: Request) -> str:
    """Return the request's ``Content-Type`` without parameters, lower case ("" if none)."""
    return media_type(request.headers.get("content-type"))


def is_json_media_type(media: str) -> bool:
    """Whether a media type is JSON (``application/json`` or ``application/*+json``)."""
    return media == JSON_MEDIA_TYPE or (
        media.startswith("application/") and media.endswith("+json")
    )


async def require_json(request: Request) -> None:
    """Dependency: the request body must be declared ``application/json`` (else 415)."""
    media = request_media_type(request)
    if not is_json_media_type(media):
        shown = f"Content-Type {media!r}" if media else "no Content-Type"
        raise UnsupportedMediaType(
            f"the request has {shown}; this endpoint reads {JSON_MEDIA_TYPE}"
        )


def load_json(body: bytes, expected: str) -> Any:
    """Decode a JSON body with orjson; a 400 `BadRequest` naming ``expected`` if it is not.

    orjson follows RFC 8259 strictly. A body that is JSON except for ``NaN``, ``Infinity``
    or numbers beyond float64's range is a 422 `Unprocessable` (non-finite values), like
    those values in the bodies FastAPI validates; anything else unreadable is a 400.
    """
    if not body.strip():
        raise BadRequest(f"the request body is empty; expected {expected}")
    try:
        return orjson.loads(body)
    except orjson.JSONDecodeError as exc:
        error = exc
    # A document that only the lenient parser reads carries NaN, Infinity or an overflowing
    # number: well-formed apart from non-finite values, which are refused as such (422),
    # like the same values in a schema-validated body.
    try:
        json.loads(body)
    except (ValueError, RecursionError):
        raise BadRequest(
            f"the request body is not valid JSON ({error}); expected {expected}"
        ) from error
    raise Unprocessable(
        f"the request body holds a non-finite number (NaN, Infinity or beyond float64's "
        f"range) near {str(error).rsplit(': ', 1)[-1]}; expected finite numbers"
    ) from error


def numeric_matrix(rows: Any, name: str, what: str) -> np.ndarray:
    """Turn decoded JSON rows into a non-empty 2-D float64 array, strictly.

    Parameters
    ----------
    rows : object
        The decoded JSON value (a list of lists of numbers is expected).
    name : str
        The member's name, for messages.
    what : str
        What one row is (``"pixel vectors"``), for messages.

    Returns
    -------
    (rows, columns) ndarray of float64

    Raises
    ------
    Unprocessable
        For ragged rows, strings, booleans, nulls, objects, or a shape other than 2-D.
    """
    try:
        array = np.array(rows)
    except ValueError as exc:
        raise Unprocessable(
            f"{name} must be a list of {what}, each a list of equally many numbers ({exc})"
        ) from exc
    if array.ndim != 2 or array.dtype.kind not in "iuf" or 0 in array.shape:
        raise Unprocessable(
            f"{name} must be a non-empty list of {what}, each a non-empty list of numbers; "
            f"got an array of shape {array.shape} and dtype kind {array.dtype.kind!r}"
        )
    if holds_bool(rows):  # NumPy reads [true, 1.5] as [1.0, 1.5]
        raise Unprocessable(f"{name} must hold numbers only; a boolean is not a number")
    return array.astype(np.float64, copy=False)


def written_as_float32(values: np.ndarray) -> bool:
    """Whether JSON numbers (decoded as float64) are float32 values in shortest form.

    True when every value is the float64 reading of its float32's shortest round-trip
    decimal (``0.1`` for float32 0.1, as ``numpy`` and ``orjson`` write float32) and not
    every value is an integer (integers say nothing about the writer's precision, and
    their answers stay float64 as before).

    Parameters
    ----------
    values : ndarray of float64
        The decoded numbers.

    Returns
    -------
    bool
    """
    if values.size == 0 or np.array_equal(values, np.trunc(values)):
        return False
    flat = values.reshape(-1)
    # a few values first: float64 input almost always fails at once, at no cost
    return _shortest_float32(flat[:_FLOAT32_PROBE]) and _shortest_float32(flat)


_FLOAT32_PROBE = 64


def _shortest_float32(values: np.ndarray) -> bool:
    with np.errstate(over="ignore"):
        narrowed = values.astype(np.float32)
    if not np.all(np.isfinite(narrowed)):
        return False
    shortest = orjson.loads(orjson.dumps(narrowed, option=orjson.OPT_SERIALIZE_NUMPY))
    return bool(np.array_equal(np.asarray(shortest, dtype=np.float64), values))


def parse_json(body: bytes, model: type[M]) -> M:
    """Decode a JSON body with orjson and validate it against ``model``.

    Parameters
    ----------
    body : bytes
        The request body.
    model : type of pydantic.BaseModel
        The expected schema.

    Returns
    -------
    model instance

    Raises
    ------
    BadRequest
        If the body is empty or not JSON (orjson refuses NaN and Infinity literals).
    RequestValidationError
        If the document does not match the schema (rendered as the 422 problem).
    """
    return validate_document(load_json(body, f"a JSON {model.__name__} document"), model)


def validate_document(document: Any, model: type[M]) -> M:
    """Validate a decoded document (a JSON body, or one read from another format).

    Raises
    ------
    RequestValidationError
        If the document does not match the schema (rendered as the 422 problem).
    """
    try:
        return model.model_validate(document)
    except ValidationError as exc:
        # inputs are references into the decoded document (no copies); the problem shows
        # only the wrong name of a fixed vocabulary (service.errors)
        errors = exc.errors(include_url=False, include_context=False)
        for error in errors:
            error["loc"] = ("body", *error.get("loc", ()))
        raise RequestValidationError(errors) from exc


def read_npy_header(stream: IO[bytes]) -> tuple[tuple[int, ...], bool, np.dtype[Any]]:
    """Read the header of an ``.npy`` document (versions 1.0 to 3.0) from ``stream``.

    The one reader of untrusted ``.npy`` headers (request bodies and uploaded images):
    the header is bounded in size, parsed without pickles, and its shape checked.

    Parameters
    ----------
    stream : binary file
        Positioned at the magic string; left at the first data byte.

    Returns
    -------
    shape : tuple of int
        The declared shape (non-negative extents).
    fortran_order : bool
        Whether the data are stored column-major.
    dtype : numpy.dtype
        The declared dtype (not yet checked against what the caller accepts).

    Raises
    ------
    ValueError
        If the header is missing, truncated, malformed or of another version.
    """
    try:
        version = np.lib.format.read_magic(stream)
        if version == (1, 0):
            reader = np.lib.format.read_array_header_1_0
        elif version in ((2, 0), (3, 0)):
            # 3.0 differs from 2.0 only by allowing UTF-8 in field names (refused below).
            reader = np.lib.format.read_array_header_2_0
        else:
            raise ValueError(f"unsupported .npy format version {version[0]}.{version[1]}")
        shape, fortran_order, dtype = reader(stream, max_header_size=_NPY_MAX_HEADER)
    except ValueError:
        raise
    except Exception as exc:  # numpy's parser raises EOFError, SyntaxError, TokenError...
        raise ValueError(f"{type(exc).__name__}: {exc}") from None
    if not all(isinstance(extent, int) and extent >= 0 for extent in shape):
        raise ValueError(f"the header declares the shape {shape}; expected non-negative sizes")
    return tuple(shape), bool(fortran_order), dtype


def npy_extent_error(shape: tuple[int, ...], dtype: np.dtype[Any], present: int) -> str | None:
    """What is wrong with ``present`` data bytes after an ``.npy`` header, or None.

    The one rule of ``.npy`` documents from outside (bodies and uploaded stacks): the data
    fill exactly what the header declares, nothing missing and nothing after it.

    Parameters
    ----------
    shape : tuple of int
        The declared shape.
    dtype : numpy.dtype
        The declared dtype.
    present : int
        Bytes after the header.

    Returns
    -------
    str or None
        E.g. ``"declare shape (2, 3) of float64 (48 data bytes) but 5,048 follow the
        header: 5,000 bytes after the array's end"``.
    """
    needed = math.prod(shape) * dtype.itemsize
    if present == needed:
        return None
    declared = f"declare shape {tuple(shape)} of {dtype} ({needed} data bytes)"
    if present < needed:
        return f"{declared} but only {present} data bytes follow the header (truncated)"
    return (
        f"{declared} but {present} bytes follow the header: {present - needed} bytes of "
        "trailing data after the array's end"
    )


def parse_npy(body: bytes, what: str) -> np.ndarray:
    """Read one ``.npy`` document from ``body`` safely (no pickles, header checked).

    Parameters
    ----------
    body : bytes
        The request body.
    what : str
        What the array is, for messages (``"pixels"``, ``"sample BRDFs"``).

    Returns
    -------
    ndarray
        float32 or float64 in native byte order, with the declared shape; read-only when
        no conversion was needed (it is a view of the body).

    Raises
    ------
    BadRequest
        If the body is not a complete version 1.0/2.0 ``.npy`` document.
    Unprocessable
        If its dtype is not float32 or float64.
    """
    expected = f"expected an .npy file (numpy.save) of {what} as float32 or float64"
    if not body:
        raise BadRequest(f"the request body is empty; {expected}")
    stream = io.BytesIO(body)
    try:
        shape, fortran_order, dtype = read_npy_header(stream)
    except ValueError as exc:
        raise BadRequest(
            f"the request body is not a valid .npy document ({exc}); {expected}"
        ) from exc
    if dtype.hasobject or dtype.fields is not None or dtype.subdtype is not None:
        raise Unprocessable(f"the .npy {what} have dtype {dtype}; {expected}")
    if dtype.newbyteorder("=") not in _ACCEPTED_DTYPES and dtype not in _ACCEPTED_DTYPES:
        raise Unprocessable(f"the .npy {what} have dtype {dtype.str} ({dtype}); {expected}")
    count = 1
    for extent in shape:
        count *= int(extent)
    offset = stream.tell()
    wrong = npy_extent_error(shape, dtype, len(body) - offset)
    if wrong:
        raise BadRequest(f"the .npy {what} {wrong}; {expected}")
    array = np.frombuffer(body, dtype=dtype, count=count, offset=offset)
    array = array.reshape(shape, order="F" if fortran_order else "C")
    if not dtype.isnative:
        array = array.astype(dtype.newbyteorder("="))
    return array


def _parse_accept(header: str) -> list[tuple[str, float]]:
    ranges = []
    for part in header.split(","):
        fields = [f.strip() for f in part.split(";")]
        media = fields[0].lower()
        if not media:
            continue
        quality = 1.0
        for param in fields[1:]:
            name, _, value = param.partition("=")
            if name.strip().lower() == "q":
                try:
                    quality = float(value)
                except ValueError:
                    quality = 0.0
        ranges.append((media, quality))
    return ranges


def _quality(media: str, ranges: Sequence[tuple[str, float]]) -> float:
    """Quality of ``media`` under ``ranges``: the most specific matching range decides."""
    kind = media.split("/", 1)[0]
    best_specificity, best_quality = -1, 0.0
    for candidate, quality in ranges:
        if candidate == media:
            specificity = 2
        elif candidate == f"{kind}/*":
            specificity = 1
        elif candidate == "*/*":
            specificity = 0
        else:
            continue
        if specificity > best_specificity:
            best_specificity, best_quality = specificity, quality
    return best_quality


def negotiate(request: Request, offers: Sequence[str] = (JSON_MEDIA_TYPE, NPY_MEDIA_TYPE)) -> str:
    """Return the media type of ``offers`` the ``Accept`` header prefers.

    Parameters
    ----------
    request : Request
        The request.
    offers : sequence of str
        The representations the endpoint can produce, the default first.

    Returns
    -------
    str
        The chosen media type (the first offer when ``Accept`` is absent or ties).

    Raises
    ------
    NotAcceptable
        If ``Accept`` rules out every offer.
    """
    header = request.headers.get("accept", "").strip()
    if not header:
        return offers[0]
    ranges = _parse_accept(header)
    best, best_quality = None, 0.0
    for offer in offers:
        quality = _quality(offer, ranges)
        if quality > best_quality:
            best, best_quality = offer, quality
    if best is None:
        raise NotAcceptable(
            f"cannot produce any of the types accepted by 'Accept: {header}'; this endpoint "
            f"offers {', '.join(offers)}"
        )
    return best


class NpyResponse(Response):
    """An ``.npy`` answer sent as two pieces: its header, then the array's bytes as they are.

    Joining them into one body copied the whole answer (3.6 MB for 10,000 pixels on 90
    angles: as long as the estimate itself); the array (a fresh result, or a cached value,
    which is never written) is sent from its own memory. ``Content-Length`` is the sum.
    """

    media_type = NPY_MEDIA_TYPE

    def __init__(
        self, array: np.ndarray, status_code: int = 200, headers: Mapping[str, str] | None = None
    ) -> None:
        header, self.data = npy_parts(array)
        super().__init__(content=header, status_code=status_code, headers=dict(headers or {}))
        self.headers["content-length"] = str(len(header) + self.data.nbytes)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        await send(
            {"type": "http.response.start", "status": self.status_code, "headers": self.raw_headers}
        )
        await send({"type": "http.response.body", "body": self.body, "more_body": True})
        await send({"type": "http.response.body", "body": self.data, "more_body": False})
        if self.background is not None:
            await self.background()


def npy_response(
    array: np.ndarray, headers: Mapping[str, str] | None = None, status_code: int = 200
) -> Response:
    """Return ``array`` as an ``application/x-npy`` response (`NpyResponse`)."""
    return NpyResponse(array, status_code=status_code, headers=headers)


def immutable_response(
    request: Request, identity: str, media: str, build: Callable[[], Response]
) -> Response:
    """Answer a GET of an immutable, content-addressed array representation.

    Sets a strong ``ETag`` (the object's id and the representation) and ``Vary: Accept``;
    answers ``304 Not Modified`` without building the body when ``If-None-Match`` names it
    (`service.conditional.conditional_response`).

    Parameters
    ----------
    request : Request
        The request (its ``If-None-Match`` header).
    identity : str
        The object's content id.
    media : str
        The negotiated media type.
    build : callable
        Builds the full response when it is needed.

    Returns
    -------
    Response
    """
    variant = "npy" if media == NPY_MEDIA_TYPE else "json"
    return conditional_response(request, f'"{identity}.{variant}"', {"Vary": "Accept"}, build)


# -- streamed .npy and .npz ------------------------------------------------------------

#: Bytes of array data per chunk of a streamed encoding.
_CHUNK_BYTES = 1 << 22


def npy_chunks(array: np.ndarray, chunk_bytes: int = _CHUNK_BYTES) -> Iterator[bytes | memoryview]:
    """Yield the ``.npy`` (format 1.0 or 2.0) encoding of an array in chunks.

    Parameters
    ----------
    array : ndarray
        C-contiguous array of a plain dtype.
    chunk_bytes : int
        Size of the data chunks.

    Yields
    ------
    bytes or memoryview
        The header, then the data: read-only views of the array's bytes, not copies (it
        must not change while they are sent).
    """
    array = np.asarray(array, order="C")
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, np.lib.format.header_data_from_array_1_0(array))
    yield header.getvalue()
    data = memoryview(array.reshape(-1).view(np.uint8)).toreadonly()
    for start in range(0, len(data), chunk_bytes):
        yield data[start : start + chunk_bytes]


def npy_length(array: np.ndarray) -> int:
    """The length in bytes of `npy_chunks` of ``array`` (header plus data)."""
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, np.lib.format.header_data_from_array_1_0(array))
    return len(header.getvalue()) + array.nbytes


class _Sink:
    """A write-only byte sink (not seekable: zipfile then writes data descriptors)."""

    def __init__(self) -> None:
        self._parts: list[bytes] = []

    def write(self, data: bytes) -> int:
        self._parts.append(bytes(data))
        return len(data)

    def flush(self) -> None:
        """Nothing to flush: the parts wait for `drain`."""

    def drain(self) -> Iterator[bytes]:
        parts, self._parts = self._parts, []
        yield from parts


def npz_chunks(
    arrays: Mapping[str, np.ndarray], chunk_bytes: int = _CHUNK_BYTES
) -> Iterator[bytes]:
    """Yield an uncompressed ``.npz`` archive of named arrays, streamed.

    Each member ``NAME.npy`` is written piece by piece into a zip stream (ZIP64, data
    descriptors), so neither a temporary file nor a second copy of the arrays is needed.
    `numpy.load` reads the result like any ``.npz``.

    Parameters
    ----------
    arrays : mapping of str to ndarray
        The members.
    chunk_bytes : int
        Size of the data pieces.

    Yields
    ------
    bytes
    """
    sink = _Sink()
    with zipfile.ZipFile(sink, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as archive:  # type: ignore[arg-type]
        for name, array in arrays.items():
            with archive.open(f"{name}.npy", "w", force_zip64=True) as member:
                for chunk in npy_chunks(np.asarray(array), chunk_bytes):
                    member.write(chunk)
                    yield from sink.drain()
            yield from sink.drain()
    yield from sink.drain()


# -- OpenAPI for bodies parsed by the endpoints -------------------------------------------


def body_openapi(model: type[BaseModel], npy_description: str | None = None) -> dict[str, Any]:
    """Return ``openapi_extra`` documenting a JSON body of ``model`` (and optionally .npy).

    Parameters
    ----------
    model : type of pydantic.BaseModel
        The JSON schema of the body (registered as a component).
    npy_description : str, optional
        When given, the body may also be ``application/x-npy``, described by this text.

    Returns
    -------
    dict
        For ``openapi_extra=`` of a route.
    """
    content = json_content(model)
    if npy_description is not None:
        content.update(binary_content(NPY_MEDIA_TYPE, description=npy_description))
    return {"requestBody": {"required": True, "content": content}}
