"""The work behind the rig endpoints: parse rigs into `models` objects and call `models`.

Offers:

- `Rig`: a stored rig as a value: grid, illuminations, view, sensitivities, H and its
  condition number (computed once), built once per process and cached by id.
- `check_illumination_limits(illuminations, settings, what)`: sources and measured values
  of validated illuminations against ``max_sources`` and ``max_angles`` (413).
- `canonical_definition(request)`: the definition that is hashed and stored.
- `register_rig(store, rigs, settings, request)`: idempotent registration -> (rig, created).
- `load_rig(store, rigs, rig_id)`: the rig value through the cache, or `RigNotFound`; the
  one way computations (simulate, training, images) get a rig.
- `read_rig(store, rigs, rig_id)`: the same after checking the store still holds it (the
  rig's own GETs).
- `list_rigs`, `delete_rig`: listing and deletion (forgets the rig and, with cascade, its
  estimators in the caches).
- `rig_out(rig)`, `system_matrix_out(rig)`: the response models; `rig_geometry(rig)`
  the drawable geometry of a rig's illuminations (source positions from `models`).
- `simulate(rig, request, settings)`: pixel values for BRDFs or model parameters.

No physics lives here: H comes from `models.system.system_matrix`, simulated values from
`models.system.simulate` / `simulate_exact`, sample BRDFs from `models.reflectance`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from models.directions import DirectionSet
from models.domain import Domain, channel_gains, domain_of, is_hemisphere
from models.errors import BRDFModelError
from models.grid import AngleGrid, grid_size
from models.lights import (
    DistantSource,
    PointSources,
    SourceArray,
    illumination_from_spec,
    nominal_angle_deg,
)
from models.noise import NoNoise
from models.normals import materials_times_normals, normal_distribution
from models.reflectance import parameter_combinations, sample_brdfs
from models.sample_sets import sample_set
from models.system import condition_number, simulate_exact, system_matrix
from models.system import simulate as simulate_on_grid
from service.errors import Conflict, RigNotFound, Unprocessable
from service.identity import rig_id as make_rig_id
from service.limits import too_large
from service.rigs.schemas import (
    AngleRange,
    CameraSpec,
    DirectionsOut,
    IlluminationGeometry,
    RigDefinition,
    RigOut,
    SimulateOut,
    SimulateRequest,
    SourcePosition,
    SystemMatrixOut,
)
from service.settings import Settings
from service.storage.base import NotFoundError, Store, StoredRig, utc_now
from service.storage.cache import ValueCache

__all__ = [
    "Rig",
    "canonical_definition",
    "check_illumination_limits",
    "count_combinations",
    "delete_rig",
    "directions_out",
    "list_rigs",
    "load_rig",
    "read_rig",
    "register_rig",
    "rig_geometry",
    "rig_out",
    "simulate",
    "system_matrix_out",
]


@dataclass(frozen=True, eq=False)
class Rig:
    """A stored rig as a value: its definition parsed once into `models` values, and H.

    Built once per process and rig (`load_rig` caches it by id, like estimators), so a
    request never re-parses the definition, rebuilds the domain or refactors H.

    Attributes
    ----------
    id : str
        The content id.
    label : str or None
        The first registration's label.
    created_at : str
        Time of the first registration (ISO 8601 UTC).
    definition : mapping
        The canonical definition (as hashed).
    domain : AngleGrid or DirectionSet
        The n incidence angles (in-plane rig) or directions (hemisphere rig).
    illuminations : tuple
        The m illuminations (`models.lights` values).
    view_deg : float or None
        In-plane rigs: the camera angle in degrees.
    sensitivity : float
        Camera total sensitivity s.
    channel_sensitivity : tuple of float or None
        Per-channel relative sensitivities (RGB image stacks), if given.
    H : (m, n) ndarray
        The system matrix s L (read-only).
    """

    id: str
    label: str | None
    created_at: str
    definition: Mapping[str, Any]
    domain: Domain
    illuminations: tuple[Any, ...]
    view_deg: float | None
    sensitivity: float
    channel_sensitivity: tuple[float, ...] | None
    H: np.ndarray

    @property
    def m(self) -> int:
        """Number of illuminations."""
        return int(self.H.shape[0])

    @property
    def n(self) -> int:
        """Number of grid angles or domain directions."""
        return self.domain.n

    @property
    def hemisphere(self) -> bool:
        """Whether this is a hemisphere rig (its domain a `DirectionSet`)."""
        return is_hemisphere(self.domain)

    @property
    def grid(self) -> AngleGrid:
        """The angle grid of an in-plane rig.

        Raises
        ------
        Unprocessable
            For a hemisphere rig (what asks for a grid works in the incidence plane).
        """
        if isinstance(self.domain, AngleGrid):
            return self.domain
        raise Unprocessable(
            f"rig {self.id!r} is a hemisphere rig (directions, no angle grid); this "
            "operation works on in-plane rigs (angles_deg) only"
        )

    @property
    def camera(self) -> tuple[float, float, float]:
        """The unit direction towards the camera (hemisphere frame; +z for in-plane rigs)."""
        camera = self.definition.get("camera") or {}
        x, y, z = (float(c) for c in camera.get("direction", (0.0, 0.0, 1.0)))
        norm = math.sqrt(x * x + y * y + z * z)
        return (x / norm, y / norm, z / norm)

    @property
    def pixel_size_cm(self) -> float | None:
        """Hemisphere rigs: the camera's pixel on the object (each pixel its own point)."""
        value = (self.definition.get("camera") or {}).get("pixel_size_cm")
        return None if value is None else float(value)

    @property
    def principal_point_px(self) -> tuple[float, float] | None:
        """The camera's principal point (cx, cy) in pixels (None: the image's centre)."""
        value = (self.definition.get("camera") or {}).get("principal_point_px")
        return None if value is None else (float(value[0]), float(value[1]))

    @cached_property
    def condition_number(self) -> float | None:
        """The 2-norm condition number of H (None if rank-deficient); computed once."""
        return _condition_number(self.H)

    @cached_property
    def channel_gains(self) -> np.ndarray | None:
        """Per-channel light factors (m, C) of RGB intensities, None if all are scalar."""
        return channel_gains(self.illuminations)

    @classmethod
    def from_stored(
        cls,
        stored: StoredRig,
        domain: Domain | None = None,
        illuminations: tuple[Any, ...] | None = None,
    ) -> Rig:
        """Parse a stored rig (``domain``, ``illuminations``: when the caller built them).

        Raises
        ------
        models.errors.BRDFModelError
            For an invalid domain or illumination (rendered as 422).
        """
        definition = stored.definition
        channels = definition.get("channel_sensitivity")
        view = definition.get("view_deg")
        return cls(
            id=stored.id,
            label=stored.label,
            created_at=stored.created_at,
            definition=definition,
            domain=domain if domain is not None else domain_of(definition),
            illuminations=illuminations
            if illuminations is not None
            else tuple(illumination_from_spec(spec) for spec in definition["illuminations"]),
            view_deg=None if view is None else float(view),
            sensitivity=float(definition.get("sensitivity", 1.0)),
            channel_sensitivity=tuple(float(c) for c in channels) if channels else None,
            H=stored.H,
        )


