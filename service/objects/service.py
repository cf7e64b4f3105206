"""The work behind the object endpoints: store a capture once, then look at it.

An object is the normalised stack of one upload (`service.images.service.normalised_stack`:
dark-subtracted, flat-fielded, in the rig's pixel units) with the estimator that looks at
it. Its pixels are kept as a deep-zoom pyramid of chunked Zarr arrays
(`service.storage.chunks`), one array per level, ``(h, w, C, m)`` in 256 x 256 tiles
(level ``max_level`` full resolution, each level below the 2 x 2 mean of the one above);
its row in the store holds the metadata and every chunk's SHA-256.

Offers:

- `LoadedObject`, `load_object(store, chunks, objects, cache, rigs, object_id)`: an object with
  its opened arrays and its estimator, through a cache (rows are immutable).
- `create_object(...)`: idempotent upload -> (stored, created).
- `list_objects`, `delete_object`, `object_out`.
- `Light`, `parse_light(...)`, `resolve_light(loaded, light)`: the light of a tile request.
- `tile_region(...)`, `render_region(...)`, `encode_image(...)`: relit (or layer) pixels
  of a region of a level, exposed, then encoded as 8/16-bit PNG or float TIFF.
- `pixel(...)`: the BRDF at one pixel with its predicted error.
- `sweep_orphans(store, chunks)`: remove chunk groups no row points at.

Relighting is `models.relighting` (no physics here): for a linear estimator the relit
value of a pixel vector v is ``(H_new W) v + H_new b``, one dot product per pixel.
"""

from __future__ import annotations

import hashlib
import io
import math
from collections import OrderedDict
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from threading import Lock
from typing import TYPE_CHECKING, Any

import imagecodecs
import numpy as np
import pydantic_core
import tifffile
from pydantic import TypeAdapter, ValidationError

from brdf_client.wire import PNG_MEDIA_TYPE, TIFF_MEDIA_TYPE
from models.lights import illumination_from_spec
from models.relighting import relighting_operator
from models.system import system_matrix, white_response
from service.budget import check_time
from service.errors import BadRequest, NotFound, ObjectNotFound, Unprocessable
from service.estimators.service import load_estimator
from service.identity import canonical_json
from service.images.encode import highlight_reference
from service.images.service import (
    ImageContext,
    NormalisedStack,
    Uploads,
    load_context,
    normalised_stack,
    physical_range_warning,
)
from service.intake import image_limits
from service.objects.schemas import TILE_SIZE, ObjectOut, PixelOut
from service.rigs.schemas import Illumination
from service.rigs.service import check_illumination_limits, load_rig
from service.settings import Settings
from service.storage.base import NotFoundError, Store, StoredObject, utc_now
from service.storage.cache import ValueCache
from service.storage.chunks import ChunkStore, new_location

if TYPE_CHECKING:
    from service.catalogue import Catalogue

__all__ = [
    "LIGHT_SHORTHANDS",
    "Light",
    "LoadedObject",
    "create_object",
    "delete_object",
    "encode_image",
    "get_object",
    "level_shape",
    "list_objects",
    "load_object",
    "object_id_of",
    "object_out",
    "parse_light",
    "pixel",
    "render_region",
    "resolve_light",
    "sweep_orphans",
    "tile_region",
]

_ILLUMINATION: TypeAdapter[Any] = TypeAdapter(Illumination)
#: Query parameters that spell a light without JSON, and the form each builds.
LIGHT_SHORTHANDS = {
    "source_array": ("centre_deg", "distance_cm", "count", "spacing_cm", "intensity", "anisotropy"),
    "point": ("x_cm", "z_cm", "intensity", "anisotropy"),
    "distant": ("theta_deg", "irradiance"),
}
_FLOAT16_MAX = float(np.finfo(np.float16).max)
_SAMPLE_PIXELS = 20_000
_OPERATOR_CACHE = 64
#: Auto exposure of a light is measured on the pyramid level of at most 2**8 = 256 pixels
#: a side (one chunk, read once per object; a damaged chunk elsewhere spoils no other
#: tile), on at most `_SAMPLE_PIXELS` of its pixels, or `_FIT_SAMPLE_PIXELS` for
#: estimators that fit or weigh each pixel. Its pixels are 2 x 2 means of the level above:
#: highlights smaller than a pixel of it weigh less (they may clip a little more).
_EXPOSURE_LEVEL = 8
_FIT_SAMPLE_PIXELS = 4096
#: Pixels rendered at once (a 256 x 256 tile is one band).
_BAND_PIXELS = 1 << 16


