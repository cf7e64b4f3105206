"""The work behind the object endpoints: store a capture once, then look at it.

An object is the normalised stack of one upload (`service.images.service.normalised_stack`:
dark-subtracted, flat-fielded, in the rig's pixel units) with the estimator that looks at
it. Its pixels are kept as a deep-zoom pyramid of chunked Zarr arrays
(`service.storage.chunks`), one array per level, ``(h, w, C, m)`` in 256 x 256 tiles
(level ``max_level`` full resolution, each level below the 2 x 2 mean of the one above);
its row in the store holds the metadata and every chunk's checksum.

Offers:

- `LoadedObject`, `load_object(store, chunks, objects, cache, rigs, object_id)`: an object with
  its opened arrays and its estimator, through a cache (rows are immutable).
- `create_object(...)`: idempotent upload -> (stored, created).
- `list_objects`, `delete_object`, `object_out`.
- `Light`, `parse_light(...)` (`service.objects.lights`), `resolve_light(loaded, light)`:
  the light of a tile request.
- `tile_region(...)`, `render_region(...)`, `encode_image(...)`: relit (or layer) pixels
  of a region of a level, exposed, then encoded as 8/16-bit PNG or float TIFF.
- `pixel(...)`: the BRDF at one pixel with its predicted error (`service.objects.pixels`).
- `sweep_orphans(store, chunks)`: remove chunk groups no row points at.

Relighting and every layer are the estimator's (`models.estimators.BrdfEstimator`:
``relighting`` and ``pixel_map``; no physics here and no question of its kind): for a
linear estimator the relit value of a pixel vector v is ``(H_new W) v + H_new b``, one
dot product per pixel. Every band of pixels is located in the image it belongs to
(`service.objects.pyramid.level_window`, the exposure sample's `sample_window`): an
estimator that varies across the image (near lights) maps each pixel at its own point,
a pixel of a coarser level at its centre (`models.estimators.PixelMap.at`).
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from threading import Lock
from typing import TYPE_CHECKING, Any

import numpy as np

from models.estimators import PixelMap, PixelWindow
from models.lights import illumination_from_spec
from models.system import system_matrix, white_response
from service.budget import check_time
from service.errors import NotFound, ObjectNotFound, Unprocessable
from service.estimators.service import LoadedEstimator, load_estimator
from service.identity import canonical_json
from service.images import field_outputs
from service.images.encode import encode_image, highlight_reference
from service.images.service import (
    ImageContext,
    NormalisedStack,
    Uploads,
    load_context,
    normalised_stack,
    physical_range_warning,
)
from service.intake import image_limits
from service.objects.building import (
    EXPOSURE_LEVEL,
    LevelNotBuilt,
    first_levels,
    level_arrays,
    row_moved,
    start_build,
    stop_build,
)
from service.objects.lights import LIGHT_SHORTHANDS, Light, parse_light
from service.objects.pixels import pixel
from service.objects.pyramid import level_shape, level_window, max_level_of, sample_window
from service.objects.schemas import TILE_SIZE, ObjectOut
from service.rigs.service import Rig, load_rig
from service.storage.base import NotFoundError, Store, StoredObject, utc_now
from service.storage.cache import ValueCache
from service.storage.chunks import ChunkStore, chunk_digests, new_location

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
    "id_values",
    "level_shape",
    "list_objects",
    "load_object",
    "object_id_of",
    "object_out",
    "parse_light",
    "pixel",
    "render_region",
    "resolve_light",
    "store_object",
    "sweep_orphans",
    "tile_region",
]

_FLOAT16_MAX = float(np.finfo(np.float16).max)
_SAMPLE_PIXELS = 20_000
_OPERATOR_CACHE = 64
#: Auto exposure of a light is measured on the pyramid level of at most 2**8 = 256 pixels
#: a side (one chunk, read once per object; a damaged chunk elsewhere spoils no other
#: tile), on at most `_SAMPLE_PIXELS` of its pixels, or `_FIT_SAMPLE_PIXELS` for
#: estimators that fit or weigh each pixel. Its pixels are 2 x 2 means of the level above:
#: highlights smaller than a pixel of it weigh less (they may clip a little more). The level
#: is `service.objects.building.EXPOSURE_LEVEL`, written with full resolution at upload.
_FIT_SAMPLE_PIXELS = 4096
#: Pixels rendered at once (a 256 x 256 tile is one band).
_BAND_PIXELS = 1 << 16
#: Values looked at at once by `id_values` (16 MB of float32).
_HASH_BLOCK_VALUES = 1 << 22


def id_values(v: np.ndarray) -> np.dtype[Any]:
    """The dtype an object's id hashes its values as: uint16 when every value is an
    integer from 0 to 65535 (frames kept as they came, `service.images.pipeline.kept_frames`,
    and float stacks of such values alike), else the stack's own dtype."""
    if v.dtype.kind == "u" and v.dtype.itemsize <= 2:
        return np.dtype(np.uint16)
    if v.dtype.kind == "f" and v.size:
        rows = max(1, _HASH_BLOCK_VALUES // max(1, v[0].size))
        for start in range(0, len(v), rows):
            block = v[start : start + rows]
            if not (float(np.min(block)) >= 0.0 and float(np.max(block)) <= 65535.0):
                return v.dtype  # NaN fails both
            if not np.array_equal(block, np.floor(block)):
                return v.dtype
        return np.dtype(np.uint16)
    return v.dtype


def object_id_of(estimator_id: str, v: np.ndarray, digests: list[str] | None = None) -> str:
    """Content id of an object: SHA-256 of its estimator id, shape and values.

    The values are hashed chunk by chunk (`service.storage.chunks.chunk_digests`, the
    checksum of each 256 x 256 chunk, on threads) as `id_values` gives: the id does not
    depend on how they are kept, and an upload whose values are stored in that dtype
    hashes its pixels once, for its id and its row's checksums alike.

    Parameters
    ----------
    estimator_id : str
        The estimator.
    v : (H, W, C, m) ndarray
        The normalised stack as stored.
    digests : list of str, optional
        `chunk_digests` of ``v`` in `id_values`'s dtype, when known.

    Returns
    -------
    str
        64 hex digits.
    """
    values = id_values(v)
    chunks = (TILE_SIZE, TILE_SIZE, *v.shape[2:])
    if digests is None:
        digests = chunk_digests(v, chunks, values)
    head = {"estimator_id": estimator_id, "shape": list(v.shape), "values": values.str}
    digest = hashlib.sha256(canonical_json({**head, "chunks": list(chunks)}))
    for chunk in digests:
        digest.update(chunk.encode("ascii"))
    return digest.hexdigest()


# -- loaded objects ------------------------------------------------------------------------


@dataclass
class LoadedObject:
    """An object ready to render: its row, its opened levels and its estimator.

    Attributes
    ----------
    stored : StoredObject
        The row.
    context : ImageContext
        The estimator (any kind) with the rig's H and sensitivities.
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
    _operators: OrderedDict[str, tuple[PixelMap, float]] = field(
        default_factory=OrderedDict, repr=False
    )
    _references: OrderedDict[str, float] = field(default_factory=OrderedDict, repr=False)
    _sample: tuple[np.ndarray, int, np.ndarray] | None = field(default=None, repr=False)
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

    def relighting(self, light: Light) -> tuple[PixelMap, float]:
        """``(relit, white)`` of a light: the estimator's relighting map under it
        (`models.estimators.BrdfEstimator.relighting`) and the relit value of a perfect
        diffuser of luminance factor 1 in the object's plane (`models.system.white_response`)."""
        key = light.key
        with self._lock:
            hit = self._operators.get(key)
            if hit is not None:
                self._operators.move_to_end(key)
                return hit
        h_new = system_matrix(
            [illumination_from_spec(light.spec)], self.context.domain, self.context.sensitivity
        )
        white = float(white_response(h_new, domain=self.context.domain)[0])
        value = (self.context.estimator.relighting(h_new), white)
        with self._lock:
            self._operators[key] = value
            while len(self._operators) > _OPERATOR_CACHE:
                self._operators.popitem(last=False)
        return value

    def diffuser_value(self, light: Light) -> float:
        """A perfect diffuser's relit value under a light (times the largest channel gain)."""
        white = self.relighting(light)[1]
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
        sample, level, index = self._exposure_sample()
        if not self.relighting(light)[0].linear:  # a posterior or a fit per pixel costs more
            every = max(1, sample.shape[0] // _FIT_SAMPLE_PIXELS)
            sample, index = sample[::every], index[::every]
        window = sample_window(self.width, self.height, level, index, sample.shape[1])
        values, white = _relit(self, sample, light, window)
        reference = highlight_reference(values)
        if reference is None or not reference > 0:
            reference = white * float(self.stored.metadata["exposure_reference"])
        with self._lock:
            self._references[key] = reference
            while len(self._references) > _OPERATOR_CACHE:
                self._references.popitem(last=False)
        return reference

    def _exposure_sample(self) -> tuple[np.ndarray, int, np.ndarray]:
        """Pixel vectors (S, C, m) float32 of the whole object, read once, with their level
        and flat indices in it (where they lie: `service.objects.pyramid.sample_window`)."""
        if self._sample is None:
            level = min(self.max_level, EXPOSURE_LEVEL)
            v = np.asarray(self.levels[level][...], dtype=np.float32)  # (h, w, C, m)
            flat = v.reshape(-1, *v.shape[2:])
            index = np.arange(0, flat.shape[0], max(1, flat.shape[0] // _SAMPLE_PIXELS))
            self._sample = (np.ascontiguousarray(flat[index]), level, index)
        return self._sample


def load_object(
    store: Store,
    chunks: ChunkStore,
    objects: ValueCache[LoadedObject],
    cache: ValueCache[LoadedEstimator],
    rigs: ValueCache[Rig],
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
        levels = {level: group[name] for level, name in level_arrays(stored.metadata).items()}
        definition = load_rig(store, rigs, stored.rig_id).definition
        error_std = context.estimator.predicted_error_std
        return LoadedObject(
            stored=stored,
            context=context,
            levels=levels,
            illuminations=tuple(Light(dict(spec)) for spec in definition["illuminations"]),
            error_std=None if error_std is None else np.asarray(error_std),
        )

    loaded = objects.get_or_load(object_id, load)
    if len(loaded.levels) <= loaded.max_level and row_moved(store, loaded.stored):
        objects.invalidate(object_id)  # another worker's build named more levels
        loaded = objects.get_or_load(object_id, load)
    return loaded


# -- create, list, delete ------------------------------------------------------------------


def _plausibility(context: ImageContext, normalised: NormalisedStack) -> list[str]:
    """Warnings about an upload whose BRDFs would be far outside a physical range.

    Looked at when the estimator's BRDF is one product per pixel (a fit of thousands of
    pixels would cost an upload seconds).
    """
    brdf = context.estimator.pixel_map("brdf")
    if normalised.white or not brdf.linear:
        return []
    v = normalised.v.reshape(-1, context.m)
    step = max(1, v.shape[0] // _SAMPLE_PIXELS)
    warning = physical_range_warning(brdf.rows(v[::step].astype(np.float32, copy=False)))
    return [warning] if warning else []


def _layers(context: ImageContext) -> list[str]:
    """The tile layers an object offers: relit, brdf, the estimator's own layers and, on
    a hemisphere rig, the fields' ``normals`` ((n + 1)/2 as RGB) and ``albedo``."""
    fields = list(field_outputs.MOMENT_OUTPUTS) if context.hemisphere else []
    return ["relit", "brdf", *fields, *context.estimator.layers]


def _exposure_reference(context: ImageContext, normalised: NormalisedStack) -> float:
    """The object's response relative to a perfect diffuser's (1 with white frames)."""
    if normalised.white:
        return 1.0
    white = white_response(context.H, domain=context.domain)  # (m,)
    v = normalised.v.reshape(-1, context.m)
    step = max(1, v.shape[0] // _SAMPLE_PIXELS)
    p99 = np.percentile(v[::step].astype(np.float32, copy=False), 99.0, axis=0)
    ratios = [p / w for p, w in zip(p99, white, strict=True) if w > 0 and p > 0]
    return float(np.median(ratios)) if ratios else 1.0


def _object_metadata(
    context: ImageContext,
    normalised: NormalisedStack,
    dtype: np.dtype[Any],
    white_reflectance: float,
) -> dict[str, Any]:
    """The metadata of an object's row: its sizes, pyramid, estimator, layers, exposure."""
    height, width, channels, m = normalised.v.shape
    levels = max_level_of(width, height) + 1
    pixels = sum(
        level_shape(width, height, level)[0] * level_shape(width, height, level)[1]
        for level in range(levels - 1)
    )
    frames = normalised.v.dtype if normalised.v.dtype.kind == "u" else dtype
    return {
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
        "method": context.estimator.method,
        "kind": context.estimator.kind,
        "layers": _layers(context),
        "exposure_reference": _exposure_reference(context, normalised),
        "warnings": _plausibility(context, normalised),
        "bytes": int((pixels * dtype.itemsize + width * height * frames.itemsize) * channels * m),
        # full resolution's own dtype when it differs (integer frames, `first_levels`)
        **({"frames_dtype": frames.name} if frames != dtype else {}),
    }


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
    stored; the row makes the object visible. The id is known before (`object_id_of`):
    an upload of a stored object writes nothing. If the same object is stored meanwhile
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
    store, cache, settings = catalogue.store, catalogue.estimators, catalogue.settings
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
        keep_frames=True,
    )
    v = normalised.v
    dtype = np.dtype(np.float32)
    if settings.object_dtype == "float16" and float(np.max(np.abs(v), initial=0.0)) < _FLOAT16_MAX:
        dtype = np.dtype(np.float16)
    # integer frames normalising leaves as they are are stored as they came (exact)
    stored_v = v if v.dtype.kind == "u" else v.astype(dtype, copy=False)
    return store_object(
        catalogue,
        estimator_id,
        estimator.rig_id,
        stored_v,
        lambda: _object_metadata(context, normalised, dtype, white_reflectance),
        label,
    )


def store_object(
    catalogue: Catalogue,
    estimator_id: str,
    rig_id: str,
    stored_v: np.ndarray,
    metadata_of: Callable[[], dict[str, Any]],
    label: str | None,
) -> tuple[StoredObject, bool]:
    """Store pixel vectors ``stored_v`` (H, W, C, m) as an object, unless it is stored.

    ``metadata_of()`` gives its row's metadata (its ``dtype`` the levels'). Returns
    ``(stored, created)`` as `create_object`.
    """
    store, chunks = catalogue.store, catalogue.chunks
    # full resolution is hashed once, chunk by chunk on threads: its chunks' checksums are
    # its row's checksums and give the id, so a re-upload is known before anything is
    # written (then nothing is)
    layout = (TILE_SIZE, TILE_SIZE, *stored_v.shape[2:])
    full_dtype = stored_v.dtype if stored_v.dtype.kind == "u" else None
    digests = chunk_digests(stored_v, layout, full_dtype)
    same = id_values(stored_v) == stored_v.dtype
    identity = object_id_of(estimator_id, stored_v, digests if same else None)
    try:
        return store.get_object(identity), False
    except NotFoundError:
        pass
    metadata = metadata_of()
    dtype = np.dtype(metadata["dtype"])
    if full_dtype is None and stored_v.dtype != dtype:
        raise ValueError(f"the stack is {stored_v.dtype}, its row's levels {dtype}")
    location = new_location(identity)
    try:
        # full resolution, the exposure level and those below it; the rest behind
        arrays, metadata["level_arrays"] = first_levels(stored_v, dtype)
        checksums = chunks.write(
            location,
            arrays,
            attributes={
                "brdf_object": identity,
                "estimator_id": estimator_id,
                "layout": "h,w,c,m",
            },
            digests={arrays[0][0]: digests},
        )
        del arrays
        stored, created = store.put_object(
            StoredObject(
                id=identity,
                estimator_id=estimator_id,
                rig_id=rig_id,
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
    if not created:  # the same object, stored meanwhile by another upload
        chunks.delete(location)
    else:
        start_build(store, chunks, catalogue.objects, stored, stored_v)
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
    store: Store, chunks: ChunkStore, objects: ValueCache[LoadedObject], object_id: str
) -> None:
    """Delete the row (the object disappears at once), then its chunks."""
    stop_build(store, object_id)  # its pyramid's build, if this process runs it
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
            "layers": meta["layers"],
            "exposure_reference": meta["exposure_reference"],
            "warnings": list(meta.get("warnings", [])),
            "tiles": f"{base_url}/objects/{stored.id}/tiles/{{level}}/{{col}}/{{row}}.png",
            "iiif": f"{base_url}/objects/{stored.id}/iiif/default",
            "bytes": meta.get("bytes", 0),
        }
    )


# -- lights ---------------------------------------------------------------------------------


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
    if level not in loaded.levels:
        raise LevelNotBuilt(loaded.stored.id, level, sorted(loaded.levels))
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
    _check_level(loaded, level)
    x0, y0, x1, y1 = box
    # bands of rows: the temporaries stay one band's, and the time budget is checked
    rows = max(1, _BAND_PIXELS // max(1, x1 - x0))
    values: np.ndarray | None = None
    reference = 1.0
    for top in range(y0, y1, rows):
        check_time()
        bottom = min(y1, top + rows)
        v = np.asarray(loaded.levels[level][top:bottom, x0:x1], dtype=np.float32)
        window = level_window(loaded.width, loaded.height, level, (x0, top, x1, bottom), v.shape[2])
        band, reference = _render_values(loaded, v, light, layer, angle_deg, window)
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
    window: PixelWindow,
) -> tuple[np.ndarray, float]:
    """`render_region` of the pixel vectors ``v`` (h, w, C, m) float32 of one band, which
    lie at ``window`` of the image (an estimator may vary across it)."""
    if layer == "relit":
        return _relit(loaded, v, light, window)[0], loaded.auto_reference(light)
    context = loaded.context
    flat = v.reshape(-1, v.shape[-1])
    shape = v.shape[:-1]
    layers = _layers(context)
    if layer not in layers:
        raise Unprocessable(
            f"layer {layer!r} is not offered by this object; expected one of {layers}"
        )
    if layer == "brdf":
        brdf = context.estimator.pixel_map("brdf", [_grid_index(context, angle_deg)])
        return _finite(brdf.at(window).rows(flat)).reshape(shape), 1.0
    if layer in field_outputs.MOMENT_OUTPUTS:
        normals, albedo = field_outputs.normals_albedo_of(context, v, window)
        return ((normals + 1.0) / 2.0 if layer == "normals" else albedo), 1.0
    pixel_map = context.estimator.pixel_map(layer).at(window)
    reference = pixel_map.full_scale
    if reference is None:  # a layer in pixel units: a tenth of a white diffuser's brightest
        reference = (
            0.1
            * float(np.max(white_response(context.H, domain=context.domain)))
            * float(loaded.stored.metadata["exposure_reference"])
        )
    return pixel_map.rows(flat).reshape(shape), reference


def _finite(values: np.ndarray) -> np.ndarray:
    """NaN (pixels a fit cannot fit: no signal) as 0, in place; infinities kept."""
    return np.nan_to_num(values, copy=False, nan=0.0, posinf=np.inf, neginf=-np.inf)


def _relit(
    loaded: LoadedObject, v: np.ndarray, light: Light, window: PixelWindow
) -> tuple[np.ndarray, float]:
    """Relit values (..., C) of pixel vectors (..., C, m) at ``window``, and a perfect
    diffuser's value.

    Both are times the rig's channel sensitivities (the diffuser's by the largest).
    """
    relighting, _ = loaded.relighting(light)
    out = relighting.at(window).rows(v.reshape(-1, v.shape[-1])).reshape(v.shape[:-1])
    if not relighting.linear:  # a posterior or a fit: NaN where a pixel cannot be fitted
        _finite(out)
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