def canonical_definition(request: RigDefinition) -> dict[str, Any]:
    """Return the definition that identifies a rig: validated, defaults filled, no label.

    Optional members left out and members given as ``null`` agree (both are dropped);
    numbers are the validated floats (so ``1``, ``1.0`` and ``1e0`` agree).
    """
    return request.model_dump(mode="json", exclude={"label"}, exclude_none=True)


#: A grid size beyond every limit (and exactly representable as a float).
_UNCOUNTABLE = 2**53


def _grid_size(angles: AngleRange | list[float]) -> int:
    """Number of angles a grid spec makes, computed without building it."""
    if isinstance(angles, list):
        return len(angles)
    if not angles.step > 0 or angles.stop < angles.start:
        return 0  # models refuses it with a clear message
    span = (angles.stop - angles.start) / angles.step
    # A subnormal step overflows the span to inf: more angles than any limit, not a crash.
    if not math.isfinite(span) or span >= _UNCOUNTABLE:
        return _UNCOUNTABLE
    return grid_size(angles.start, angles.stop, angles.step)


def _check_rig_limits(request: RigDefinition, settings: Settings) -> None:
    m = len(request.illuminations)
    if m > settings.max_illuminations:
        raise too_large("illuminations", m, settings.max_illuminations, "max_illuminations")
    if request.angles_deg is not None:
        n = _grid_size(request.angles_deg)
        if n > settings.max_angles:
            raise too_large("grid angles", n, settings.max_angles, "max_angles")
    elif isinstance(request.directions, list):
        _check_directions(len(request.directions), settings)
    elif request.directions is not None:
        _check_resolution(request.directions.hemisphere.resolution_deg, settings)
    check_illumination_limits(request.illuminations, settings, hemisphere=request.is_hemisphere)
    # H costs one ray per source and angle bracket: bound the whole rig's sources (CPU).
    total = sum(_source_count(illumination) for illumination in request.illuminations)
    if total > settings.max_rig_sources:
        raise too_large(
            "point sources in all illuminations", total, settings.max_rig_sources,
            "max_rig_sources",
        )  # fmt: skip


