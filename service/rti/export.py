"""RTI exports of objects: relight's zip layout (info.json and plane images) that OpenLIME reads.

Offers
------
- `EXPORT_TYPES`: the ``type`` values of ``GET /v1/objects/{id}/export/relight``.
- `ExportOptions`: type, image format, JPEG quality, exposure, planes and resolutions.
- `export_relight(loaded, options) -> bytes`: the zip; `export_planes`: its info.json
  document and 8-bit plane codes (H, W, nplanes), which IIIF serves plane image by image.
- `light_for(loaded, direction)`: the object's light for a unit direction (a directional
  light on a hemisphere rig; on an in-plane rig the distant light at the direction's
  angle in the incidence plane, atan2(x, z), clamped to the grid).

The layout (relight's ``saveJSON``; OpenLIME's ``LayerRTI``/``ShaderRTI`` read it):
``info.json`` with ``width``, ``height``, ``format``, ``type``, ``colorspace``,
``nplanes``, ``quality``, ``lights`` (flat x, y, z list), ``materials: [{scale, bias}]``
(and ``range`` for PCA planes), ``basis`` and ``resolution`` for ``bilinear``; images
``plane_0.jpg`` ... each holding three planes in its R, G, B. A plane's value is
``(c / 255 - bias) * scale``; the shown value under a light l is
``sum_j w_j(l) value_j`` per channel (``ptm``/``hsh``, colour space ``rgb``) or
``mean(l) + sum_p B_p(l) value_p`` (``bilinear``, colour space ``mrgb``).

Values are display values in [0, 1]: the relit value times the export's exposure
``scale / 255`` (the tiles' ``scale`` query: code values per unit relit value), so the
export shows what ``GET .../tiles/...?scale=S`` shows. No physics here: bases, fits,
quantisation and PCA are `models.rti`'s; relighting rows are the object's operator.

The planes are a linear map of each pixel's inputs: its pixel vectors when the object's
relighting is one linear map of them (composed once with the fit), else, for an
estimator that varies across the image (each pixel its own estimator under near LEDs:
its relighting located at the image is another map, `models.estimators.PixelMap.at`),
the pixel's own relit values under the fit's N lights, read a region at a time (the
bilinear PCA from a sample of `_RELIT_SAMPLE` pixels in whole regions). Relit values of
a posterior or a fit per pixel are refused (409).
"""

from __future__ import annotations

import io
import json
import math
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import imagecodecs
import numpy as np

from models.directions import hemisphere
from models.domain import system_matrix
from models.errors import BRDFModelError
from models.estimators.operator import LinearOperator
from models.lights import illumination_from_spec
from models.rti.bases import bilinear_nodes, light_basis
from models.rti.colour import lrgb_planes
from models.rti.fit import fit_operator, quantise_planes
from models.rti.planes import PlaneMap, fit_planes, pca_planes, relit_map
from service.budget import check_time
from service.errors import Conflict, PayloadTooLarge, Unprocessable
from service.objects.lights import Light
from service.objects.pyramid import level_window
from service.objects.service import LoadedObject
from service.rti.deepzoom import dzi_document, level_count, walk_tiles

__all__ = [
    "EXPORT_TYPES",
    "ExportOptions",
    "export_deepzoom",
    "export_planes",
    "export_relight",
    "light_for",
    "sample_lights",
]

EXPORT_TYPES = ("ptm", "hsh", "bln")
#: Pixel values (H W C m) an export reads at once; larger objects are refused (413).
MAX_EXPORT_VALUES = 1 << 27
#: Sample lights of the PTM/HSH fits: the near-uniform hemisphere set at this resolution,
#: above this elevation (domes and hand-held RTI rarely light lower).
FIT_RESOLUTION_DEG = 10.0
FIT_MIN_ELEVATION_DEG = 10.0
#: Pixels whose mean and covariance choose the PCA planes (a stride over the image).
_PCA_SAMPLE = 200_000
#: Pixels (in whole regions of `_REGION` px) whose relit values choose the PCA planes of
#: an object that is estimated per pixel (each its own estimate: far costlier to read).
_RELIT_SAMPLE = 20_000
#: Side of the regions an object estimated per pixel is read in.
_REGION = 64