def _level_name(level: int) -> str:
    return f"level_{level}"


def max_level_of(width: int, height: int) -> int:
    """Deep-zoom level of full resolution: ceil(log2(max(W, H)))."""
    return max(0, math.ceil(math.log2(max(width, height))))


def level_shape(width: int, height: int, level: int) -> tuple[int, int]:
    """``(w, h)`` of a level: ceil(W / 2^(max_level - level)) and the same for H."""
    factor = 2 ** (max_level_of(width, height) - level)
    return -(-width // factor), -(-height // factor)


def _halve(v: np.ndarray) -> np.ndarray:
    """2 x 2 mean of (h, w, C, m), an odd last row or column repeated (Deep Zoom sizes)."""
    h, w = v.shape[:2]
    if h % 2:
        v = np.concatenate([v, v[-1:]], axis=0)
    if w % 2:
        v = np.concatenate([v, v[:, -1:]], axis=1)
    out = v[0::2, 0::2].astype(np.float32)
    out += v[1::2, 0::2]
    out += v[0::2, 1::2]
    out += v[1::2, 1::2]
    out *= 0.25
    return out


def _pyramid(v: np.ndarray, dtype: np.dtype[Any]) -> Iterator[tuple[str, np.ndarray, tuple]]:
    """Every level from full resolution down to 1 x 1, in tiles (chunks of all C, m)."""
    height, width, channels, m = v.shape
    level = max_level_of(width, height)
    current = v
    while True:
        yield (
            _level_name(level),
            current.astype(dtype, copy=False),
            (TILE_SIZE, TILE_SIZE, channels, m),
        )
        if level == 0:
            return
        current = _halve(current)
        level -= 1


def object_id_of(estimator_id: str, v: np.ndarray) -> str:
    """Content id of an object: SHA-256 of its estimator id, shape, dtype and values.

    Parameters
    ----------
    estimator_id : str
        The estimator.
    v : (H, W, C, m) ndarray
        The normalised stack as stored.

    Returns
    -------
    str
        64 hex digits.
    """
    digest = hashlib.sha256()
    digest.update(
        canonical_json({"estimator_id": estimator_id, "shape": list(v.shape), "dtype": v.dtype.str})
    )
    digest.update(memoryview(np.ascontiguousarray(v)).cast("B"))
    return digest.hexdigest()


# -- loaded objects ------------------------------------------------------------------------


@dataclass(frozen=True)
class Light:
    """The light of a tile request in its canonical JSON form (an illumination)."""

    spec: dict[str, Any]

    @property
    def key(self) -> str:
        """Canonical JSON text of the light (identity of a rendering)."""
        return canonical_json(self.spec).decode()


@dataclass
class LoadedObject:
    """An object ready to render: its row, its opened levels and its estimator.

    Attributes
    ----------
    stored : StoredObject
        The row.
    context : ImageContext
        The estimator (W, b or a model fit) with the rig's H and sensitivities.
    levels : dict of int to zarr.Array
        The pyramid, by deep-zoom level; every read verified against the row's checksums.
    illuminations : tuple of Light
        The rig's illuminations (the first is the default light).
    error_std : (n,) ndarray or None
        The estimator's predicted error standard deviation per angle.
    """

    stored: StoredObject
    context: ImageContext
    levels: dict[int, Any]
    illuminations: tuple[Light, ...]
    error_std: np.ndarray | None
    _operators: OrderedDict[str, tuple[np.ndarray, np.ndarray, float]] = field(
        default_factory=OrderedDict, repr=False
    )
    _references: OrderedDict[str, float] = field(default_factory=OrderedDict, repr=False)
    _sample: np.ndarray | None = field(default=None, repr=False)
    _lock: Lock = field(default_factory=Lock, repr=False)

    @property
    def default_light(self) -> Light:
        """The rig's first illumination."""
        return self.illuminations[0]

    @property
    def width(self) -> int:
        """Full-resolution width."""
        return int(self.stored.metadata["width"])

    @property
    def height(self) -> int:
        """Full-resolution height."""
        return int(self.stored.metadata["height"])

    @property
    def max_level(self) -> int:
        """Level of full resolution."""
        return int(self.stored.metadata["max_level"])

    def operator(self, light: Light) -> tuple[np.ndarray, np.ndarray, float]:
        """``(a, c, white)`` of a light: relit = a . v + c; white = a perfect diffuser's.

        ``a`` is (m,) float32 (``h_new W``), ``c`` a float32 scalar array (``h_new b``),
        ``white`` the relit value of a diffuser of luminance factor 1 (``sum h_new``).
        """
        key = light.key
        with self._lock:
            hit = self._operators.get(key)
            if hit is not None:
                self._operators.move_to_end(key)
                return hit
        h_new = system_matrix(
            [illumination_from_spec(light.spec)], self.context.grid, self.context.sensitivity
        )
        white = float(white_response(h_new)[0])
        if self.context.linear:
            A, c = relighting_operator(h_new, self.context.W, self.context.b)
            value = (A[0].astype(np.float32), np.float32(c[0]), white)
        else:
            value = (h_new[0].astype(np.float32), np.float32(0.0), white)
        with self._lock:
            self._operators[key] = value
            while len(self._operators) > _OPERATOR_CACHE:
                self._operators.popitem(last=False)
        return value

    def diffuser_value(self, light: Light) -> float:
        """A perfect diffuser's relit value under a light (times the largest channel gain)."""
        white = self.operator(light)[2]
        gain = self.context.channel_gain(self.stored.metadata["channels"])
        return white if gain is None else white * float(np.max(gain))

    def auto_reference(self, light: Light) -> float:
        """The relit value that ``scale=auto`` maps to full scale under a light.

        The object's `service.images.encode.highlight_reference` under the light (its
        99.5th percentile of relit values, measured on a sample of the whole object, so
        every tile of one light has the same exposure and highlights stay in range); a
        perfect diffuser's value (times the exposure reference of a stack without white
        frames) when nothing is lit.
        """
        key = light.key
        with self._lock:
            hit = self._references.get(key)
            if hit is not None:
                self._references.move_to_end(key)
                return hit
        sample = self._exposure_sample()
        if not self.context.linear:
            sample = sample[:: max(1, sample.shape[0] // _FIT_SAMPLE_PIXELS)]
        values, white = _relit(self, sample, light)
        reference = highlight_reference(values)
        if reference is None or not reference > 0:
            reference = white * float(self.stored.metadata["exposure_reference"])
        with self._lock:
            self._references[key] = reference
            while len(self._references) > _OPERATOR_CACHE:
                self._references.popitem(last=False)
        return reference

    def _exposure_sample(self) -> np.ndarray:
        """Pixel vectors (S, C, m) float32 of the whole object, read once."""
        if self._sample is None:
            level = min(self.max_level, _EXPOSURE_LEVEL)
            v = np.asarray(self.levels[level][...], dtype=np.float32)  # (h, w, C, m)
            flat = v.reshape(-1, *v.shape[2:])
            self._sample = np.ascontiguousarray(flat[:: max(1, flat.shape[0] // _SAMPLE_PIXELS)])
        return self._sample


def load_object(
    store: Store,
    chunks: ChunkStore,
    objects: ValueCache[Any],
    cache: ValueCache[Any],
    rigs: ValueCache[Any],
    object_id: str,
) -> LoadedObject:
    """Return the object ready to render (loaded once, then from the ``objects`` cache).

    Raises
    ------
    ObjectNotFound
        If no object has this id.
    """

    def load() -> LoadedObject:
        try:
            stored = store.get_object(object_id)
        except NotFoundError:
            raise ObjectNotFound(object_id) from None
        context = load_context(store, cache, rigs, stored.estimator_id)
        group = chunks.open(stored.location, stored.checksums, stored.id)
        levels = {
            level: group[_level_name(level)] for level in range(stored.metadata["max_level"] + 1)
        }
        definition = load_rig(store, rigs, stored.rig_id).definition
        estimator = load_estimator(store, cache, stored.estimator_id).estimator
        error_std = getattr(estimator, "error_std", None)
        return LoadedObject(
            stored=stored,
            context=context,
            levels=levels,
            illuminations=tuple(Light(dict(spec)) for spec in definition["illuminations"]),
            error_std=None if error_std is None else np.asarray(error_std),
        )

    return objects.get_or_load(object_id, load)


# -- create, list, delete ------------------------------------------------------------------


def _plausibility(context: ImageContext, normalised: NormalisedStack) -> list[str]:
    """Warnings about an upload whose BRDFs would be far outside a physical range."""
    if normalised.white or not context.linear:
        return []
    v = normalised.v.reshape(-1, context.m)
    step = max(1, v.shape[0] // _SAMPLE_PIXELS)
    rho = v[::step].astype(np.float64) @ context.W.T + context.b
    warning = physical_range_warning(rho)
    return [warning] if warning else []


def _kind(context: ImageContext) -> str:
    if context.mixture is not None:
        return "mixture"
    return "linear" if context.linear else "model_fit"


def _layers(context: ImageContext) -> list[str]:
    """The tile layers an object offers, by its estimator's kind."""
    if context.mixture is not None:
        return ["relit", "brdf", "class", "uncertainty"]
    if context.model_fit is not None:
        return ["relit", "brdf", *context.model_fit.parameter_names, "residual", "converged"]
    return ["relit", "brdf"]


def _exposure_reference(context: ImageContext, normalised: NormalisedStack) -> float:
    """The object's response relative to a perfect diffuser's (1 with white frames)."""
    if normalised.white:
        return 1.0
    white = white_response(context.H)  # (m,)
    v = normalised.v.reshape(-1, context.m)
    step = max(1, v.shape[0] // _SAMPLE_PIXELS)
    p99 = np.percentile(v[::step], 99.0, axis=0)
    ratios = [p / w for p, w in zip(p99, white, strict=True) if w > 0 and p > 0]
    return float(np.median(ratios)) if ratios else 1.0


def create_object(
    catalogue: Catalogue,
    estimator_id: str,
    uploads: Uploads,
    *,
    label: str | None,
    white_reflectance: float,
) -> tuple[StoredObject, bool]:
    """Normalise an upload and store it as an object, unless the same one is stored.

    The chunks are written under a location unique to this upload before the row is
    stored; the row makes the object visible. If the same object is stored meanwhile
    (another upload of the same content), this upload's chunks are removed.

    Parameters
    ----------
    catalogue : Catalogue
        The store, chunks, caches and settings (whose image limits bound the upload).
    estimator_id : str
        The estimator that looks at the object.
    uploads : Uploads
        The frames (`service.intake.frames`).
    label : str or None
        The object's label.
    white_reflectance : float
        The white target's luminance factor.

    Returns
    -------
    stored : StoredObject
    created : bool
        False when the same object (same estimator and normalised stack) was stored.

    Raises
    ------
    Unprocessable
        If the estimator is not stored.
    """
    store, chunks, cache, settings = (
        catalogue.store,
        catalogue.chunks,
        catalogue.estimators,
        catalogue.settings,
    )
    try:
        context = load_context(store, cache, catalogue.rigs, estimator_id)
    except NotFound as exc:
        raise Unprocessable(
            f"estimator_id {estimator_id!r} names no stored estimator ({exc.detail})",
            estimator_id=estimator_id,
        ) from None
    estimator = load_estimator(store, cache, estimator_id)
    normalised = normalised_stack(
        context,
        uploads,
        white_reflectance=white_reflectance,
        limits=image_limits(settings),
        max_output_values=settings.image_max_output_values,
        tile_pixels=settings.image_tile_pixels,
    )
    v = normalised.v
    dtype = np.dtype(np.float32)
    if settings.object_dtype == "float16" and float(np.max(np.abs(v), initial=0.0)) < _FLOAT16_MAX:
        dtype = np.dtype(np.float16)
    stored_v = v.astype(dtype, copy=False)
    identity = object_id_of(estimator_id, stored_v)
    try:
        return store.get_object(identity), False
    except NotFoundError:
        pass
    height, width, channels, m = v.shape
    levels = max_level_of(width, height) + 1
    metadata = {
        "width": width,
        "height": height,
        "channels": channels,
        "channel_axis": normalised.channel_axis,
        "m": m,
        "dtype": dtype.name,
        "dark": normalised.dark,
        "white": normalised.white,
        "white_reflectance": white_reflectance,
        "tile_size": TILE_SIZE,
        "max_level": levels - 1,
        "method": estimator.estimator.method,
        "kind": _kind(context),
        "layers": _layers(context),
        "exposure_reference": _exposure_reference(context, normalised),
        "warnings": _plausibility(context, normalised),
        "bytes": 0,
    }
    location = new_location(identity)
    try:
        checksums = chunks.write(
            location,
            _pyramid(stored_v, dtype),
            attributes={"brdf_object": identity, "estimator_id": estimator_id, "layout": "h,w,c,m"},
        )
        metadata["bytes"] = int(
            sum(
                level_shape(width, height, level)[0] * level_shape(width, height, level)[1]
                for level in range(levels)
            )
            * channels
            * m
            * dtype.itemsize
        )
        stored, created = store.put_object(
            StoredObject(
                id=identity,
                estimator_id=estimator_id,
                rig_id=estimator.rig_id,
                label=label,
                location=location,
                metadata=metadata,
                checksums=checksums,
                created_at=utc_now(),
            )
        )
    except BaseException:
        chunks.delete(location)
        raise
    if not created:
        chunks.delete(location)
    return stored, created


def list_objects(store: Store, limit: int, offset: int) -> tuple[list[StoredObject], int]:
    """One page of objects (oldest first) and their total."""
    return store.list_objects(limit, offset)


def get_object(store: Store, object_id: str) -> StoredObject:
    """The object's row; `ObjectNotFound` if absent."""
    try:
        return store.get_object(object_id)
    except NotFoundError:
        raise ObjectNotFound(object_id) from None


def delete_object(
    store: Store, chunks: ChunkStore, objects: ValueCache[Any], object_id: str
) -> None:
    """Delete the row (the object disappears at once), then its chunks."""
    try:
        stored = store.delete_object(object_id)
    except NotFoundError:
        raise ObjectNotFound(object_id) from None
    objects.invalidate(object_id)
    chunks.delete(stored.location)


def sweep_orphans(store: Store, chunks: ChunkStore, older_than_s: float = 3600.0) -> list[str]:
    """Remove chunk groups that no object row points at (left by crashed uploads)."""
    referenced: set[str] = set()
    offset = 0
    while True:
        items, total = store.list_objects(500, offset)
        referenced.update(item.location for item in items)
        offset += len(items)
        if not items or offset >= total:
            break
    return chunks.sweep(referenced, older_than_s)


def object_out(stored: StoredObject, base_url: str = "/v1") -> ObjectOut:
    """The response of an object."""
    meta = stored.metadata
    layers = meta.get("layers") or (
        ["relit", "brdf"] if meta.get("kind") == "linear" else ["relit"]
    )
    return ObjectOut(
        **{
            "id": stored.id,
            "label": stored.label,
            "created_at": stored.created_at,
            "estimator_id": stored.estimator_id,
            "rig_id": stored.rig_id,
            "method": meta["method"],
            "width": meta["width"],
            "height": meta["height"],
            "channels": meta["channels"],
            "m": meta["m"],
            "dtype": meta["dtype"],
            "dark": meta["dark"],
            "white": meta["white"],
            "tile_size": meta["tile_size"],
            "max_level": meta["max_level"],
            "layers": layers,
            "exposure_reference": meta["exposure_reference"],
            "warnings": list(meta.get("warnings", [])),
            "tiles": f"{base_url}/objects/{stored.id}/tiles/{{level}}/{{col}}/{{row}}.png",
            "iiif": f"{base_url}/objects/{stored.id}/iiif/default",
            "bytes": meta.get("bytes", 0),
        }
    )


# -- lights ---------------------------------------------------------------------------------


def parse_light(
    light: str | None, shorthand: Mapping[str, str], index: int | None, settings: Settings
) -> Light | None:
    """The light of a request: ``light`` JSON, a shorthand, or a rig illumination's index.

    Parameters
    ----------
    light : str or None
        JSON of one illumination in the rig's forms (``{"source_array": {...}}``,
        ``{"point_sources": [...]}``, ``{"distant": {...}}``, ``{"measured": [...]}``).
    shorthand : mapping of str to str
        Query parameters of `LIGHT_SHORTHANDS` (``centre_deg`` and ``distance_cm`` make a
        source array, ``x_cm`` and ``z_cm`` a point source, ``theta_deg`` a distant light).
    index : int or None
        The rig's illumination of this index (from 0).
    settings : Settings
        Source limits.

    Returns
    -------
    Light or None
        None when nothing is given (the caller uses the rig's first illumination).

    Raises
    ------
    BadRequest
        ``light`` is not JSON, or more than one way of giving the light is used.
    Unprocessable
        The light is not a valid illumination.
    """
    given = [
        name
        for name, present in (
            ("light", light is not None),
            ("illumination", index is not None),
            ("shorthand", bool(shorthand)),
        )
        if present
    ]
    if len(given) > 1:
        raise BadRequest(
            f"the light is given in {len(given)} ways ({', '.join(given)}); give one: light= "
            "JSON, illumination= index, or the parameters of one form (centre_deg, "
            "distance_cm, ...; x_cm, z_cm; theta_deg)"
        )
    if index is not None:
        return Light({"index": index})
    if light is not None:
        try:
            spec = pydantic_core.from_json(light)  # bounded nesting: a ValueError, not a crash
        except ValueError as exc:
            raise BadRequest(
                f"light is not valid JSON ({exc}); expected one illumination in the rig's "
                'forms, e.g. {"source_array": {"centre_deg": 30, "distance_cm": 10}}'
            ) from None
    elif shorthand:
        spec = _shorthand_spec(shorthand)
    else:
        return None
    try:
        validated = _ILLUMINATION.validate_python(spec)
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc'] if not str(p).startswith('~')) or 'light'}: "
            f"{e['msg']}"
            for e in exc.errors(include_url=False)[:5]
        )
        raise Unprocessable(
            f"light is not a valid illumination: {problems}; expected one of the rig's forms "
            '({"source_array": {...}}, {"point_sources": [...]}, {"distant": {...}}, '
            '{"measured": [...]})'
        ) from None
    check_illumination_limits([validated], settings, "light")
    return Light(validated.model_dump(mode="json", exclude_none=True))


def _shorthand_spec(values: Mapping[str, str]) -> dict[str, Any]:
    forms = [
        form
        for form, names in LIGHT_SHORTHANDS.items()
        if {n for n in names if n not in ("intensity", "anisotropy")} & set(values)
    ]
    if len(forms) != 1:
        raise BadRequest(
            f"the light parameters {sorted(values)} do not name one form; expected "
            "centre_deg and distance_cm (a source array, optionally count, spacing_cm, "
            "intensity, anisotropy), x_cm and z_cm (a point source) or theta_deg (distant)"
        )
    form = forms[0]
    extra = set(values) - set(LIGHT_SHORTHANDS[form])
    if extra:
        raise BadRequest(f"the light parameters {sorted(extra)} do not belong to a {form} light")
    body: dict[str, Any] = {}
    for name, text in values.items():
        try:
            body[name] = int(text) if name == "count" else float(text)
        except ValueError:
            raise BadRequest(f"light parameter {name}={text!r} is not a number") from None
    if form == "point":
        return {"point_sources": [body]}
    return {form: body}


def resolve_light(loaded: LoadedObject, light: Light | None) -> Light:
    """The light to render: the given one, a rig illumination by index, or the first."""
    if light is None:
        return loaded.default_light
    if "index" in light.spec:
        index = int(light.spec["index"])
        count = len(loaded.illuminations)
        if not 0 <= index < count:
            raise Unprocessable(
                f"illumination {index} does not exist; the rig has {count} illuminations "
                f"(0 to {count - 1})"
            )
        return loaded.illuminations[index]
    return light


# -- rendering ------------------------------------------------------------------------------


def _check_level(loaded: LoadedObject, level: int) -> tuple[int, int]:
    if not 0 <= level <= loaded.max_level:
        raise NotFound(
            f"level {level} does not exist; object {loaded.stored.id} has levels 0 to "
            f"{loaded.max_level} (full resolution at {loaded.max_level})"
        )
    return level_shape(loaded.width, loaded.height, level)


def tile_region(loaded: LoadedObject, level: int, col: int, row: int) -> tuple[int, int, int, int]:
    """``(x0, y0, x1, y1)`` of a tile in its level; `NotFound` for a tile outside it."""
    width, height = _check_level(loaded, level)
    cols, rows = -(-width // TILE_SIZE), -(-height // TILE_SIZE)
    if not (0 <= col < cols and 0 <= row < rows):
        raise NotFound(
            f"tile ({col}, {row}) is outside level {level}, which has {cols} x {rows} tiles "
            f"(columns 0 to {cols - 1}, rows 0 to {rows - 1}) for {width} x {height} pixels"
        )
    x0, y0 = col * TILE_SIZE, row * TILE_SIZE
    return x0, y0, min(x0 + TILE_SIZE, width), min(y0 + TILE_SIZE, height)


def render_region(
    loaded: LoadedObject,
    level: int,
    box: tuple[int, int, int, int],
    light: Light,
    layer: str = "relit",
    angle_deg: float | None = None,
) -> tuple[np.ndarray, float]:
    """Values of a layer over a region of a level.

    Parameters
    ----------
    loaded : LoadedObject
    level : int
        Deep-zoom level.
    box : (x0, y0, x1, y1)
        The region in the level's pixels.
    light : Light
        The light (for ``relit``).
    layer : {"relit", "brdf"}
        ``relit``: the camera's value under the light (``s l^t rho_hat``, times the rig's
        channel sensitivities); ``brdf``: rho_hat at ``angle_deg``.
    angle_deg : float, optional
        Grid angle of the ``brdf`` layer.

    Returns
    -------
    values : (h, w, C) float32 ndarray
    reference : float
        The value that ``scale=auto`` maps to full scale.

    Raises
    ------
    service.budget.TimeBudgetExceeded
        When the request's time budget runs out (checked before each band of rows).
    """
    x0, y0, x1, y1 = box
    # bands of rows: the temporaries stay one band's, and the time budget is checked
    rows = max(1, _BAND_PIXELS // max(1, x1 - x0))
    values: np.ndarray | None = None
    reference = 1.0
    for top in range(y0, y1, rows):
        check_time()
        bottom = min(y1, top + rows)
        v = np.asarray(loaded.levels[level][top:bottom, x0:x1], dtype=np.float32)
        band, reference = _render_values(loaded, v, light, layer, angle_deg)
        if values is None:
            values = np.empty((y1 - y0, x1 - x0, *band.shape[2:]), dtype=np.float32)
        values[top - y0 : bottom - y0] = band
    if values is None:
        raise NotFound(f"the region {box} of level {level} is empty")
    return values, reference


def _render_values(
    loaded: LoadedObject,
    v: np.ndarray,
    light: Light,
    layer: str,
    angle_deg: float | None,
) -> tuple[np.ndarray, float]:
    """`render_region` of the pixel vectors ``v`` (h, w, C, m) float32 of one band."""
    meta = loaded.stored.metadata
    if layer == "relit":
        return _relit(loaded, v, light)[0], loaded.auto_reference(light)
    context = loaded.context
    flat = v.reshape(-1, v.shape[-1])
    shape = v.shape[:-1]
    layers = _layers(context)
    if layer not in layers:
        raise Unprocessable(
            f"layer {layer!r} is not offered by this object; expected one of {layers}"
        )
    if layer == "brdf":
        k = _grid_index(context, angle_deg)
        if context.linear:
            row = context.W[k].astype(np.float32)
            out = (flat @ row).reshape(shape)
            out += np.float32(context.b[k])
        else:
            out = _estimate_brdf(context, flat)[:, k].reshape(shape)
        return out, 1.0
    if context.mixture is not None:
        if layer == "class":
            weights = context.mixture.posterior(flat, error_std=False, workers=1).weights
            return np.argmax(weights, axis=1).astype(np.float32).reshape(shape), float(
                max(context.mixture.K - 1, 1)
            )
        std = context.mixture.posterior(flat, weights=False, workers=1).error_std
        return std.mean(axis=1).astype(np.float32).reshape(shape), 1.0
    result = context.model_fit.estimate(flat)
    if layer == "residual":
        reference = (
            0.1 * float(np.max(white_response(context.H))) * float(meta["exposure_reference"])
        )
        return np.asarray(result.residual, dtype=np.float32).reshape(shape), reference
    if layer == "converged":
        return np.asarray(result.converged, dtype=np.float32).reshape(shape), 1.0
    values = np.nan_to_num(np.asarray(result.parameters[layer], dtype=np.float32))
    return values.reshape(shape), float(context.model_fit.bounds[layer][1]) or 1.0


def _relit(loaded: LoadedObject, v: np.ndarray, light: Light) -> tuple[np.ndarray, float]:
    """Relit values (..., C) of pixel vectors (..., C, m), and a perfect diffuser's value.

    Both are times the rig's channel sensitivities (the diffuser's by the largest).
    """
    a, c, _ = loaded.operator(light)
    if loaded.context.linear:
        # one (P, m) @ (m,) product: a 4-D matmul broadcast was measured 4x slower
        out = (v.reshape(-1, v.shape[-1]) @ a).reshape(v.shape[:-1])
        out += c
    else:
        out = _fit_relit(loaded, v, a)
    gain = loaded.context.channel_gain(loaded.stored.metadata["channels"])
    if gain is not None:
        out *= gain.astype(np.float32)
    return out, loaded.diffuser_value(light)


def _grid_index(context: ImageContext, angle_deg: float | None) -> int:
    angles = context.angles_deg
    if angle_deg is None:
        raise Unprocessable(
            f"layer=brdf needs angle_deg, one of the grid's angles ({angles[0]:g} to "
            f"{angles[-1]:g} deg)"
        )
    hits = np.flatnonzero(np.abs(angles - angle_deg) <= 1e-6)
    if hits.size == 0:
        raise Unprocessable(
            f"angle_deg {angle_deg} is not on the estimator's grid ({angles.size} angles "
            f"from {angles[0]:g} to {angles[-1]:g} deg)"
        )
    return int(hits[0])


def _estimate_brdf(context: ImageContext, flat: np.ndarray) -> np.ndarray:
    """BRDFs (P, n) float32 of pixel vectors (P, m) by a non-linear estimator."""
    if context.mixture is not None:
        rho = context.mixture.estimate(flat, workers=1)
    else:
        rho = context.model_fit.estimate(flat).brdf
    return np.nan_to_num(np.asarray(rho, dtype=np.float32))


def _fit_relit(loaded: LoadedObject, v: np.ndarray, h_new: np.ndarray) -> np.ndarray:
    """Relit values of a non-linear estimator's object: estimate, then ``h_new rho``."""
    flat = v.reshape(-1, v.shape[-1])
    return (_estimate_brdf(loaded.context, flat) @ h_new).reshape(v.shape[:-1])


def encode_image(
    values: np.ndarray,
    output: str,
    scale: float | None,
    reference: float,
) -> tuple[bytes, str]:
    """Encode values as 8-bit PNG, 16-bit PNG or float32 TIFF.

    Parameters
    ----------
    values : (h, w, C) ndarray
        Values (grey when C = 1, RGB when C = 3).
    output : {"png8", "png16", "tiff"}
    scale : float or None
        Exposure factor; None is ``auto``: ``reference`` maps to full scale. A TIFF holds
        ``scale * values`` (the values themselves with ``auto``).
    reference : float
        See ``scale``.

    Returns
    -------
    (bytes, media type)
    """
    image = values[..., 0] if values.shape[-1] == 1 else values
    if output == "tiff":
        buffer = io.BytesIO()
        data = image if scale is None else image * np.float32(scale)
        tifffile.imwrite(buffer, np.ascontiguousarray(data, dtype=np.float32))
        return buffer.getvalue(), TIFF_MEDIA_TYPE
    full = 255.0 if output == "png8" else 65535.0
    factor = full / reference if scale is None and reference > 0 else (scale or 1.0)
    scaled = np.multiply(image, np.float32(factor), dtype=np.float32)
    np.nan_to_num(scaled, copy=False, nan=0.0, posinf=full, neginf=0.0)
    np.clip(scaled, 0.0, full, out=scaled)
    np.rint(scaled, out=scaled)
    pixels = scaled.astype(np.uint8 if output == "png8" else np.uint16)
    return bytes(imagecodecs.png_encode(pixels, level=1)), PNG_MEDIA_TYPE


# -- one pixel ------------------------------------------------------------------------------


def pixel(loaded: LoadedObject, x: int, y: int) -> PixelOut:
    """The BRDF at column ``x``, row ``y`` (full resolution, from the top left).

    Raises
    ------
    NotFound
        If the pixel is outside the image.
    """
    if not (0 <= x < loaded.width and 0 <= y < loaded.height):
        raise NotFound(
            f"pixel ({x}, {y}) is outside the object, which is {loaded.width} x "
            f"{loaded.height} pixels (x 0 to {loaded.width - 1}, y 0 to {loaded.height - 1})"
        )
    v = np.asarray(loaded.levels[loaded.max_level][y, x], dtype=np.float64)  # (C, m)
    context = loaded.context
    body: dict[str, Any] = {
        "object_id": loaded.stored.id,
        "x": x,
        "y": y,
        "angles_deg": context.angles_deg.tolist(),
        "v": v.tolist(),
        "error_std": None if loaded.error_std is None else loaded.error_std.tolist(),
    }
    if context.linear:
        rho = v @ context.W.T + context.b  # (C, n)
    elif context.mixture is not None:
        posterior = context.mixture.posterior(v, workers=1)
        rho = np.asarray(posterior.brdf, dtype=np.float64)
        body["error_std"] = np.asarray(posterior.error_std).mean(axis=0).tolist()
        body["extra"] = {
            "weights": np.asarray(posterior.weights).tolist(),
            "labels": list(context.mixture.labels),
        }
    else:
        result = context.model_fit.estimate(v)
        rho = np.asarray(result.brdf, dtype=np.float64)
        body["parameters"] = {k: np.asarray(p).tolist() for k, p in result.parameters.items()}
        body["residual"] = np.asarray(result.residual).tolist()
        body["converged"] = np.asarray(result.converged).tolist()
    body["brdf"] = np.nan_to_num(rho.mean(axis=0)).tolist()
    if rho.shape[0] > 1:
        body["brdf_channels"] = np.nan_to_num(rho).tolist()
    return PixelOut(**body)