def _check_resolution(resolution_deg: float, settings: Settings) -> None:
    """Refuse a resolution far too fine before its set is built (a subnormal one too).

    A hemisphere at r radians holds about 2 pi / r^2 directions (within a few per cent),
    so one estimated at more than 4 times the limit cannot fit; closer ones are built and
    counted exactly.
    """
    r = math.radians(resolution_deg)
    estimate = 2.0 * math.pi / (r * r) if r > 1e-100 else math.inf
    if estimate > 4.0 * settings.max_directions:
        size = int(estimate) if estimate < _UNCOUNTABLE else _UNCOUNTABLE
        what = f"domain directions (estimated, at resolution_deg {resolution_deg:g})"
        raise too_large(what, size, settings.max_directions, "max_directions")


def _check_directions(n: int, settings: Settings) -> None:
    if n > settings.max_directions:
        raise too_large("domain directions", n, settings.max_directions, "max_directions")


def _source_count(illumination: Any) -> int:
    sources = getattr(illumination, "point_sources", None) or getattr(illumination, "points", None)
    array = getattr(illumination, "source_array", None)
    if sources is not None:
        return len(sources)
    if getattr(illumination, "point", None) is not None:
        return 1
    return array.count if array else 0


def check_illumination_limits(
    illuminations: Sequence[Any],
    settings: Settings,
    what: str = "illumination",
    *,
    hemisphere: bool = False,
) -> None:
    """Check validated illuminations (`service.rigs.schemas.Illumination`) against limits.

    Parameters
    ----------
    illuminations : sequence
        Validated illuminations (rig or relighting targets).
    settings : Settings
        ``max_sources`` and ``max_angles``.
    what : str
        How to name one in an error (``"illumination"``, ``"target"``); numbered from 0.
    hemisphere : bool
        Whether they light a hemisphere rig (measured values bounded by
        ``max_directions``, not ``max_angles``).

    Raises
    ------
    PayloadTooLarge
        More sources than ``max_sources`` or measured values than ``max_angles``
        (``max_directions`` on a hemisphere rig).
    """
    setting = "max_directions" if hemisphere else "max_angles"
    for index, illumination in enumerate(illuminations):
        count = _source_count(illumination)
        if count > settings.max_sources:
            raise too_large(
                f"point sources in {what} {index}", count, settings.max_sources, "max_sources"
            )
        measured = getattr(illumination, "measured", None)
        limit = getattr(settings, setting)
        if measured is not None and len(measured) > limit:
            raise too_large(f"measured values in {what} {index}", len(measured), limit, setting)


