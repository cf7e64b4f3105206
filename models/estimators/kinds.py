"""One interface for every kind of estimator, and the registry of kinds.

Every estimator (linear, ``wiener_mixture``, ``model_fit``) answers the same calls, so
that its callers never ask which kind they hold (after scikit-learn's shared estimator
interface and colour-science's registries of methods):

- `BrdfEstimator.estimation` returns one result type, `Estimation`: the BRDF on the grid
  plus the named extra arrays this estimator gives (``outputs``: a mixture's ``weights``
  and ``error_std``, a model fit's ``parameters``, ``residual``, ``converged`` ...);
- `BrdfEstimator.linear_operator` is its `LinearOperator` (W, b) when it is linear, the
  one way a linear product happens (None for the others);
- `BrdfEstimator.pixel_map` is its per-pixel work on images (`models.estimators.maps`):
  the BRDF at chosen angles, or one of its ``maps`` (a linear estimator's
  ``coefficients``, a mixture's ``class``, ``weights`` and ``uncertainty``, a model
  fit's ``parameters``) or ``layers`` (one number per pixel a tile can show), applied
  to pixel rows and to image tiles alike;
- `estimation_at` is `BrdfEstimator.estimation` of pixel vectors that lie at a window of
  an image (`models.estimators.maps.PixelWindow`): each pixel's own estimate for an
  estimator that varies across the image (near lights), the same for the others;
- `BrdfEstimator.relighting` is its operator for new illuminations: the relit values
  s l_new^t rho_hat, for a linear estimator one dot product with the pixel vector
  itself, (H_new W) v + H_new b;
- `BrdfEstimator.answer_values` counts the numbers per pixel vector of an `estimation`
  with given ``include`` (the BRDF and every extra array), so a caller can bound an
  answer before computing it;
- ``to_stored`` / ``from_stored`` are its stored form (arrays and JSON metadata, with a
  ``kind``), and `estimator_from_stored` rebuilds any stored estimator through `KINDS`;
- `Training` is how a training method trains and which sample forms it takes, and
  `training_method` finds it in `TRAINING` by name: its caller (the service's training
  endpoint) never asks which method it has.

A new kind is one module that implements the interface, calls `register_kind` with its
stored ``kind`` and loader, and `register_training` with each method that trains it.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models.errors import InvalidInputError, UnknownNameError
from models.estimators.maps import PixelMap, PixelWindow

__all__ = [
    "KINDS",
    "TRAINING",
    "BrdfEstimator",
    "Estimation",
    "Training",
    "TrainingInput",
    "TrainingRig",
    "estimation_at",
    "estimator_from_stored",
    "register_kind",
    "register_training",
    "training_method",
]

_KIND_MODULES = (
    "models.estimators.linear",
    "models.estimators.mixture",
    "models.estimators.training",
    "models.model_fit",
    "models.rti.estimator",
    "models.estimators.varying",
)
"""The modules of the kinds shipped here; importing each registers its kind."""


@dataclass(frozen=True)
class Estimation:
    """What every estimator's `BrdfEstimator.estimation` returns for P pixels.

    Attributes
    ----------
    brdf : (..., n) ndarray
        The estimated BRDF (luminance factors) on the estimator's grid.
    extras : mapping of str to ndarray or list
        The named extra outputs asked for or always given by the kind (a subset of its
        ``outputs``), for example ``weights`` (..., K) and ``error_std`` (..., n) of a
        mixture, ``parameters`` (a mapping of name to (...,) ndarray), ``residual`` and
        ``converged`` of a model fit.

    Examples
    --------
    >>> e = Estimation(np.zeros((2, 3)), {"residual": np.ones(2)})
    >>> e.brdf.shape, e["residual"].tolist(), "weights" in e
    ((2, 3), [1.0, 1.0], False)
    """

    brdf: NDArray[Any]
    extras: Mapping[str, Any] = field(default_factory=dict)

    def __getitem__(self, name: str) -> Any:
        return self.extras[name]

    def __contains__(self, name: object) -> bool:
        return name in self.extras


@runtime_checkable
class BrdfEstimator(Protocol):
    """The interface every kind of estimator implements.

    Attributes
    ----------
    kind : str
        The stored kind (``metadata["kind"]``): ``linear``, ``mixture``, ``model_fit``.
    method : str
        The training method (``wiener``, ``wiener_mixture``, ``model_fit`` ...).
    describe : str
        How it estimates, for messages ("weighs K linear estimators per pixel").
    outputs : tuple of str
        The names of the extra outputs `estimation` can give besides the BRDF.
    maps : tuple of str
        The names `pixel_map` takes for whole maps (``brdf`` first).
    layers : tuple of str
        The one-number-per-pixel maps a tile can show besides the relit image and the
        BRDF (`pixel_map` takes them too).
    angles_deg : (n,) ndarray
        The grid of the BRDFs.
    predicted_rmse : float or None
        The predicted RMSE of its estimates.

    Examples
    --------
    >>> from models.estimators import Estimator
    >>> W = Estimator(np.eye(2), np.zeros(2), [0.0, 10.0], 'inverse', None, {}, np.zeros((2, 2)))
    >>> isinstance(W, BrdfEstimator), W.kind, W.outputs, W.maps
    (True, 'linear', (), ('brdf', 'coefficients'))
    """

    kind: str
    method: str
    describe: str
    outputs: tuple[str, ...]
    maps: tuple[str, ...]

    @property
    def layers(self) -> tuple[str, ...]: ...
    @property
    def angles_deg(self) -> NDArray[np.float64]: ...

    @property
    def predicted_rmse(self) -> float | None: ...

    @property
    def predicted_error_std(self) -> NDArray[np.float64] | None: ...

    def estimation(
        self,
        v: ArrayLike,
        *,
        include: frozenset[str] = frozenset(),
        saturation: float | None = None,
    ) -> Estimation: ...

    def answer_values(self, include: frozenset[str] = frozenset()) -> int: ...

    def pixel_map(
        self, name: str = "brdf", rows: ArrayLike | None = None, *, headroom: float = 1.0
    ) -> PixelMap: ...

    def relighting(self, H_new: ArrayLike, *, headroom: float = 1.0) -> PixelMap: ...

    def linear_operator(self, dtype: Any = np.float32) -> Any: ...

    def to_stored(self) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]: ...


def estimation_at(
    estimator: BrdfEstimator,
    v: ArrayLike,
    window: PixelWindow,
    *,
    include: frozenset[str] = frozenset(),
) -> Estimation:
    """`BrdfEstimator.estimation` of pixel vectors that lie at a window of an image.

    An estimator that varies across the image (near lights: its BRDF map located at the
    window, `PixelMap.at`, is another map) estimates each pixel at its own point, as its
    image maps do (float32 values), and so are the extras that are maps of its too (a
    near-field estimator's ``error_std``: each pixel's own); every other estimator
    answers as without a window. The extras are those of ``estimation``.

    Parameters
    ----------
    estimator : BrdfEstimator
        Any kind.
    v : (P C, m) or (P, C, m) array_like
        The window's pixel vectors, in its order (row q is pixel q // C).
    window : PixelWindow
        Where the pixels lie (``channels`` C vectors each).
    include : frozenset of str
        As ``estimation``'s.

    Returns
    -------
    Estimation

    Examples
    --------
    >>> from models.estimators import Estimator
    >>> W = Estimator(np.eye(2), np.zeros(2), [0.0, 10.0], 'inverse', None, {}, np.zeros((2, 2)))
    >>> estimation_at(W, [[1.0, 2.0]], PixelWindow((3, 3), 1, 1, 1, 1)).brdf.tolist()
    [[1.0, 2.0]]
    """
    result = estimator.estimation(v, include=include)
    brdf = estimator.pixel_map("brdf")
    located = brdf.at(window)
    if located is brdf:
        return result
    rows = np.asarray(v, dtype=np.float32)
    flat = rows.reshape(-1, rows.shape[-1])
    rho = located.rows(flat).astype(np.float64)
    extras = dict(result.extras)
    for name in set(extras) & set(estimator.maps):  # extras that are located maps too
        own = estimator.pixel_map(name).at(window).rows(flat)
        extras[name] = np.asarray(own, dtype=np.float64).reshape(np.shape(extras[name]))
    return Estimation(rho.reshape(np.shape(result.brdf)), extras)


Loader = Callable[[Mapping[str, Any], Mapping[str, Any]], BrdfEstimator]

KINDS: dict[str, Loader] = {}
"""Stored kind -> loader ``(arrays, metadata) -> estimator``; filled by `register_kind`."""


def register_kind(kind: str, loader: Loader) -> None:
    """Register the loader of a stored estimator kind (called once by the kind's module).

    Parameters
    ----------
    kind : str
        The ``kind`` its ``to_stored`` metadata carries.
    loader : callable
        ``(arrays, metadata) -> estimator``, its ``from_stored``.

    Examples
    --------
    >>> register_kind("linear", KINDS["linear"])  # registering again changes nothing
    >>> _load_kinds()  # the kinds shipped here, whichever were imported before
    >>> sorted(KINDS)
    ['linear', 'mixture', 'model_fit', 'near_field', 'rti']
    """
    KINDS[kind] = loader


def estimator_from_stored(
    arrays: Mapping[str, ArrayLike], metadata: Mapping[str, Any]
) -> BrdfEstimator:
    """Rebuild a stored estimator of any registered kind (by ``metadata["kind"]``).

    A metadata mapping without a known kind is read as a linear estimator, whose loader
    then says what is wrong with it.

    Parameters
    ----------
    arrays : mapping of str to array_like
        The stored arrays.
    metadata : mapping
        The stored metadata.

    Returns
    -------
    BrdfEstimator

    Examples
    --------
    >>> from models.estimators import Estimator
    >>> W = Estimator(np.eye(2), np.zeros(2), [0.0, 10.0], 'inverse', None, {}, np.zeros((2, 2)))
    >>> estimator_from_stored(*W.to_stored()) == W
    True
    """
    if not isinstance(metadata, Mapping):
        raise InvalidInputError(f"estimator metadata must be a mapping, got {metadata!r}")
    _load_kinds()
    loader = KINDS.get(metadata.get("kind"), KINDS["linear"])  # type: ignore[arg-type]
    return loader(arrays, metadata)


def _load_kinds() -> None:
    for module in _KIND_MODULES:
        importlib.import_module(module)


class TrainingRig(Protocol):
    """What a training method needs of a rig (the service's rig value is one).

    Attributes
    ----------
    H : (m, n) ndarray
        The system matrix s L.
    domain : AngleGrid or DirectionSet
        The n incidence angles (in-plane rig) or directions (hemisphere rig).
    illuminations : sequence
        The m illuminations (`models.lights` values).
    view_deg : float or None
        In-plane rigs: the camera angle in degrees (None on a hemisphere rig).
    sensitivity : float
        Camera total sensitivity s.
    camera : (3,) tuple of float
        Hemisphere rigs: the unit direction towards the camera.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> from models.grid import AngleGrid
    >>> from models.lights import SourceArray
    >>> from models.system import system_matrix
    >>> grid = AngleGrid.from_range(0, 80, 10)
    >>> lights = [SourceArray(centre_deg=c, distance_cm=10) for c in (20, 40, 60)]
    >>> rig = SimpleNamespace(H=system_matrix(lights, grid), domain=grid, illuminations=lights,
    ...                       view_deg=45.0, sensitivity=1.0, camera=(0.0, 0.0, 1.0))
    >>> training_method("pseudo_inverse").fit(rig, TrainingInput(None)).W.shape
    (9, 3)
    """

    @property
    def H(self) -> NDArray[np.float64]: ...  # noqa: N802 (the paper's symbol)
    @property
    def domain(self) -> Any: ...
    @property
    def illuminations(self) -> Sequence[Any]: ...
    @property
    def view_deg(self) -> float | None: ...
    @property
    def sensitivity(self) -> float: ...
    @property
    def camera(self) -> tuple[float, float, float]: ...


@dataclass(frozen=True)
class TrainingInput:
    """The samples of one training request, in the forms a training method takes.

    At most one of `samples`, `parameters` (with `family`) and `components` holds the
    training samples; none of them when the method trains without samples.

    Attributes
    ----------
    noise : models.noise.NoiseModel
        The camera noise.
    samples : (N, n) ndarray, optional
        Explicit sample vectors on the rig's domain (BRDFs on a grid, fields on
        directions).
    family : str, optional
        The family of a parameter grid, or the family a `Training.fits_family` method
        fits (``"auto"``: the best of `families` per pixel).
    parameters : mapping of str to list of float, optional
        A parameter grid (all combinations); for a method that fits a family, the
        ranges that bound the fit.
    families : tuple of str, optional
        The families to choose from with ``family="auto"``.
    components : tuple of (str, (N_k, n) ndarray or SampleRows), optional
        Labelled sample sets on the rig's domain, as vectors or as
        `models.sample_rows.SampleRows` (made when a method asks: ``wiener`` and
        ``wiener_affine`` on a large domain sum them block by block): a
        `Training.mixes_sets` method trains one component per set, the others pool them.
    split : int, optional
        A `Training.mixes_sets` method with one set: split it into this many components.
    weights : tuple of float, optional
        A `Training.mixes_sets` method: the components' prior weights.

    Examples
    --------
    >>> given = TrainingInput(None, family="lambert", parameters={"rho_d": [0.2, 0.8]})
    >>> given.family, given.samples is None
    ('lambert', True)
    """

    noise: Any
    samples: NDArray[np.float64] | None = None
    family: str | None = None
    parameters: Mapping[str, Sequence[float]] | None = None
    families: tuple[str, ...] | None = None
    components: tuple[tuple[str, Any], ...] | None = None
    split: int | None = None
    weights: tuple[float, ...] | None = None


Fit = Callable[[TrainingRig, TrainingInput], BrdfEstimator]


@dataclass(frozen=True)
class Training:
    """How one training method trains, and which forms of samples it takes.

    Attributes
    ----------
    method : str
        The method's name (``wiener``, ``wiener_mixture``, ``model_fit`` ...).
    fit : callable
        ``(rig, given) -> estimator``: trains on a `TrainingRig` from a `TrainingInput`.
    fits_family : bool
        It fits a reflectance family per pixel: ``family`` names it (and is part of the
        request that identifies the estimator), and a parameter grid or a prior only
        bounds the family's parameters.
    mixes_sets : bool
        It trains one component per sample set (a prior's own components, or one set
        split into ``split``); the others pool every set into one.
    from_vectors : bool
        It trains from explicit sample vectors alone (an ``.npy`` body).

    Examples
    --------
    >>> wiener = training_method("wiener")
    >>> wiener.fits_family, wiener.mixes_sets, wiener.from_vectors
    (False, False, True)
    >>> training_method("wiener_mixture").mixes_sets, training_method("model_fit").fits_family
    (True, True)
    """

    method: str
    fit: Fit
    fits_family: bool = False
    mixes_sets: bool = False
    from_vectors: bool = True


TRAINING: dict[str, Training] = {}
"""Training method -> its `Training`; filled by `register_training`."""


def register_training(training: Training) -> None:
    """Register a training method (called once by the module that trains it).

    Parameters
    ----------
    training : Training
        The method, how it trains and the sample forms it takes.

    Examples
    --------
    >>> register_training(training_method("wiener"))  # registering again changes nothing
    >>> sorted(TRAINING)[:3]
    ['inverse', 'model_fit', 'pseudo_inverse']
    """
    TRAINING[training.method] = training


def training_method(method: str) -> Training:
    """The registered `Training` of a method.

    Parameters
    ----------
    method : str
        The training method's name.

    Returns
    -------
    Training

    Raises
    ------
    UnknownNameError
        For a method no module registered.

    Examples
    --------
    >>> training_method("wiener_affine").method
    'wiener_affine'
    >>> training_method("nope")
    Traceback (most recent call last):
    ...
    models.errors.UnknownNameError: unknown training method 'nope'; expected one of [...]
    """
    _load_kinds()
    training = TRAINING.get(method) if isinstance(method, str) else None
    if training is None:
        raise UnknownNameError(
            f"unknown training method {method!r}; expected one of {sorted(TRAINING)}"
        )
    return training


def refuse_options(
    method: str,
    include: frozenset[str],
    saturation: float | None,
    *,
    takes_include: bool = False,
    takes_saturation: bool = False,
) -> None:
    """Refuse the options of `BrdfEstimator.estimation` a kind does not take."""
    if saturation is not None and not takes_saturation:
        raise InvalidInputError(f"saturation applies to model_fit estimators; this one is {method}")
    if include and not takes_include:
        raise InvalidInputError(
            f"include={','.join(sorted(include))} applies to wiener_mixture estimators; this "
            f"one is {method}"
        )
