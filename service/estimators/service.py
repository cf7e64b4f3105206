"""The work behind the estimator endpoints: train, store, load (cached), estimate.

Offers:

- `TrainingJob`: a validated training request: method, samples (BRDFs or a parameter
  grid), noise, and the canonical request that identifies it.
- `job_from_json(request)`, `job_from_npy(samples, method, noise)`: build a job.
- `train_estimator(store, cache, settings, rig_id, job)`: idempotent training ->
  (stored, created); concurrent requests for one estimator train it once per process and
  the store keeps one row.
- `LoadedEstimator`: what the cache holds: the `models` value and its rig's id.
- `load_estimator(store, cache, estimator_id)`: the loaded estimator, through the
  in-memory cache (read and SHA-256-verified from the store once). The one way every
  endpoint (estimate, matrix, images) loads an estimator.
- `cached_estimator(cache, stored)`: the loaded value of a stored estimator.
- `rebuild(stored)`: `models.estimators.estimator_from_stored` (the registry of kinds)
  by kind.
- `estimator_out`, `matrix_out`, `estimate`: the response models.
- `get_estimator`, `list_estimators`, `delete_estimator`.

The numbers come from `models`: each method trains through its registered
`models.estimators.kinds.Training` (`models.estimators.kinds.training_method`), which
also says which forms of samples it takes.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np

from models.estimators import BrdfEstimator, estimator_from_stored
from models.estimators.kinds import TrainingInput, training_method
from models.noise import NoiseModel, NoNoise
from models.priors import get_prior
from models.sample_rows import SampleRows
from models.sample_sets import sample_set
from service.errors import Conflict, EstimatorNotFound, RigNotFound, Unprocessable
from service.estimators.schemas import (
    LINEAR_METHODS,
    EstimateOut,
    EstimatorMatrixOut,
    EstimatorOut,
    PredictedError,
    TrainRequest,
)
from service.estimators.schemas import METHODS as TRAINING_METHODS
from service.identity import array_digest, estimator_id
from service.limits import too_large
from service.rigs.service import Rig, count_combinations, load_rig
from service.schemas import (
    MAX_REFLECTANCE,
    BrdfSamples,
    MixtureSamples,
    ModelSamples,
    PriorSamples,
    RandomSamples,
)
from service.settings import Settings
from service.storage.base import NotFoundError, Store, StoredEstimator, utc_now
from service.storage.cache import ValueCache

__all__ = [
    "INCLUDES",
    "LoadedEstimator",
    "TrainingJob",
    "cached_estimator",
    "check_answer_size",
    "delete_estimator",
    "estimate",
    "estimate_arrays",
    "estimator_out",
    "get_estimator",
    "job_from_json",
    "job_from_npy",
    "list_estimators",
    "load_estimator",
    "matrix_out",
    "pixel_count",
    "rebuild",
    "train_estimator",
]

AnyEstimator = BrdfEstimator

INCLUDES = ("weights", "error_std")
"""What ``?include=`` adds to a wiener_mixture estimate."""


@dataclass(frozen=True)
class LoadedEstimator:
    """A loaded estimator as the cache holds it.

    Attributes
    ----------
    estimator : models.estimators.BrdfEstimator
        The `models` value (any kind).
    rig_id : str
        Its rig (image requests need the rig's system matrix and sensitivities).
    hemisphere : bool
        Whether its rig is a hemisphere rig (it estimates reflectance fields on the rig's
        directions, from which estimates derive normals, albedo and Ward maps).
    """

    estimator: AnyEstimator
    rig_id: str
    hemisphere: bool = False


@dataclass(frozen=True)
class TrainingJob:
    """A validated training request.

    Attributes
    ----------
    method : str
        Training method.
    brdfs : (N, n) ndarray or None
        Explicit sample BRDFs.
    model : str or None
        Family of a parameter grid (``samples.model``) or, for model_fit, the fitted family.
    parameters : dict or None
        Parameter lists of the grid (numbers as one-element lists).
    noise : models.noise.NoiseModel
        The noise (its ``to_spec()`` is the form hashed and stored).
    families : tuple of str or None
        For model_fit with model "auto": the families to choose from (None: all).
    components : tuple of (str, tuple of dict), optional
        The sample sets of the forms of issue 10 (random, layered, prior, mixture, and
        any form for wiener_mixture): per component its label and its sets (in the
        `models.sample_sets.sample_set` form, explicit BRDFs as arrays), pooled into one
        component. The other methods pool every component into one set.
    spec : dict, optional
        The canonical JSON of those samples (explicit BRDFs as their digest).
    split : int, optional
        wiener_mixture: split the one pooled set into this many components.
    weights : tuple of float, optional
        wiener_mixture: the components' prior weights.
    """

    method: str
    brdfs: np.ndarray | None
    model: str | None
    parameters: dict[str, list[float]] | None
    noise: NoiseModel
    families: tuple[str, ...] | None = None
    components: tuple[tuple[str, tuple[dict[str, Any], ...]], ...] | None = None
    spec: dict[str, Any] | None = None
    split: int | None = None
    weights: tuple[float, ...] | None = None

    def canonical(self) -> dict[str, Any]:
        """The canonical training request (hashed with the rig id into the estimator id).

        Explicit BRDFs enter as their digest and shape, so the same samples sent as JSON
        or as .npy (float64 values) give the same estimator.
        """
        request: dict[str, Any] = {"method": self.method, "noise": self.noise.to_spec()}
        if self.spec is not None:
            request["samples"] = self.spec
            request["components"] = self.split
        elif self.brdfs is not None:
            request["samples"] = {
                "brdfs": {"sha256": array_digest(self.brdfs), "shape": list(self.brdfs.shape)}
            }
        elif self.parameters is not None:
            request["samples"] = {"model": self.model, "parameters": self.parameters}
        if training_method(self.method).fits_family:
            request["model"] = self.model
        if self.families is not None:
            request["families"] = list(self.families)
        return {key: value for key, value in request.items() if value is not None}


def _lists(parameters: Mapping[str, list[float] | float]) -> dict[str, list[float]]:
    return {
        name: list(values) if isinstance(values, list) else [values]
        for name, values in parameters.items()
    }


def _normals(samples: Any) -> dict[str, Any]:
    """A sample set's ``normals`` member as JSON (``{}`` when it has none)."""
    normals = getattr(samples, "normals", None)
    if normals is None:
        return {}
    return {"normals": normals if isinstance(normals, list) else normals.model_dump()}


def _set_spec(samples: Any) -> tuple[str, tuple[dict[str, Any], ...], dict[str, Any]]:
    """One sample-set schema -> its label, its `models` sets, and its canonical JSON."""
    if isinstance(samples, BrdfSamples):
        brdfs = np.asarray(samples.brdfs, dtype=np.float64)
        digest = {"sha256": array_digest(brdfs), "shape": list(brdfs.shape)}
        return "brdfs", ({"brdfs": brdfs},), {"brdfs": digest}
    normals = _normals(samples)
    if isinstance(samples, ModelSamples):
        spec = {"model": samples.model, "parameters": _lists(samples.parameters), **normals}
        return samples.model, (spec,), spec
    if isinstance(samples, PriorSamples):
        prior = get_prior(samples.prior)
        sets = tuple({**s.to_spec(), **normals} for _, s in prior.components)
        return prior.name, sets, {"prior": prior.name, **normals}
    # random and layered sets: their canonical form is the models value's own
    canonical = sample_set(samples.model_dump(exclude_none=True)).to_spec()
    label = samples.model if isinstance(samples, RandomSamples) else "layered"
    return label, (canonical,), canonical


def _prior_bounds(name: str, family: str) -> dict[str, list[float]]:
    """model_fit with a prior: each parameter's range over the prior's `family` sets."""
    bounds: dict[str, list[float]] = {}
    for _, samples in get_prior(name).components:
        spec = samples.to_spec()
        if spec.get("model") != family:
            continue
        for parameter, values in (spec.get("parameters") or spec.get("ranges") or {}).items():
            values = values if isinstance(values, list) else [values]
            low, high = bounds.get(parameter, [min(values), max(values)])
            bounds[parameter] = [min(low, *values), max(high, *values)]
    if not bounds:
        raise Unprocessable(
            f"prior {name!r} has no {family} sample set to bound a {family} fit; give "
            f'{{"model": "{family}", "parameters": {{...}}}} or a prior with {family} sets'
        )
    return bounds


def job_from_json(request: TrainRequest) -> TrainingJob:
    """Build a training job from the JSON request.

    Explicit BRDFs and parameter grids for the methods other than wiener_mixture keep
    the canonical form they had before issue 10, so their estimator ids do not change.

    Raises
    ------
    models.errors.BRDFModelError
        For a sample set the core refuses (unknown family or parameter, a range outside
        a parameter's valid range, ...), rendered as 422.
    """
    noise = request.noise.to_noise() if request.noise is not None else NoNoise()
    samples = request.samples
    method = request.method
    training = training_method(method)
    if training.fits_family and isinstance(samples, PriorSamples):
        assert request.model is not None
        return TrainingJob(
            method, None, request.model, _prior_bounds(samples.prior, request.model), noise
        )
    if not training.mixes_sets:
        if isinstance(samples, BrdfSamples):
            return TrainingJob(method, np.asarray(samples.brdfs, dtype=np.float64), None, None,
                               noise)  # fmt: skip
        if isinstance(samples, ModelSamples) and samples.normals is None:
            return TrainingJob(method, None, samples.model, _lists(samples.parameters), noise)
        if samples is None:
            families = tuple(request.families) if request.families is not None else None
            return TrainingJob(method, None, request.model, None, noise, families)
    if isinstance(samples, MixtureSamples):
        parts = [_set_spec(entry) for entry in samples.mixture]
        weights = None if samples.weights is None else tuple(samples.weights)
        spec: dict[str, Any] = {"mixture": [canonical for _, _, canonical in parts]}
        if weights is not None:
            spec["weights"] = list(weights)
        components = tuple((label, sets) for label, sets, _ in parts)
        return TrainingJob(method, None, None, None, noise, components=components, spec=spec,
                           weights=weights)  # fmt: skip
    label, sets, spec = _set_spec(samples)
    if training.mixes_sets and isinstance(samples, PriorSamples) and not request.components:
        # a prior's own components, one Gaussian each
        components = tuple(
            (component_label, ({**s.to_spec(), **_normals(samples)},))
            for component_label, s in get_prior(samples.prior).components
        )
        return TrainingJob(method, None, None, None, noise, components=components, spec=spec)
    split = request.components if training.mixes_sets else None
    return TrainingJob(method, None, None, None, noise, components=((label, sets),), spec=spec,
                       split=split)  # fmt: skip


def job_from_npy(samples: np.ndarray, method: str | None, noise: NoiseModel) -> TrainingJob:
    """Build a training job from uploaded ``.npy`` sample BRDFs (N, n).

    Raises
    ------
    Unprocessable
        If the method is missing or not linear (model_fit takes a JSON parameter grid),
        the array is not 2-D, or it holds NaN/inf or huge values.
    """
    if method is None:
        raise Unprocessable(
            "an .npy training body needs the query parameter method (one of "
            f"{', '.join(LINEAR_METHODS)})"
        )
    if method not in TRAINING_METHODS or not training_method(method).from_vectors:
        raise Unprocessable(
            f"method {method!r} cannot be trained from .npy BRDFs; expected one of "
            f"{', '.join(LINEAR_METHODS)} (model_fit takes a JSON parameter grid)"
        )
    if samples.ndim != 2 or 0 in samples.shape:
        raise Unprocessable(
            f"the .npy sample BRDFs have shape {samples.shape}; expected (N, n): one BRDF of "
            "n grid values per row"
        )
    brdfs = np.ascontiguousarray(samples, dtype=np.float64)
    if not np.all(np.isfinite(brdfs)):
        raise Unprocessable("the .npy sample BRDFs contain NaN or inf; expected finite values")
    largest = float(np.max(np.abs(brdfs)))
    if largest > MAX_REFLECTANCE:
        raise Unprocessable(
            f"the .npy sample BRDFs hold a value of magnitude {largest:.3g}; expected "
            f"luminance factors within +-{MAX_REFLECTANCE:g}"
        )
    return TrainingJob(method, brdfs, None, None, noise)


def _set_count(spec: Mapping[str, Any]) -> int:
    if "normals" in spec:
        return sample_set(spec).count  # materials times normals: the rows trained on
    if "brdfs" in spec:
        return int(np.shape(spec["brdfs"])[0])
    if "parameters" in spec:
        return count_combinations(spec["parameters"])
    return int(spec["count"])


def _check_sample_limits(job: TrainingJob, n: int, settings: Settings) -> None:
    if job.components is not None:
        count = sum(_set_count(spec) for _, sets in job.components for spec in sets)
    elif job.brdfs is not None:
        count = int(job.brdfs.shape[0])
    elif job.parameters is not None:
        count = count_combinations(job.parameters)
    else:
        return
    if count > settings.max_samples:
        raise too_large("training samples", count, settings.max_samples, "max_samples")
    if count * n > settings.max_sample_values:
        raise too_large(
            "training sample values (N * n)", count * n, settings.max_sample_values,
            "max_sample_values",
        )  # fmt: skip


class _KeyedLocks:
    """One lock per key, created on demand and dropped when unused."""

    def __init__(self) -> None:
        self._guard = threading.Lock()
        self._locks: dict[str, tuple[threading.Lock, int]] = {}

    @contextmanager
    def hold(self, key: str) -> Iterator[None]:
        with self._guard:
            lock, users = self._locks.get(key, (threading.Lock(), 0))
            self._locks[key] = (lock, users + 1)
        try:
            with lock:
                yield
        finally:
            with self._guard:
                lock, users = self._locks[key]
                if users == 1:
                    del self._locks[key]
                else:
                    self._locks[key] = (lock, users - 1)


_training_locks = _KeyedLocks()


def _train(job: TrainingJob, rig: Rig) -> AnyEstimator:
    """Train the job's method on the rig (`models.estimators.kinds.training_method`)."""
    if job.brdfs is not None and job.brdfs.shape[-1] != rig.n:
        what = "directions" if rig.hemisphere else "angles"
        raise Unprocessable(
            f"the sample BRDFs have {job.brdfs.shape[-1]} values each but the rig's domain "
            f"has n = {rig.n} {what}; expected one value per grid angle or direction",
            n=rig.n,
        )
    components = None
    if job.components is not None:
        components = tuple((label, _component_brdfs(sets, rig)) for label, sets in job.components)
    given = TrainingInput(
        job.noise,
        samples=job.brdfs,
        family=job.model,
        parameters=job.parameters,
        families=job.families,
        components=components,
        split=job.split,
        weights=job.weights,
    )
    return training_method(job.method).fit(rig, given)


def _component_brdfs(sets: tuple[dict[str, Any], ...], rig: Rig) -> SampleRows:
    """A component's sets as training rows on the rig's domain, made when the method asks
    for them (block by block for the Wiener methods on a dome: a prior's 100,000 fields
    are 1.9 GB); every block is checked against the reflectance bound."""
    view_deg = None if rig.hemisphere else rig.view_deg
    return SampleRows([sample_set(spec) for spec in sets], rig.domain, view_deg=view_deg,
                      camera=rig.camera, limit=MAX_REFLECTANCE)  # fmt: skip


def train_estimator(
    store: Store,
    cache: ValueCache[LoadedEstimator],
    rigs: ValueCache[Rig],
    settings: Settings,
    rig_id: str,
    job: TrainingJob,
) -> tuple[StoredEstimator, bool]:
    """Train and store an estimator, or return the stored one with the same id.

    Returns
    -------
    stored : StoredEstimator
    created : bool
        False if it was stored before (or another request stored it first).

    Raises
    ------
    RigNotFound
        If the rig is not stored.
    PayloadTooLarge
        For sample sets over ``max_samples`` or ``max_sample_values``.
    models.errors.BRDFModelError
        For requests the method cannot train (rendered as 422).
    """
    rig = load_rig(store, rigs, rig_id)
    _check_sample_limits(job, rig.n, settings)
    request = job.canonical()
    identity = estimator_id(rig.id, request)
    with _training_locks.hold(identity):
        try:
            return store.get_estimator(identity), False
        except NotFoundError:
            pass
        estimator = _train(job, rig)
        arrays, metadata = estimator.to_stored()
        if rig.hemisphere:  # the models value does not know its domain; the row does
            metadata = {**metadata, "domain": "hemisphere"}
        candidate = StoredEstimator(
            id=identity,
            rig_id=rig.id,
            request=request,
            metadata=metadata,
            created_at=utc_now(),
            arrays=arrays,
        )
        try:
            stored, created = store.put_estimator(candidate)
        except NotFoundError:
            raise RigNotFound(rig_id) from None  # deleted while training
    cache.get_or_load(identity, lambda: LoadedEstimator(estimator, rig.id, rig.hemisphere))
    return stored, created


def rebuild(stored: StoredEstimator) -> AnyEstimator:
    """Rebuild the `models` estimator from its stored parts (the registry of kinds)."""
    return estimator_from_stored(stored.arrays, stored.metadata)


def _fetch(store: Store, estimator_id: str) -> StoredEstimator:
    try:
        return store.get_estimator(estimator_id)
    except NotFoundError:
        raise EstimatorNotFound(estimator_id) from None


def load_estimator(
    store: Store, cache: ValueCache[LoadedEstimator], estimator_id: str
) -> LoadedEstimator:
    """Return the estimator, from the cache or loaded (and verified) once from the store.

    Raises
    ------
    EstimatorNotFound
        If no such estimator is stored.
    """

    def load() -> LoadedEstimator:
        return _loaded(_fetch(store, estimator_id))

    return cache.get_or_load(estimator_id, load)


def _loaded(stored: StoredEstimator) -> LoadedEstimator:
    hemisphere = stored.metadata.get("domain") == "hemisphere"
    return LoadedEstimator(rebuild(stored), stored.rig_id, hemisphere)


def _predicted(metadata: Mapping[str, Any], estimator: AnyEstimator | None) -> PredictedError:
    if estimator is not None:
        return PredictedError.model_construct(
            error_std=estimator.predicted_error_std, predicted_rmse=estimator.predicted_rmse
        )
    summary = metadata.get("summary") or {}
    rmse = metadata.get("predicted_rmse", summary.get("predicted_rmse"))
    return PredictedError(error_std=None, predicted_rmse=rmse)


def _sizes(stored: StoredEstimator) -> tuple[int, int]:
    metadata = stored.metadata
    n = len(metadata.get("angles_deg", ()))
    if "W" in stored.arrays:  # W is (n, m), or (K, n, m) for a mixture
        return int(stored.arrays["W"].shape[-1]), n
    return int(metadata.get("illumination_count", 0)), n


def estimator_out(stored: StoredEstimator, estimator: AnyEstimator | None = None) -> EstimatorOut:
    """Return the response of a stored estimator.

    ``estimator`` (the loaded value) adds the per-angle ``error_std``; without it the
    predicted RMSE comes from the stored summary.
    """
    metadata = stored.metadata
    m, n = _sizes(stored)
    hemisphere = metadata.get("domain") == "hemisphere"
    # a hemisphere estimator's "angles" are the indices of its rig's directions
    angles = {} if hemisphere else {"angles_deg": metadata.get("angles_deg", [])}
    return EstimatorOut(
        id=stored.id,
        rig_id=stored.rig_id,
        created_at=stored.created_at,
        kind=metadata.get("kind", "linear"),
        method=metadata.get("method"),
        model=metadata.get("model"),
        domain="hemisphere" if hemisphere else "plane",
        m=m,
        n=n,
        **angles,
        noise=metadata.get("noise"),
        request=stored.request,
        summary=metadata.get("summary", {}),
        predicted_error=_predicted(metadata, estimator),
    )


def cached_estimator(
    cache: ValueCache[LoadedEstimator], stored: StoredEstimator
) -> LoadedEstimator:
    """Return the loaded value of a stored estimator, rebuilt from it on a cache miss."""
    return cache.get_or_load(stored.id, lambda: _loaded(stored))


def get_estimator(
    store: Store, cache: ValueCache[LoadedEstimator], estimator_id: str
) -> tuple[StoredEstimator, AnyEstimator]:
    """Return the stored estimator and its loaded value; `EstimatorNotFound` if absent."""
    stored = _fetch(store, estimator_id)
    return stored, cached_estimator(cache, stored).estimator


def list_estimators(
    store: Store, rig_id: str, limit: int, offset: int
) -> tuple[list[StoredEstimator], int]:
    """One page of a rig's estimators and their total; `RigNotFound` if no such rig."""
    try:
        return store.list_estimators(rig_id, limit, offset)
    except NotFoundError:
        raise RigNotFound(rig_id) from None


def delete_estimator(store: Store, cache: ValueCache[LoadedEstimator], estimator_id: str) -> None:
    """Delete an estimator and forget it in the cache; `EstimatorNotFound` if absent."""
    try:
        store.delete_estimator(estimator_id)
    except NotFoundError:
        raise EstimatorNotFound(estimator_id) from None
    finally:
        cache.invalidate(estimator_id)


def matrix_out(estimator_id: str, estimator: AnyEstimator) -> EstimatorMatrixOut:
    """Return the response of a linear estimator's matrix; `Conflict` for model_fit.

    The arrays stay ndarrays (written by the orjson response, not validated into lists).
    """
    if estimator.linear_operator() is None:
        raise Conflict(
            f"estimator {estimator_id!r} uses method {estimator.method}, which "
            f"{estimator.describe} and has no linear matrix W; use a linear method (inverse, "
            "pseudo_inverse, wiener, wiener_affine) for a matrix"
        )
    return EstimatorMatrixOut.model_construct(
        estimator_id=estimator_id,
        m=estimator.m,
        n=estimator.n,
        angles_deg=estimator.angles_deg,
        W=estimator.W,
        b=estimator.b,
    )


def estimate_arrays(result: EstimateOut) -> dict[str, np.ndarray]:
    """The arrays of an estimate, by name, for an ``.npz`` answer."""
    arrays = {}
    for name in ("brdf", "angles_deg", "field", "normals", "albedo", "kd", "ks", "gloss"):
        value = getattr(result, name, None)
        if value is not None:
            arrays[name] = np.asarray(value)
    for name in ("weights", "error_std", "residual", "converged"):
        value = getattr(result, name, None)
        if value is not None:
            arrays[name] = np.asarray(value)
    for name, values in (getattr(result, "parameters", None) or {}).items():
        arrays[f"parameter_{name}"] = np.asarray(values, dtype=np.float64)
    return arrays


def pixel_count(pixels: np.ndarray, settings: Settings) -> int:
    """The number of pixel vectors (P of (P, m), 1 of (m,)); 413 over the setting."""
    count = int(np.prod(pixels.shape[:-1])) if pixels.ndim > 1 else 1
    limit = settings.max_pixels_per_request
    if count > limit:
        raise too_large("pixel vectors", count, limit, "max_pixels_per_request")
    return count


def check_answer_size(
    count: int, values: int, what: str, settings: Settings, json_answer: bool
) -> None:
    """Refuse (413) an answer of ``values`` numbers over ``max_result_values`` (JSON: also
    ``max_json_result_values``), before anything is computed."""
    if values > settings.max_result_values:
        raise too_large(
            f"values to estimate ({count} pixel vectors x {what})",
            values,
            settings.max_result_values,
            "max_result_values",
        )
    # encoding JSON holds the worker's interpreter (about 0.1 s of CPU per million numbers)
    if json_answer and values > settings.max_json_result_values:
        raise too_large(
            f"values in a JSON answer ({count} pixel vectors x {what}; ask for .npy or "
            ".npz with Accept, or POST to estimate.npz)",
            values,
            settings.max_json_result_values,
            "max_json_result_values",
        )


def _answer_values(estimator: AnyEstimator, count: int, include: frozenset[str]) -> tuple[int, str]:
    """The numbers in the answer of ``count`` pixel vectors (every array), and what they are."""
    n = len(estimator.angles_deg)
    width = estimator.answer_values(include)
    if width == n:
        return count * n, f"n = {n} angles"
    extras = ", ".join(sorted(include) or estimator.outputs)
    return count * width, f"{width} values: the BRDF's {n} and its {extras}"


def estimate(
    estimator_id: str,
    estimator: AnyEstimator,
    pixels: np.ndarray,
    settings: Settings,
    saturation: float | None = None,
    include: frozenset[str] = frozenset(),
    *,
    json_answer: bool = False,
) -> EstimateOut:
    """Estimate BRDFs from pixel vectors (``brdf`` an ndarray, written by orjson).

    Every array of the answer is counted against ``max_result_values`` (and, for a JSON
    answer, ``max_json_result_values``) before anything is computed.

    Parameters
    ----------
    estimator_id : str
        For the response.
    estimator : models.estimators.BrdfEstimator
        The loaded estimator (any kind).
    pixels : (P, m) or (m,) ndarray
        float32 or float64 pixel vectors.
    settings : Settings
        ``max_pixels_per_request``.
    saturation : float, optional
        model_fit only: flag pixels with a value at or above it.
    include : frozenset of str
        wiener_mixture only: ``weights`` (P, K) and/or ``error_std`` (P, n) to return
        beside the BRDFs (`INCLUDES`).
    json_answer : bool
        Whether the answer is JSON (its own, smaller limit).

    Raises
    ------
    PayloadTooLarge
        For more than ``max_pixels_per_request`` pixel vectors, or an answer of more
        values than ``max_result_values`` (``max_json_result_values`` for JSON).
    models.errors.ShapeError, models.errors.NonFiniteError
        For vectors of the wrong length (naming m) or with NaN/inf (422), and
        (`models.errors.OverflowRangeError`) for finite ones whose estimate leaves the
        floating-point range.
    """
    count = pixel_count(pixels, settings)
    values, what = _answer_values(estimator, count, include)
    check_answer_size(count, values, what, settings, json_answer)
    unknown = sorted(include - set(INCLUDES))
    if unknown:
        raise Unprocessable(f"include {unknown} is not one of {', '.join(INCLUDES)}")
    result = estimator.estimation(pixels, include=include, saturation=saturation)
    fields = dict(result.extras)
    if "family" in fields:  # model selection: the chosen family per pixel
        names = fields["family"].tolist()
        fields["family"] = (
            (names or None) if fields["family"].ndim == 0 else [name or None for name in names]
        )
    return EstimateOut.model_construct(
        estimator_id=estimator_id, angles_deg=estimator.angles_deg, brdf=result.brdf, **fields
    )