def register_rig(
    store: Store, rigs: ValueCache[Rig], settings: Settings, request: RigDefinition
) -> tuple[Rig, bool]:
    """Register a rig, or return the stored one with the same id.

    The domain and the illuminations are built once, H is computed from them, and the
    value that is stored is the one cached (the store does not decode what it just wrote).

    Parameters
    ----------
    store : Store
        The store.
    rigs : ValueCache
        The application's cache of rig values.
    settings : Settings
        Limits.
    request : RigDefinition
        The posted rig.

    Returns
    -------
    rig : Rig
    created : bool
        False if the rig was stored before (its first label is kept).
    """
    _check_rig_limits(request, settings)
    definition = canonical_definition(request)
    identity = make_rig_id(definition)
    try:
        stored = store.get_rig(identity)
    except NotFoundError:
        pass
    else:
        return rigs.get_or_load(identity, lambda: Rig.from_stored(stored)), False
    domain = domain_of(definition)
    if isinstance(domain, DirectionSet):
        _check_directions(domain.n, settings)
    illuminations = tuple(illumination_from_spec(spec) for spec in definition["illuminations"])
    H = system_matrix(illuminations, domain, float(definition.get("sensitivity", 1.0)))
    candidate = StoredRig(
        id=identity,
        label=request.label,
        definition=definition,
        created_at=utc_now(),
        H=np.ascontiguousarray(H, dtype=np.float64),
    )
    stored, created = store.put_rig(candidate)
    if not created:  # registered meanwhile by another request: its label and time hold
        return rigs.get_or_load(identity, lambda: Rig.from_stored(stored)), False
    rig = Rig.from_stored(stored, domain=domain, illuminations=illuminations)
    return rigs.get_or_load(identity, lambda: rig), True


def load_rig(store: Store, rigs: ValueCache[Rig], rig_id: str) -> Rig:
    """Return the rig value, from the cache or loaded (H verified) once from the store.

    Raises
    ------
    RigNotFound
        If no such rig is stored (404).
    """

    def load() -> Rig:
        return Rig.from_stored(_fetch(store, rig_id))

    return rigs.get_or_load(rig_id, load)


def read_rig(store: Store, rigs: ValueCache[Rig], rig_id: str) -> Rig:
    """Return the rig value after checking that the store still holds the rig.

    For reads of the rig resource itself (``GET /rigs/{id}``, its system matrix): with
    several workers, a rig deleted by another one is a 404 here at once, while the
    computations (`load_rig`) may use a cached value, whose numbers never change.

    Raises
    ------
    RigNotFound
        If no such rig is stored (404).
    """
    stored = _fetch(store, rig_id)
    return rigs.get_or_load(rig_id, lambda: Rig.from_stored(stored))


def _fetch(store: Store, rig_id: str) -> StoredRig:
    try:
        return store.get_rig(rig_id)
    except NotFoundError:
        raise RigNotFound(rig_id) from None


def list_rigs(
    store: Store, rigs: ValueCache[Rig], limit: int, offset: int
) -> tuple[list[Rig], int]:
    """Return one page of rig values (oldest first) and their total."""
    items, total = store.list_rigs(limit, offset)
    return [
        rigs.get_or_load(item.id, lambda item=item: Rig.from_stored(item)) for item in items
    ], total


def _estimator_ids(store: Store, rig_id: str) -> list[str]:
    ids: list[str] = []
    offset, page = 0, 500
    while True:
        items, total = store.list_estimators(rig_id, page, offset)
        ids.extend(item.id for item in items)
        offset += len(items)
        if not items or offset >= total:
            return ids


def delete_rig(
    store: Store,
    rigs: ValueCache[Rig],
    estimators: ValueCache[Any],
    rig_id: str,
    cascade: bool,
) -> None:
    """Delete a rig; with ``cascade`` also its estimators (all forgotten in the caches).

    Raises
    ------
    RigNotFound
        If there is no such rig.
    service.storage.HasEstimatorsError
        If it has estimators and ``cascade`` is false (rendered as 409).
    """
    try:
        doomed = _estimator_ids(store, rig_id) if cascade else []
        store.delete_rig(rig_id, cascade)
    except NotFoundError:
        raise RigNotFound(rig_id) from None
    finally:
        rigs.invalidate(rig_id)
    estimators.invalidate_many(doomed)