Reader = Callable[[tuple[int, int, int, int]], np.ndarray]
"""``read((x0, y0, x1, y1))``: each pixel's inputs (h w, d) float32 of a full-resolution
region, in row-major order."""


@dataclass(frozen=True)
class ExportOptions:
    """What to export.

    Attributes
    ----------
    type : {"ptm", "hsh", "bln"}
    format : {"jpg", "png"}
    quality : int
        JPEG quality (1 to 100).
    scale : float or None
        Code values per unit relit value; None: 255 over the object's auto reference
        under the light from straight above.
    terms : int
        HSH terms (4 or 9).
    planes : int
        bilinear: at most this many PCA planes (a multiple of 3).
    resolution : int
        bilinear: nodes per side.
    layout : {"image", "deepzoom"}
        One image per three planes, or OpenLIME's ``deepzoom`` tiles of them
        (`service.rti.deepzoom`).
    tile_size : int
        deepzoom: tile side in pixels.
    colorspace : {"rgb", "lrgb"}
        ptm/hsh: coefficients per channel, or one colour times luminance coefficients
        (`models.rti.colour`); bln is always ``mrgb``.
    """

    type: str
    format: str = "jpg"
    quality: int = 95
    scale: float | None = None
    terms: int = 9
    planes: int = 45
    resolution: int = 24
    layout: str = "image"
    tile_size: int = 256
    colorspace: str = "rgb"


def light_for(loaded: LoadedObject, direction: np.ndarray, hemisphere_rig: bool) -> Light:
    """The object's light for a unit direction (x, y, z) in the hemisphere frame."""
    if hemisphere_rig:
        return Light({"directional": {"direction": [float(c) for c in direction]}})
    angles = loaded.context.angles_deg
    theta = math.degrees(math.atan2(float(direction[0]), float(direction[2])))
    theta = min(max(theta, float(angles[0])), float(angles[-1]))
    return Light({"distant": {"theta_deg": theta, "irradiance": 1.0}})


def sample_lights() -> np.ndarray:
    """The sample lights (N, 3) of the PTM/HSH fits."""
    vectors = hemisphere(FIT_RESOLUTION_DEG).vectors
    return vectors[vectors[:, 2] >= math.sin(math.radians(FIT_MIN_ELEVATION_DEG))]


def _whole(loaded: LoadedObject) -> Any:
    """The full-resolution image as one window (`models.estimators.PixelWindow`)."""
    W, H = loaded.width, loaded.height
    return level_window(
        W, H, loaded.max_level, (0, 0, W, H), int(loaded.stored.metadata["channels"])
    )


def _check_exportable(loaded: LoadedObject) -> None:
    """`Conflict` unless the relit values are one linear map of the pixel vectors, or
    each pixel's own (an estimator that varies across the image)."""
    relighting = loaded.relighting(loaded.default_light)[0]
    if not relighting.linear and relighting.at(_whole(loaded)) is relighting:
        raise _not_linear(loaded)


def _operator_rows(
    loaded: LoadedObject, lights: np.ndarray, factor: float, hemisphere_rig: bool
) -> tuple[np.ndarray, np.ndarray, Reader | None]:
    """``(A (N, d), c (N,), read)``: the relit values times ``factor`` under each light
    are ``A r + c`` of each pixel's inputs r (`Reader`; None: its pixel vectors, d = m).

    A relighting that is one affine map gives its rows; one that varies across the image
    gives each pixel's relit values as its inputs (d = N, A = factor I).
    """
    relighting = loaded.relighting(loaded.default_light)[0]
    if relighting.at(_whole(loaded)) is not relighting:
        N = lights.shape[0]
        return factor * np.eye(N), np.zeros(N), _relit_reader(loaded, lights, hemisphere_rig)
    rows, offsets = [], []
    for direction in lights:
        check_time()
        relighting, _ = loaded.relighting(light_for(loaded, direction, hemisphere_rig))
        if relighting.affine is None:
            raise _not_linear(loaded)
        a, c = relighting.affine
        rows.append(a[0] * factor)
        offsets.append(float(c[0]) * factor)
    return np.array(rows), np.array(offsets), None


