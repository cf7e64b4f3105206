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
- `BrdfEstimator.relighting` is its operator for new illuminations: the relit values
  s l_new^t rho_hat, for a linear estimator one dot product with the pixel vector
  itself, (H_new W) v + H_new b;
- `BrdfEstimator.answer_values` counts the numbers per pixel vector of an `estimation`
  with given ``include`` (the BRDF and every extra array), so a caller can bound an
  answer before computing it;
- ``to_stored`` / ``from_stored`` are its stored form (arrays and JSON metadata, with a
  ``kind``), and `estimator_from_stored` rebuilds any stored estimator through `KINDS`.

A new kind is one module that implements the interface and calls `register_kind` with
its stored ``kind`` and loader.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models.errors import InvalidInputError
from models.estimators.maps import PixelMap

__all__ = ["KINDS", "BrdfEstimator", "Estimation", "estimator_from_stored", "register_kind"]

_KIND_MODULES = (
    "models.estimators.linear",
    "models.estimators.mixture",
    "models.model_fit",
    "models.rti.estimator",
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
    >>> sorted(KINDS)
    ['linear', 'mixture', 'model_fit', 'rti']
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