def _condition_number(H: np.ndarray) -> float | None:
    """`models.system.condition_number`, None (JSON null) when H is singular."""
    value = condition_number(H)
    return value if math.isfinite(value) else None


def _illumination_geometry(illumination: Any, grid: AngleGrid) -> IlluminationGeometry:
    if isinstance(illumination, SourceArray):
        kind = "source_array"
        sources = illumination.point_sources().sources
    elif isinstance(illumination, PointSources):
        kind, sources = "point_sources", illumination.sources
    else:
        kind = "distant" if isinstance(illumination, DistantSource) else "measured"
        sources = ()
    try:
        nominal: float | None = nominal_angle_deg(illumination, grid)
    except BRDFModelError:  # a measured distribution of zeros has no mean angle
        nominal = None
    return IlluminationGeometry(
        kind=kind,
        nominal_deg=nominal,
        sources=[
            SourcePosition(x_cm=source.x_cm, z_cm=source.z_cm, intensity=source.intensity)
            for source in sources
        ],
    )


def _unit(vector: Sequence[float]) -> list[float] | None:
    norm = math.sqrt(sum(c * c for c in vector))
    return [c / norm for c in vector] if norm > 0.0 else None


def _mean_intensity(intensity: float | Sequence[float]) -> float:
    return float(np.mean(intensity))


def _hemisphere_geometry(spec: Mapping[str, Any]) -> IlluminationGeometry:
    """The drawing of one hemisphere illumination, read from its rig JSON."""
    ((kind, body),) = ((k, v) for k, v in spec.items() if k != "kind")
    if kind == "directional":
        return IlluminationGeometry(
            kind=kind, nominal_deg=None, direction=_unit(body["direction"]), sources=[]
        )
    if kind == "measured":
        return IlluminationGeometry(kind=kind, nominal_deg=None, direction=None, sources=[])
    leds = [body] if kind == "point" else list(body)
    positions = np.array([led["position_cm"] for led in leds], dtype=np.float64)
    return IlluminationGeometry(
        kind=kind,
        nominal_deg=None,
        direction=_unit(positions.mean(axis=0).tolist()),
        sources=[
            SourcePosition(
                x_cm=float(x), y_cm=float(y), z_cm=float(z),
                intensity=_mean_intensity(led.get("intensity", 1.0)),
            )
            for (x, y, z), led in zip(positions, leds, strict=True)
        ],
    )  # fmt: skip


def rig_geometry(rig: Rig) -> list[IlluminationGeometry]:
    """Return the geometry of each illumination (`service.rigs.schemas.IlluminationGeometry`).

    In-plane rigs: source positions are those `models.lights` computes (a source array's
    sources on its light plane); a distant light or a measured distribution has none, only
    its angle. Hemisphere rigs: each light's direction and its LEDs' positions as defined.
    """
    if isinstance(rig.domain, AngleGrid):
        return [_illumination_geometry(item, rig.domain) for item in rig.illuminations]
    return [_hemisphere_geometry(spec) for spec in rig.definition["illuminations"]]


def rig_out(rig: Rig, *, with_condition: bool = True) -> RigOut:
    """Return the response of a rig (lists leave out the condition number and geometry)."""
    if rig.hemisphere:  # the members of one kind of rig only (answers hold what is set)
        own: dict[str, Any] = {"camera": CameraSpec(**rig.definition["camera"])}
    else:
        own = {"view_deg": rig.view_deg, "angles_deg": rig.grid.degrees.tolist()}
    return RigOut(
        id=rig.id,
        label=rig.label,
        created_at=rig.created_at,
        domain="hemisphere" if rig.hemisphere else "plane",
        m=rig.m,
        n=rig.n,
        **own,
        sensitivity=rig.sensitivity,
        channel_sensitivity=rig.definition.get("channel_sensitivity"),
        condition_number=rig.condition_number if with_condition else None,
        geometry=rig_geometry(rig) if with_condition else None,
        definition=_definition_out(rig.definition),
    )