def _relit_reader(loaded: LoadedObject, lights: np.ndarray, hemisphere_rig: bool) -> Reader:
    """Each pixel's own relit values (h w, C N) under the N lights, channel after
    channel, of a full-resolution region (its estimator's relighting at the region)."""
    context = loaded.context
    illuminations = [
        illumination_from_spec(light_for(loaded, direction, hemisphere_rig).spec)
        for direction in lights
    ]
    relighting = context.estimator.relighting(
        system_matrix(illuminations, context.domain, context.sensitivity)
    )
    channels = int(loaded.stored.metadata["channels"])

    def read(box: tuple[int, int, int, int]) -> np.ndarray:
        check_time()
        x0, y0, x1, y1 = box
        window = level_window(loaded.width, loaded.height, loaded.max_level, box, channels)
        v = np.asarray(loaded.levels[loaded.max_level][y0:y1, x0:x1], dtype=np.float32)
        relit = relighting.at(window).rows(np.ascontiguousarray(v.reshape(-1, v.shape[-1])))
        return np.ascontiguousarray(relit.reshape((y1 - y0) * (x1 - x0), -1), dtype=np.float32)

    return read


def _relit_sample(loaded: LoadedObject, read: Reader) -> np.ndarray:
    """The relit values of about `_RELIT_SAMPLE` pixels: every k-th region of the image."""
    regions = _regions(loaded, _REGION)
    every = max(1, -(-len(regions) * _REGION * _REGION // _RELIT_SAMPLE))
    return np.concatenate([read(region) for region in regions[::every]])


def _relit_planes(loaded: LoadedObject, planes: _Planes) -> np.ndarray:
    """The linear planes (H W, k) of an object whose inputs are each pixel's relit values."""
    assert planes.read is not None
    operator = LinearOperator(planes.linear.M, planes.linear.o, np.float32)
    out = np.empty((loaded.height, loaded.width, operator.k), dtype=np.float32)
    for x0, y0, x1, y1 in _regions(loaded, _REGION):
        r = planes.read((x0, y0, x1, y1))
        values = np.empty((r.shape[0], operator.k), dtype=np.float32)
        operator.apply(r, values)
        out[y0:y1, x0:x1] = values.reshape(y1 - y0, x1 - x0, -1)
    return out.reshape(loaded.height * loaded.width, -1)


def _not_linear(loaded: LoadedObject) -> Conflict:
    meta = loaded.stored.metadata
    return Conflict(
        "an RTI export needs an estimator whose relit values are one linear map of the pixel "
        "vectors (kind linear: inverse, pseudo_inverse, wiener or wiener_affine), or each "
        "pixel's own linear map (kind near_field); this "
        f"object's estimator is {meta['method']} of kind {meta.get('kind', 'linear')}, whose "
        "relit values are not: store the object with a linear estimator of the same rig"
    )


def _pixels(loaded: LoadedObject) -> np.ndarray:
    """The full-resolution pixel vectors u (P, C m) float32, channel after channel."""
    meta = loaded.stored.metadata
    count = loaded.width * loaded.height * int(meta["channels"]) * int(meta["m"])
    if count > MAX_EXPORT_VALUES:
        raise PayloadTooLarge(
            f"the object has {count} pixel values; an export reads at most "
            f"{MAX_EXPORT_VALUES} (layout=deepzoom reads it a tile at a time)",
            limit=MAX_EXPORT_VALUES,
        )
    v = np.asarray(loaded.levels[loaded.max_level][...], dtype=np.float32)  # (H, W, C, m)
    return v.reshape(v.shape[0] * v.shape[1], -1)


def _exposure(loaded: LoadedObject, scale: float | None, hemisphere_rig: bool) -> float:
    """The export's code values per unit relit value (the tiles' ``scale``)."""
    if scale is not None:
        return scale
    zenith = light_for(loaded, np.array([0.0, 0.0, 1.0]), hemisphere_rig)
    reference = loaded.auto_reference(zenith)
    return 255.0 / reference if reference > 0 else 255.0


def _encode(image: np.ndarray, options: ExportOptions) -> bytes:
    if options.format == "png":
        return bytes(imagecodecs.png_encode(image, level=6))
    # 4:4:4: each channel is a plane of its own, chroma subsampling would blur two of three
    return bytes(imagecodecs.jpeg8_encode(image, level=options.quality, subsampling="444"))


def _zip(info: dict[str, Any], codes: np.ndarray, height: int, options: ExportOptions) -> bytes:
    """info.json and plane_j.<format> of codes (P, k), three planes per image."""
    buffer = io.BytesIO()
    k = codes.shape[1]
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_STORED) as archive:
        archive.writestr("info.json", json.dumps(info, indent=1))
        for j in range(-(-k // 3)):
            check_time()
            image = np.zeros((codes.shape[0], 3), dtype=np.uint8)
            part = codes[:, 3 * j : 3 * j + 3]
            image[:, : part.shape[1]] = part
            archive.writestr(
                f"plane_{j}.{options.format}",
                _encode(image.reshape(height, -1, 3), options),
            )
    return buffer.getvalue()


def _planes(u: np.ndarray, planes: PlaneMap) -> np.ndarray:
    """Plane values (P, k) float32 of pixel vectors u (P, d), in bands of rows."""
    operator = LinearOperator(planes.M, planes.o, np.float32)
    out = np.empty((u.shape[0], operator.k), dtype=np.float32)
    step = 1 << 16
    for start in range(0, u.shape[0], step):
        check_time()
        block = np.ascontiguousarray(u[start : start + step], dtype=np.float32)
        operator.apply(block, out[start : start + step])
    return out


def _basis_export(
    loaded: LoadedObject, factor: float, options: ExportOptions, hemisphere_rig: bool
) -> tuple[dict[str, Any], PlaneMap, np.ndarray | None, Reader | None]:
    """PTM/HSH: info entries, the rgb planes, for ``lrgb`` the basis at the lights, and
    the planes' inputs (`_operator_rows`)."""
    lights = sample_lights()
    kind = "ptm" if options.type == "ptm" else ("hsh" if options.terms == 9 else "hsh2")
    A, c, read = _operator_rows(loaded, lights, factor, hemisphere_rig)
    T, t = relit_map(A, c, int(loaded.stored.metadata["channels"]), _gain(loaded))
    B = light_basis(kind, lights)
    planes = fit_planes(T, t, fit_operator(B))
    info = {"type": options.type, "colorspace": options.colorspace, "lights": _flat(lights)}
    return info, planes, (B if options.colorspace == "lrgb" else None), read


def _pca_stride(loaded: LoadedObject) -> int:
    """Every this many-th pixel (in row-major order) is in the PCA sample."""
    return max(1, loaded.width * loaded.height // _PCA_SAMPLE)


def _bilinear_export(
    loaded: LoadedObject,
    sample: Callable[[], np.ndarray],
    factor: float,
    options: ExportOptions,
    hemisphere_rig: bool,
) -> tuple[dict[str, Any], PlaneMap, Reader | None]:
    nodes = bilinear_nodes(options.resolution)
    A, c, read = _operator_rows(loaded, nodes, factor, hemisphere_rig)
    T, t = relit_map(A, c, int(loaded.stored.metadata["channels"]), _gain(loaded))
    sample = (sample() if read is None else _relit_sample(loaded, read)).astype(np.float64)
    u_cov = np.atleast_2d(np.cov(sample, rowvar=False)) if sample.shape[0] > 1 else None
    if u_cov is None:
        u_cov = np.zeros((sample.shape[1], sample.shape[1]))
    pca = pca_planes(T, t, sample.mean(axis=0), u_cov, max_planes=options.planes)
    basis = np.concatenate([pca.mean_codes[None], pca.basis_codes])  # (k + 1, N, 3)
    info = {
        "type": "bilinear",
        "resolution": options.resolution,
        "colorspace": "mrgb",
        "basis": basis.ravel().tolist(),
        "range": pca.ranges.tolist(),
        "rms_truncation": pca.rms_truncation,
    }
    return info, pca.planes, read


def _gain(loaded: LoadedObject) -> np.ndarray | None:
    return loaded.context.channel_gain(int(loaded.stored.metadata["channels"]))


def _flat(lights: np.ndarray) -> list[float]:
    return [round(float(x), 6) for x in lights.ravel()]


def export_planes(
    loaded: LoadedObject, options: ExportOptions, *, hemisphere_rig: bool
) -> tuple[dict[str, Any], np.ndarray]:
    """The export's ``info.json`` document and its 8-bit plane codes (H, W, nplanes).

    ``hemisphere_rig``: whether the object's rig is a hemisphere rig (its lights are
    directional lights) or in-plane (`light_for`).

    Raises
    ------
    Conflict
        The object's estimator is not linear (its relighting is not a map of v).
    PayloadTooLarge
        The object is too large to export at once.
    Unprocessable
        Options the models refuse (a plane count, a resolution).
    """
    _check_exportable(loaded)
    u = _pixels(loaded)
    planes = _plane_map(loaded, options, hemisphere_rig, lambda: u[:: _pca_stride(loaded)])
    linear = _planes(u, planes.linear) if planes.read is None else _relit_planes(loaded, planes)
    quantised = quantise_planes(planes.finish(linear))
    header = _header(loaded, options, planes.info, quantised.scale, quantised.bias, planes.factor)
    return header, quantised.codes.reshape(loaded.height, loaded.width, -1)


@dataclass(frozen=True)
class _Planes:
    """How an export's planes come from each pixel's inputs (its vectors u, or ``read``'s
    relit values): ``info`` entries, the linear map (`PlaneMap`), the exposure factor,
    for ``lrgb`` the basis at the fit's lights (`models.rti.colour.lrgb_planes` of the
    linear planes), and ``read`` (`_operator_rows`; None: the pixel vectors)."""

    info: dict[str, Any]
    linear: PlaneMap
    factor: float
    basis: np.ndarray | None = None
    read: Reader | None = None

    @property
    def count(self) -> int:
        k = self.linear.o.shape[0]
        return k if self.basis is None else 3 + k // 3

    def finish(self, values: np.ndarray) -> np.ndarray:
        """The planes of the linear map's values (P, k): themselves, or their lrgb."""
        if self.basis is None:
            return values
        return lrgb_planes(values, self.basis).astype(np.float32)


def _plane_map(
    loaded: LoadedObject,
    options: ExportOptions,
    hemisphere_rig: bool,
    sample: Callable[[], np.ndarray],
) -> _Planes:
    """The export's planes as functions of u (``sample()``: the PCA sample, bilinear)."""
    factor = _exposure(loaded, options.scale, hemisphere_rig) / 255.0
    try:
        if options.type == "bln":
            info, planes, read = _bilinear_export(loaded, sample, factor, options, hemisphere_rig)
            return _Planes(info, planes, factor, read=read)
        info, planes, basis, read = _basis_export(loaded, factor, options, hemisphere_rig)
    except BRDFModelError as exc:
        raise Unprocessable(str(exc)) from None
    return _Planes(info, planes, factor, basis, read)


def _header(
    loaded: LoadedObject,
    options: ExportOptions,
    info: dict[str, Any],
    scale: np.ndarray,
    bias: np.ndarray,
    factor: float,
) -> dict[str, Any]:
    """relight's info.json of an export (planes quantised with ``scale`` and ``bias``)."""
    info = dict(info)
    material: dict[str, Any] = {"scale": scale.tolist(), "bias": bias.tolist()}
    if "range" in info:
        material = {"range": info.pop("range"), **material}
    return {
        "width": loaded.width,
        "height": loaded.height,
        "format": options.format,
        **info,
        "nplanes": int(scale.shape[0]),
        "quality": options.quality if options.format == "jpg" else 100,
        "materials": [material],
        "brdf_object": loaded.stored.id,
        "exposure": {"scale": factor * 255.0},
    }


def export_relight(loaded: LoadedObject, options: ExportOptions, *, hemisphere_rig: bool) -> bytes:
    """The zip of an object's RTI export (see the module's docstring and `export_planes`).

    ``layout="deepzoom"``: the planes as OpenLIME's deep-zoom tiles (`export_deepzoom`).
    """
    if options.layout == "deepzoom":
        return export_deepzoom(loaded, options, hemisphere_rig=hemisphere_rig)
    header, codes = export_planes(loaded, options, hemisphere_rig=hemisphere_rig)
    return _zip(header, codes.reshape(-1, codes.shape[-1]), loaded.height, options)


#: Plane codes (H W nplanes) a deep-zoom export writes at most (its zip is built in memory).
MAX_DEEPZOOM_CODES = 1 << 30


def _regions(loaded: LoadedObject, tile: int) -> list[tuple[int, int, int, int]]:
    """Full-resolution tiles ``(x0, y0, x1, y1)`` of an object, row by row."""
    W, H = loaded.width, loaded.height
    return [
        (x0, y0, min(x0 + tile, W), min(y0 + tile, H))
        for y0 in range(0, H, tile)
        for x0 in range(0, W, tile)
    ]


def _read(loaded: LoadedObject, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
    """The pixel vectors u (h w, C m) float32 of a full-resolution region."""
    v = np.asarray(loaded.levels[loaded.max_level][y0:y1, x0:x1], dtype=np.float32)
    return np.ascontiguousarray(v.reshape(v.shape[0] * v.shape[1], -1))


def _tiled_sample(loaded: LoadedObject, tile: int) -> np.ndarray:
    """The PCA sample of `export_planes` (every stride-th pixel), read tile by tile."""
    stride, parts = _pca_stride(loaded), []
    for x0, y0, x1, y1 in _regions(loaded, tile):
        check_time()
        index = (np.arange(y0, y1)[:, None] * loaded.width + np.arange(x0, x1)[None, :]).ravel()
        keep = index % stride == 0
        if keep.any():
            parts.append(_read(loaded, x0, y0, x1, y1)[keep])
    return np.concatenate(parts)


def export_deepzoom(loaded: LoadedObject, options: ExportOptions, *, hemisphere_rig: bool) -> bytes:
    """The zip of an export whose planes are OpenLIME's deep-zoom tiles.

    ``info.json`` (as `export_planes`' plus ``deepzoom``: tile size and level count),
    ``plane_j.dzi`` and ``plane_j_files/<level>/<col>_<row>.<format>``
    (`service.rti.deepzoom`). The pixels are read a tile at a time: the quantisation's
    range of each plane in a first pass over the full-resolution tiles, the tiles in a
    second. Raises as `export_planes`, `PayloadTooLarge` past `MAX_DEEPZOOM_CODES`.
    """
    _check_exportable(loaded)
    tile = options.tile_size
    planes = _plane_map(loaded, options, hemisphere_rig, lambda: _tiled_sample(loaded, tile))
    operator = LinearOperator(planes.linear.M, planes.linear.o, np.float32)
    k, W, H = planes.count, loaded.width, loaded.height
    if W * H * k > MAX_DEEPZOOM_CODES:
        raise PayloadTooLarge(
            f"the export has {W * H * k} plane codes; a deep-zoom export writes at most "
            f"{MAX_DEEPZOOM_CODES} (fewer planes or a smaller object)",
            limit=MAX_DEEPZOOM_CODES,
        )

    def full_tile(x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
        check_time()
        box = (x0, y0, x1, y1)
        u = _read(loaded, *box) if planes.read is None else planes.read(box)
        out = np.empty((u.shape[0], operator.k), dtype=np.float32)
        operator.apply(u, out)
        return planes.finish(out).reshape(y1 - y0, x1 - x0, k)

    low, high = np.full(k, np.inf), np.full(k, -np.inf)
    for region in _regions(loaded, tile):
        values = full_tile(*region)
        low = np.minimum(low, values.min(axis=(0, 1)))
        high = np.maximum(high, values.max(axis=(0, 1)))
    limits = quantise_planes(np.stack([low, high]), limits=(low, high))
    header = _header(loaded, options, planes.info, limits.scale, limits.bias, planes.factor)
    header["deepzoom"] = {"tile_size": tile, "levels": level_count(W, H, tile), "overlap": 0}
    buffer = io.BytesIO()
    images = -(-k // 3)
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_STORED) as archive:
        archive.writestr("info.json", json.dumps(header, indent=1))
        for j in range(images):
            archive.writestr(f"plane_{j}.dzi", dzi_document(W, H, tile, options.format))

        def emit(level: int, col: int, row: int, values: np.ndarray) -> None:
            codes = quantise_planes(values, limits=(low, high)).codes
            for j in range(images):
                image = np.zeros((*codes.shape[:2], 3), dtype=np.uint8)
                part = codes[..., 3 * j : 3 * j + 3]
                image[..., : part.shape[-1]] = part
                name = f"plane_{j}_files/{level}/{col}_{row}.{options.format}"
                archive.writestr(name, _encode(image, options))

        walk_tiles(W, H, tile, full_tile, emit)
    return buffer.getvalue()
