"""A typed Python client of the BRDF estimation service (HTTP API v1), on httpx.

One method per endpoint of the v1 contract. Arrays go in and out as NumPy arrays,
carried over the wire as ``.npy`` (``application/x-npy``) where the service offers it and
as JSON elsewhere. Connection failures and ``503 Service Unavailable`` are retried with
bounded exponential backoff (tenacity); no other status is (a 4xx is the caller's to fix). Repeating
a request cannot apply it twice: the POSTs that store (registering a rig, training) are
idempotent because ids are derived from the content, so a repeat finds what the first
attempt stored; the other POSTs are pure computations and the GETs are reads. A DELETE is
repeated only when it surely never reached the server (connection refused or timed out):
after a dropped connection it may have been applied, and a repeat would answer 404 for a
success. Every error response is raised as a `ClientError` that carries the RFC 9457
problem document.

Offers:

- `BRDFClient`: the client (a context manager).
- `Stored`: the answer of a registration or training (id, whether it was new, body).
- `ClientError`: an error answer of the service (status, type, title, detail, problem).
- `ServiceUnreachableError`: no answer at all after the retries.
- `NPY_MEDIA_TYPE`, `encode_npy`, `decode_npy`: the ``.npy`` wire format.

Example
-------
>>> with BRDFClient("http://127.0.0.1:8000") as client:  # doctest: +SKIP
...     rig = client.register_rig(definition)
...     estimator = client.train_estimator(rig.id, {"method": "wiener", ...})
...     brdf = client.estimate(estimator.id, pixels)  # (P, m) in, (P, n) out
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any, Self

import httpx
import numpy as np
import tenacity
from numpy.typing import ArrayLike, NDArray

from brdf_client.transfer import (
    ImageInput,
    ImageResult,
    Part,
    image_parts,
    result_from_response,
    stack_body,
)
from brdf_client.wire import (
    JSON_MEDIA_TYPE,
    NPY_MEDIA_TYPE,
    decode_npy,
    dumps_json,
    encode_npy,
    loads_json,
    media_type,
)

__all__ = [
    "NPY_MEDIA_TYPE",
    "BRDFClient",
    "ClientError",
    "ServiceUnreachableError",
    "Stored",
    "decode_npy",
    "encode_npy",
]

#: Transport errors after which the request surely did not reach the server.
_UNSENT_ERRORS = (httpx.ConnectError, httpx.ConnectTimeout)
#: The server closed a (kept-alive) connection without answering: the request may have
#: been applied. Retried for every method but DELETE (see the module docstring).
_DROPPED_ERRORS = (httpx.RemoteProtocolError,)
#: Methods whose repeat after an applied attempt would answer differently (404).
_NOT_REPEATED_WHEN_DROPPED = frozenset({"DELETE"})
_RETRIED_STATUS = 503
#: How image stacks are sent (`BRDFClient.estimate_images`).
_TRANSFERS = ("auto", "body", "multipart")
#: Upper bound of one backoff delay, seconds (also caps a server's Retry-After).
_MAX_DELAY_S = 10.0


class ClientError(Exception):
    """An error answer of the service, with its RFC 9457 problem document.

    Attributes
    ----------
    status : int
        The HTTP status code.
    title : str
        Short summary of the kind of problem.
    detail : str
        What was wrong and what was expected, as the service explained it.
    type : str
        The problem type URI (``"about:blank"`` when the body was not a problem document).
    problem : dict
        The whole problem document (extension members included).
    """

    def __init__(self, status: int, title: str, detail: str, type: str, problem: dict) -> None:
        super().__init__(f"{status} {title}: {detail}")
        self.status = status
        self.title = title
        self.detail = detail
        self.type = type
        self.problem = problem

    @classmethod
    def from_response(cls, response: httpx.Response) -> ClientError:
        """Build the error from an error response (problem+json or anything else)."""
        problem: dict = {}
        try:
            parsed = loads_json(response.content)
        except ValueError:
            parsed = None
        if isinstance(parsed, dict):
            problem = parsed
        title = str(problem.get("title") or response.reason_phrase or "HTTP error")
        detail = problem.get("detail")
        if detail is None:
            detail = response.text[:1000] if not problem else ""
        return cls(
            status=response.status_code,
            title=title,
            detail=str(detail),
            type=str(problem.get("type", "about:blank")),
            problem=problem,
        )


class ServiceUnreachableError(ConnectionError):
    """The service did not answer: every attempt failed to connect or was dropped."""


@dataclass(frozen=True)
class Stored:
    """The answer of registering a rig or training an estimator.

    Attributes
    ----------
    id : str
        The content-derived id of the stored object.
    created : bool
        True when this request stored it (201), False when it was already stored (200).
        After a dropped connection was retried it may read False although the dropped
        attempt was the one that stored it; the id and the body are the same either way.
    body : dict
        The whole response body (the stored object's representation).
    """

    id: str
    created: bool
    body: dict = field(repr=False)


def _retry_after_s(response: httpx.Response) -> float:
    """A response's ``Retry-After`` in seconds; 0 when absent or an HTTP-date."""
    try:
        seconds = float(response.headers.get("retry-after", ""))
    except ValueError:
        return 0.0
    return seconds if np.isfinite(seconds) else _MAX_DELAY_S


class _BusyError(Exception):
    """A 503 answer, raised inside the retry loop so that tenacity retries it."""

    def __init__(self, response: httpx.Response) -> None:
        super().__init__(f"503 {response.reason_phrase}")
        self.response = response


def _retried(method: str) -> Callable[[BaseException], bool]:
    """Which failures of a ``method`` request are repeated (see the module docstring)."""

    def retried(error: BaseException) -> bool:
        if isinstance(error, (_BusyError, *_UNSENT_ERRORS)):
            return True
        return isinstance(error, _DROPPED_ERRORS) and method not in _NOT_REPEATED_WHEN_DROPPED

    return retried


def _stored_from(response: httpx.Response) -> Stored:
    """`Stored` from a 200 (already stored) or 201 (created) answer."""
    payload = loads_json(response.content)
    return Stored(id=payload["id"], created=response.status_code == 201, body=payload)


class BRDFClient:
    """Client of the BRDF estimation service (API v1).

    Parameters
    ----------
    base_url : str
        Root URL of the service, e.g. ``"http://127.0.0.1:8000"`` (without ``/v1``).
    api_key : str, optional
        Sent as ``Authorization: Bearer <api_key>`` on every request when given.
    timeout : float
        Seconds to wait for connecting, reading and writing, per attempt.
    retries : int
        How many times a request is repeated after a connection failure or a 503
        (so at most ``retries + 1`` attempts). 0 disables retrying.
    backoff : float
        First delay between attempts, seconds; it doubles with each attempt, up to 10 s.
        A 503's ``Retry-After`` (in seconds) is honoured within the same cap.
    transport : httpx.BaseTransport, optional
        Custom transport (e.g. ``httpx.HTTPTransport(retries=..., local_address=...)``
        or ``httpx.HTTPTransport(uds=...)`` for a Unix socket).

    Notes
    -----
    The client keeps one connection pool; use it as a context manager or call `close`.
    """

    def __init__(
        self,
        base_url: str,
        api_key: str | None = None,
        timeout: float = 30.0,
        retries: int = 3,
        backoff: float = 0.1,
        transport: httpx.BaseTransport | None = None,
    ) -> None:
        if retries < 0:
            raise ValueError(f"retries must be >= 0, got {retries}")
        if backoff < 0:
            raise ValueError(f"backoff must be >= 0 seconds, got {backoff}")
        headers = {"User-Agent": "brdf-client/1"}
        if api_key is not None:
            headers["Authorization"] = f"Bearer {api_key}"
        self.retries = retries
        self.backoff = backoff
        self._http = httpx.Client(
            base_url=base_url.rstrip("/"),
            headers=headers,
            timeout=timeout,
            transport=transport,
        )

    @property
    def base_url(self) -> str:
        """The service's root URL."""
        return str(self._http.base_url).rstrip("/")

    # -- lifecycle ---------------------------------------------------------------------

    def close(self) -> None:
        """Close the connection pool."""
        self._http.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()

    # -- transport ---------------------------------------------------------------------

    def _wait(self, state: tenacity.RetryCallState) -> float:
        """Seconds before the next attempt: backoff doubling per attempt, or Retry-After."""
        delay = self.backoff * 2 ** (state.attempt_number - 1)
        error = state.outcome.exception() if state.outcome is not None else None
        if isinstance(error, _BusyError):
            delay = max(delay, _retry_after_s(error.response))
        return min(delay, _MAX_DELAY_S)

    def _unreachable(self, method: str, path: str, error: Exception) -> ServiceUnreachableError:
        return ServiceUnreachableError(
            f"{method} {self._http.base_url}{path} failed after {self.retries + 1} "
            f"attempts: {error}"
        )

    def _request(
        self,
        method: str,
        path: str,
        *,
        json: Any = None,
        content: bytes | None = None,
        headers: Mapping[str, str] | None = None,
        params: Mapping[str, Any] | None = None,
        expect: tuple[int, ...] = (200,),
        files: list[Part] | None = None,
        data: Mapping[str, Any] | None = None,
    ) -> httpx.Response:
        """Send one request with retries; return the response or raise `ClientError`."""
        request_headers = dict(headers or {})
        if json is not None:
            content = dumps_json(json)
            request_headers.setdefault("Content-Type", JSON_MEDIA_TYPE)
        query = {key: value for key, value in (params or {}).items() if value is not None}

        def attempt() -> httpx.Response:
            response = self._http.request(
                method,
                path,
                content=content,
                headers=request_headers,
                params=query,
                files=files,
                data=data,
            )
            if response.status_code == _RETRIED_STATUS:
                raise _BusyError(response)
            return response

        retrying = tenacity.Retrying(
            stop=tenacity.stop_after_attempt(self.retries + 1),
            wait=self._wait,
            retry=tenacity.retry_if_exception(_retried(method)),
            sleep=time.sleep,
            reraise=True,
        )
        try:
            response = retrying(attempt)
        except _BusyError as busy:  # still 503 on the last attempt
            response = busy.response
        except _DROPPED_ERRORS as error:
            if method in _NOT_REPEATED_WHEN_DROPPED:
                raise ServiceUnreachableError(
                    f"{method} {self._http.base_url}{path}: the connection dropped "
                    f"without an answer, so it may have been applied; not repeated "
                    f"(a repeat would answer 404): {error}"
                ) from error
            raise self._unreachable(method, path, error) from error
        except _UNSENT_ERRORS as error:
            raise self._unreachable(method, path, error) from error
        if response.status_code not in expect:
            raise ClientError.from_response(response)
        return response

    def _json(self, method: str, path: str, **kwargs: Any) -> Any:
        return loads_json(self._request(method, path, **kwargs).content)

    def _npy(self, method: str, path: str, **kwargs: Any) -> NDArray[Any]:
        headers = {"Accept": NPY_MEDIA_TYPE, **kwargs.pop("headers", {})}
        response = self._request(method, path, headers=headers, **kwargs)
        if media_type(response.headers.get("content-type")) != NPY_MEDIA_TYPE:
            raise ClientError(
                status=response.status_code,
                title="Unexpected media type",
                detail=(
                    f"expected a {NPY_MEDIA_TYPE} body from {method} {path}, "
                    f"got {response.headers.get('content-type')!r}"
                ),
                type="about:blank",
                problem={},
            )
        return decode_npy(response.content)

    def _stored(self, path: str, body: Mapping[str, Any]) -> Stored:
        return _stored_from(self._request("POST", path, json=body, expect=(200, 201)))

    # -- health --------------------------------------------------------------------------

    def health(self) -> dict:
        """``GET /v1/health``: liveness. Returns the body."""
        return self._json("GET", "/v1/health")

    def ready(self) -> dict:
        """``GET /v1/ready``: readiness (storage open). Raises `ClientError` when not ready."""
        return self._json("GET", "/v1/ready")

    # -- rigs ----------------------------------------------------------------------------

    def register_rig(self, definition: Mapping[str, Any]) -> Stored:
        """``POST /v1/rigs``: register a rig (idempotent by content).

        Parameters
        ----------
        definition : mapping
            The rig as docs/http.md, 'Rigs' writes it (``view_deg``, ``angles_deg``,
            ``sensitivity``, ``illuminations``, optional ``label``).

        Returns
        -------
        Stored
            The rig's id, whether it was new, and its representation.
        """
        return self._stored("/v1/rigs", definition)

    def list_rigs(self, limit: int | None = None, offset: int | None = None) -> dict:
        """``GET /v1/rigs``: one page of the stored rigs (the service's page body)."""
        return self._json("GET", "/v1/rigs", params={"limit": limit, "offset": offset})

    def get_rig(self, rig_id: str) -> dict:
        """``GET /v1/rigs/{rig_id}``: the stored rig."""
        return self._json("GET", f"/v1/rigs/{rig_id}")

    def delete_rig(self, rig_id: str, cascade: bool = False) -> None:
        """``DELETE /v1/rigs/{rig_id}``; with ``cascade`` its estimators go too."""
        params = {"cascade": "true"} if cascade else None
        self._request("DELETE", f"/v1/rigs/{rig_id}", params=params, expect=(200, 204))

    def system_matrix(self, rig_id: str) -> NDArray[np.float64]:
        """``GET /v1/rigs/{rig_id}/system-matrix``: the rig's H, shape (m, n)."""
        return self._npy("GET", f"/v1/rigs/{rig_id}/system-matrix")

    def simulate(self, rig_id: str, request: Mapping[str, Any]) -> NDArray[np.float64]:
        """``POST /v1/rigs/{rig_id}/simulate``: pixel values for BRDFs or model parameters.

        Parameters
        ----------
        rig_id : str
            The rig.
        request : mapping
            The simulation request (BRDFs on the rig's grid or a model and its
            parameters, optional noise and seed), as the service documents it.

        Returns
        -------
        (P, m) ndarray
            The simulated pixel values, received as ``.npy`` (`simulate_json` also gives
            the BRDFs and parameters of a model request).
        """
        return self._npy("POST", f"/v1/rigs/{rig_id}/simulate", json=dict(request))

    def simulate_json(self, rig_id: str, request: Mapping[str, Any]) -> dict:
        """``POST /v1/rigs/{rig_id}/simulate`` answered as JSON; returns the body.

        The body has ``pixels`` (P, m) and, for a model request, the BRDFs on the grid
        and the parameters of every pixel vector, as lists.
        """
        return self._json("POST", f"/v1/rigs/{rig_id}/simulate", json=dict(request))

    # -- estimators ----------------------------------------------------------------------

    def train_estimator(self, rig_id: str, request: Mapping[str, Any]) -> Stored:
        """``POST /v1/rigs/{rig_id}/estimators``: train (idempotent by content).

        Parameters
        ----------
        rig_id : str
            The rig the estimator is for.
        request : mapping
            ``{"method": ..., "samples": ..., "noise": ...}`` as docs/http.md, 'Estimators' writes
            it; ``samples["brdfs"]`` may be an (N, n) ndarray.

        Returns
        -------
        Stored
            The estimator's id, whether it was new, and its representation.
        """
        return self._stored(f"/v1/rigs/{rig_id}/estimators", request)

    def train_estimator_from_brdfs(
        self,
        rig_id: str,
        brdfs: ArrayLike,
        method: str = "wiener",
        noise: Mapping[str, float] | None = None,
    ) -> Stored:
        """``POST /v1/rigs/{rig_id}/estimators`` with the sample BRDFs as ``.npy``.

        For sample sets too large for JSON; the same training as `train_estimator` with
        ``{"samples": {"brdfs": ...}}``, and the same id.

        Parameters
        ----------
        rig_id : str
            The rig the estimator is for.
        brdfs : (N, n) array_like
            Sample BRDFs on the rig's grid (luminance factors), float32 or float64.
        method : str
            ``inverse``, ``pseudo_inverse``, ``wiener`` or ``wiener_affine``.
        noise : mapping, optional
            ``{"relative": r}`` or ``{"sigma": s}`` (a full covariance needs JSON).

        Returns
        -------
        Stored
            The estimator's id, whether it was new, and its representation.
        """
        params: dict[str, Any] = {"method": method}
        if noise:
            unknown = set(noise) - {"relative", "sigma"}
            if unknown or len(noise) != 1:
                raise ValueError(
                    "noise for .npy training must be {'relative': r} or {'sigma': s}, got "
                    f"{dict(noise)!r} (send a covariance with train_estimator as JSON)"
                )
            ((kind, value),) = noise.items()
            params[f"noise_{kind}"] = float(value)
        samples = np.asarray(brdfs)
        if samples.dtype not in (np.float32, np.float64):
            samples = samples.astype(np.float64)
        response = self._request(
            "POST",
            f"/v1/rigs/{rig_id}/estimators",
            content=encode_npy(samples),
            headers={"Content-Type": NPY_MEDIA_TYPE},
            params=params,
            expect=(200, 201),
        )
        return _stored_from(response)

    def list_estimators(
        self, rig_id: str, limit: int | None = None, offset: int | None = None
    ) -> dict:
        """``GET /v1/rigs/{rig_id}/estimators``: one page of the rig's estimators."""
        return self._json(
            "GET", f"/v1/rigs/{rig_id}/estimators", params={"limit": limit, "offset": offset}
        )

    def get_estimator(self, estimator_id: str) -> dict:
        """``GET /v1/estimators/{estimator_id}``: the estimator with its predicted error."""
        return self._json("GET", f"/v1/estimators/{estimator_id}")

    def delete_estimator(self, estimator_id: str) -> None:
        """``DELETE /v1/estimators/{estimator_id}``."""
        self._request("DELETE", f"/v1/estimators/{estimator_id}", expect=(200, 204))

    def estimator_matrix(self, estimator_id: str) -> NDArray[np.float64]:
        """``GET /v1/estimators/{estimator_id}/matrix``: the estimator's W, shape (n, m)."""
        return self._npy("GET", f"/v1/estimators/{estimator_id}/matrix")

    def estimator_matrix_json(self, estimator_id: str) -> dict:
        """``GET /v1/estimators/{estimator_id}/matrix`` as JSON: ``W``, ``b``, ``angles_deg``."""
        return self._json("GET", f"/v1/estimators/{estimator_id}/matrix")

    def estimate(self, estimator_id: str, pixels: ArrayLike) -> NDArray[np.floating]:
        """``POST /v1/estimators/{estimator_id}/estimate`` over ``.npy``.

        Parameters
        ----------
        estimator_id : str
            The estimator.
        pixels : (P, m) array_like
            Pixel vectors, float32 or float64 (float32 is sent as is).

        Returns
        -------
        (P, n) ndarray
            The estimated BRDFs on the estimator's grid.
        """
        values = np.asarray(pixels)
        if values.dtype not in (np.float32, np.float64):
            values = values.astype(np.float64)
        return self._npy(
            "POST",
            f"/v1/estimators/{estimator_id}/estimate",
            content=encode_npy(values),
            headers={"Content-Type": NPY_MEDIA_TYPE},
        )

    def estimate_json(self, estimator_id: str, pixels: ArrayLike) -> dict:
        """``POST /v1/estimators/{estimator_id}/estimate`` as JSON; returns the body.

        The body has ``estimator_id``, ``angles_deg`` and ``brdf`` (P, n) as lists.
        """
        return self._json(
            "POST",
            f"/v1/estimators/{estimator_id}/estimate",
            json={"pixels": np.asarray(pixels, dtype=np.float64)},
        )

    # -- images (service/images/transfer.py builds the parts and decodes the answers) ------

    def _post_images(
        self,
        path: str,
        form: Mapping[str, Any],
        images: ImageInput | Sequence[ImageInput],
        dark: ImageInput | Sequence[ImageInput] | None,
        white: ImageInput | Sequence[ImageInput] | None,
        transfer: str,
    ) -> ImageResult:
        """POST an image request: the stack as the body (options in the query) or a form.

        ``transfer``: ``"body"`` sends one stack (multi-page TIFF or ``.npy``) as the
        request body, which the server writes to disk as it arrives; ``"multipart"`` sends
        a form (file parts and fields); ``"auto"`` the body when it can (one stack, no
        dark or white frames), else the form.
        """
        if transfer not in _TRANSFERS:
            raise ValueError(f"transfer must be one of {', '.join(_TRANSFERS)}, got {transfer!r}")
        fields = {key: value for key, value in form.items() if value is not None}
        if transfer != "multipart" and dark is None and white is None:
            with stack_body(images) as body:
                if body is not None:
                    headers = {"Content-Type": body.media_type, "Content-Length": str(body.length)}
                    response = self._request(
                        "POST", path, content=body.content, headers=headers, params=fields
                    )
                    return result_from_response(response)
        if transfer == "body":
            raise ValueError(
                "transfer='body' needs one stack (a multi-page TIFF or .npy path, its bytes, or "
                "an (m, H, W[, C]) array) and no dark or white frames; use 'multipart'"
            )
        with image_parts(images=images, dark=dark, white=white) as files:
            response = self._request("POST", path, files=files, data=fields)
        angles = fields.get("angles_deg")
        return result_from_response(
            response, [float(a) for a in angles.split(",")] if angles else None
        )

    def create_object(
        self,
        estimator_id: str,
        images: ImageInput | Sequence[ImageInput],
        *,
        dark: ImageInput | Sequence[ImageInput] | None = None,
        white: ImageInput | Sequence[ImageInput] | None = None,
        label: str | None = None,
        white_reflectance: float | None = None,
    ) -> Stored:
        """``POST /v1/objects``: store an image stack as an object to look at.

        Parameters
        ----------
        estimator_id : str
            The estimator that looks at it.
        images, dark, white, white_reflectance
            As in `estimate_images` (sent as a multipart form).
        label : str, optional
            Free label (the first upload's is kept).

        Returns
        -------
        Stored
            ``created`` is False when the same upload was stored before (its id is a
            content hash); ``body`` is the object's metadata.
        """
        fields = {
            key: value
            for key, value in {
                "estimator_id": estimator_id,
                "label": label,
                "white_reflectance": white_reflectance,
            }.items()
            if value is not None
        }
        with image_parts(images=images, dark=dark, white=white) as files:
            response = self._request(
                "POST", "/v1/objects", files=files, data=fields, expect=(200, 201)
            )
        return _stored_from(response)

    def get_object(self, object_id: str) -> dict:
        """``GET /v1/objects/{object_id}``: the object's metadata."""
        return self._json("GET", f"/v1/objects/{object_id}")

    def delete_object(self, object_id: str) -> None:
        """``DELETE /v1/objects/{object_id}``: the object and its chunks."""
        self._request("DELETE", f"/v1/objects/{object_id}", expect=(200, 204))

    def estimate_images(
        self,
        estimator_id: str,
        images: ImageInput | Sequence[ImageInput],
        *,
        dark: ImageInput | Sequence[ImageInput] | None = None,
        white: ImageInput | Sequence[ImageInput] | None = None,
        white_reflectance: float | None = None,
        format: str = "npy",
        angles_deg: Sequence[float] | None = None,
        transfer: str = "auto",
    ) -> ImageResult:
        """``POST /v1/estimators/{estimator_id}/estimate/images``.

        Parameters
        ----------
        estimator_id : str
            The estimator.
        images : path, bytes or ndarray, or a sequence of them
            The m images in illumination order, one multi-page TIFF, or one stack
            ``(m, H, W[, C])`` (arrays go as ``.npy``). Files are streamed from disk.
        dark, white : same forms, optional
            Dark frame(s) (1 or m) and white-target frames (m) for flat-field.
        white_reflectance : float, optional
            Luminance factor of the white target (the server's default is 1).
        format : {"npy", "tiff", "npz", "coefficients", "parameters"}
            The output (``coefficients`` for linear, ``parameters`` for model-fit
            estimators).
        angles_deg : sequence of float, optional
            Subset of grid angles.
        transfer : {"auto", "body", "multipart"}
            ``body``: one stack (multi-page TIFF or ``.npy``) as the request body, options
            in the query (fastest: the server writes it to disk as it arrives);
            ``multipart``: a form; ``auto``: the body when the images are one stack and
            there are no dark or white frames, else the form.

        Returns
        -------
        brdf_client.transfer.ImageResult
            ``.decode()`` gives the ``(H, W, [C,] k)`` array (npy) or the npz's arrays.
        """
        angles = None if angles_deg is None else ",".join(f"{float(a):.17g}" for a in angles_deg)
        form = {"format": format, "white_reflectance": white_reflectance, "angles_deg": angles}
        return self._post_images(
            f"/v1/estimators/{estimator_id}/estimate/images", form, images, dark, white, transfer
        )

    def relight(
        self,
        estimator_id: str,
        images: ImageInput | Sequence[ImageInput],
        targets: Sequence[Mapping[str, Any]],
        *,
        dark: ImageInput | Sequence[ImageInput] | None = None,
        white: ImageInput | Sequence[ImageInput] | None = None,
        white_reflectance: float | None = None,
        format: str = "png",
        scale: float | None = None,
        transfer: str = "auto",
    ) -> ImageResult:
        """``POST /v1/estimators/{estimator_id}/relight``.

        Parameters
        ----------
        estimator_id : str
            The estimator.
        images, dark, white, white_reflectance, transfer
            As in `estimate_images`.
        targets : sequence of mapping
            Illuminations in the rig's JSON forms.
        format : {"png", "tiff", "npy"}
            16-bit PNG (a zip of them for several targets), float32 TIFF (one page per
            target) or ``(T, H, W[, C])`` float32 ``.npy``.
        scale : float, optional
            Factor before quantising to 16-bit PNG (the server's default is 1).

        Returns
        -------
        brdf_client.transfer.ImageResult
        """
        form = {
            "targets": dumps_json(list(targets)).decode(),
            "format": format,
            "white_reflectance": white_reflectance,
            "scale": scale,
        }
        return self._post_images(
            f"/v1/estimators/{estimator_id}/relight", form, images, dark, white, transfer
        )