def _definition_out(definition: Mapping[str, Any]) -> dict[str, Any]:
    """The stored definition with each illumination's ``kind`` (its one member's name).

    The stored (and hashed) form has no kinds; answers carry them for clients that tell
    the illumination forms apart by ``kind`` (the discriminator of the OpenAPI document).
    """
    illuminations = [{"kind": next(iter(spec)), **spec} for spec in definition["illuminations"]]
    return {**definition, "illuminations": illuminations}


def system_matrix_out(rig: Rig) -> SystemMatrixOut:
    """Return the JSON response of a rig's system matrix (H as an array for orjson)."""
    angles = {} if rig.hemisphere else {"angles_deg": rig.grid.degrees}
    return SystemMatrixOut.model_construct(rig_id=rig.id, m=rig.m, n=rig.n, H=rig.H, **angles)


def directions_out(rig: Rig) -> DirectionsOut:
    """Return a hemisphere rig's directions and solid angles; `Conflict` for an in-plane rig."""
    if not isinstance(rig.domain, DirectionSet):
        raise Conflict(
            f"rig {rig.id!r} is an in-plane rig: its domain is the angle grid angles_deg "
            "(GET /v1/rigs/{rig_id}), not hemisphere directions"
        )
    return DirectionsOut.model_construct(
        rig_id=rig.id,
        n=rig.n,
        directions=rig.domain.vectors,
        solid_angles_sr=rig.domain.solid_angles,
    )


def count_combinations(parameters: Mapping[str, Any]) -> int:
    """Number of combinations of parameter lists (a number counts as a list of one)."""
    count = 1
    for values in parameters.values():
        count *= len(values) if isinstance(values, list) else 1
    return count


def _check_result_values(count: int, width: int, settings: Settings) -> None:
    """Refuse a simulation of ``count`` vectors of ``width`` numbers over the limit (413)."""
    values = count * width
    if values > settings.max_result_values:
        raise too_large(
            f"numbers to simulate ({count} vectors x {width} values: BRDF and pixels)",
            values,
            settings.max_result_values,
            "max_result_values",
        )


def simulate(rig: Rig, request: SimulateRequest, settings: Settings) -> SimulateOut:
    """Simulate pixel values on a rig.

    With ``brdfs``: v = H rho (+ noise), rho BRDFs on the grid or reflectance fields on
    a hemisphere rig's directions. With ``model`` and ``parameters``: every combination
    of the parameter lists (on a hemisphere rig under every normal of ``normal`` or
    ``normals``), as H rho of its BRDF (field) on the domain or, with ``exact``, by the
    ray-exact forward model; the BRDFs (fields) and parameters are returned too.

    Returns
    -------
    SimulateOut
        With the arrays as ndarrays (written by the orjson response, not validated).

    Raises
    ------
    PayloadTooLarge
        If the pixel count exceeds ``max_pixels_per_request``.
    Unprocessable
        For the hemisphere members (normal, normals, position_cm) on an in-plane rig.
    models.errors.BRDFModelError
        For BRDFs of the wrong length, unknown families or parameters out of range.
    """
    noise = request.noise.to_noise() if request.noise is not None else NoNoise()
    common = {
        "rig_id": rig.id,
        "exact": request.exact,
        "noise": noise.to_spec(),
        "seed": request.seed,
    }
    if request.brdfs is not None:
        count = len(request.brdfs)
        limit = settings.max_pixels_per_request
        if count > limit:
            raise too_large("BRDFs to simulate", count, limit, "max_pixels_per_request")
        _check_result_values(count, rig.n + rig.m, settings)
        rho = np.asarray(request.brdfs, dtype=np.float64)
        pixels = simulate_on_grid(_point_matrix(rig, request), rho, noise, request.seed)
        if not rig.hemisphere:
            common["angles_deg"] = rig.grid.degrees
        return SimulateOut.model_construct(pixels=pixels, brdf=None, parameters=None, **common)
    if rig.hemisphere:
        return _simulate_hemisphere(rig, request, settings, noise, common)
    given = [k for k in ("normal", "normals", "position_cm") if getattr(request, k) is not None]
    if given:
        raise Unprocessable(
            f"{', '.join(given)} apply to hemisphere rigs (directions); on an in-plane rig "
            "the normal is +z and the point the origin"
        )
    return _simulate_plane(rig, request, settings, noise, common)


def _point_matrix(rig: Rig, request: SimulateRequest) -> np.ndarray:
    """H at the request's ``position_cm`` (the rig's stored H at the origin)."""
    if request.position_cm is None:
        return rig.H
    if not rig.hemisphere:
        raise Unprocessable(
            "position_cm applies to hemisphere rigs (directions); an in-plane rig's lights "
            "reach the origin"
        )
    return system_matrix(
        rig.illuminations, rig.domain, rig.sensitivity, point_cm=request.position_cm
    )


def _model_count(request: SimulateRequest, normals: int, settings: Settings) -> int:
    assert request.parameters is not None
    count = count_combinations(request.parameters) * normals
    limit = settings.max_pixels_per_request
    if count > limit:
        raise too_large("parameter combinations", count, limit, "max_pixels_per_request")
    return count


def _simulate_plane(
    rig: Rig, request: SimulateRequest, settings: Settings, noise: Any, common: dict[str, Any]
) -> SimulateOut:
    assert request.model is not None and request.parameters is not None
    limit = settings.max_pixels_per_request
    _check_result_values(_model_count(request, 1, settings), rig.n + rig.m, settings)
    combos = parameter_combinations(request.model, request.parameters, max_count=limit)
    rho = sample_brdfs(request.model, rig.grid, rig.view_deg, request.parameters, max_count=limit)
    if request.exact:
        pixels = simulate_exact(
            request.model,
            combos,
            rig.illuminations,
            rig.view_deg,
            rig.sensitivity,
            grid=rig.grid,
            noise=noise,
            seed=request.seed,
        )
    else:
        pixels = simulate_on_grid(rig.H, rho, noise, request.seed)
    return SimulateOut.model_construct(
        pixels=pixels, brdf=rho, parameters=combos, angles_deg=rig.grid.degrees, **common
    )


def _simulate_hemisphere(
    rig: Rig, request: SimulateRequest, settings: Settings, noise: Any, common: dict[str, Any]
) -> SimulateOut:
    """Fields of every combination under every normal, and their pixel values."""
    assert request.model is not None and request.parameters is not None
    normals = normal_distribution(request.normals or [request.normal or [0.0, 0.0, 1.0]])
    count = _model_count(request, normals.shape[0], settings)
    _check_result_values(count, rig.n + rig.m + 3, settings)
    grid_set = sample_set({"model": request.model, "parameters": _lists(request.parameters)})
    field = grid_set.fields(rig.domain.vectors, normals, rig.camera)
    combos, tiled = materials_times_normals(
        parameter_combinations(request.model, request.parameters, max_count=count), normals
    )
    if request.exact:  # each point source along its own ray to the point, not binned
        pixels = simulate_exact(
            request.model,
            combos,
            rig.illuminations,
            None,
            rig.sensitivity,
            grid=rig.domain,
            noise=noise,
            seed=request.seed,
            normal=tiled,
            position_cm=request.position_cm,
            camera=rig.camera,
        )
    else:
        pixels = simulate_on_grid(_point_matrix(rig, request), field, noise, request.seed)
    return SimulateOut.model_construct(
        pixels=pixels, field=field, normals=tiled, parameters=combos, **common
    )


def _lists(parameters: Mapping[str, Any]) -> dict[str, list[float]]:
    return {
        name: list(values) if isinstance(values, list) else [values]
        for name, values in parameters.items()
    }
