"""Family kernels of the model fit: each family's lobe g(theta; q) and its derivatives.

Every supported family has the form rho(theta) = c_d + c_s g(theta; q); its kernel holds
the lobe's analytic derivatives with respect to the lobe coordinates
(`models.reflectance.Lobe`, the formula the family evaluates with) and the fitting
settings of each shape parameter (log coordinates for scale parameters, the table
spacing of the seeds). Geometry per ray is precomputed once per rig.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models.errors import InvalidInputError, UnknownNameError
from models.reflectance import Lobe, ReflectanceFamily, get_family

__all__ = ["MODEL_FIT_FAMILIES"]


FloatArray = NDArray[np.float64]


# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Shape:
    """A nonlinear (shape) parameter: its name, whether it is fitted in log coordinates,
    the table spacing in those coordinates, the largest table size along it, and the low
    end of its default fitting range when that differs from the family's valid range."""

    name: str
    log: bool
    step: float
    max_count: int
    default_low: float | None = None


_DEFAULT_LOBE_WIDTH = 0.02
"""Low end of the default range of a lobe width (Ward's alpha, Cook-Torrance's m, GGX's
alpha): the families allow 1e-3, but a lobe that narrow is far sharper than the ray
spread of a rig resolves (about a degree), and a log-spaced table down to it would need
many more entries."""


@dataclass(frozen=True)
class _Kernel:
    """rho(theta) = c_d + c_s g(theta; q) for one family, with analytic derivatives.

    The parameters are the family's (`models.reflectance`), in its order: the amplitudes
    c_d, c_s first, then the shape parameters q, whose names ``shapes`` repeats (checked
    against the family's `Lobe`). ``geometry(theta, view)`` precomputes per-angle
    constants (a tuple of (K,) arrays); ``lobe(geometry, q)`` with q (Q_s, P) internal
    coordinates returns g (P, K); ``lobe_derivatives(geometry, q)`` returns g (P, K),
    dg/dq (Q_s, P, K) and d2g/dq2 (Q_s, Q_s, P, K). All three are the family's `Lobe`.
    """

    family: str
    shapes: tuple[_Shape, ...]
    max_iterations: int

    def __post_init__(self) -> None:
        lobe = get_family(self.family).lobe
        if lobe is None or lobe.shapes != tuple(s.name for s in self.shapes):
            raise InvalidInputError(f"{self.family}: the kernel's shapes are not its lobe's")
        if lobe.log != tuple(s.log for s in self.shapes):
            raise InvalidInputError(f"{self.family}: the kernel's coordinates are not its lobe's")

    @property
    def names(self) -> tuple[str, ...]:
        """Internal parameter order, the family's: amplitudes first, then the shapes."""
        return get_family(self.family).parameter_names

    def geometry(self, theta: FloatArray, view: float) -> tuple[FloatArray, ...]:
        """Per-ray constants of the family's lobe (K,)."""
        return self._lobe.geometry(theta, view)

    def lobe(self, geometry: tuple[FloatArray, ...], q: FloatArray) -> FloatArray:
        """g (P, K) at internal shape coordinates q (Q_s, P)."""
        return self._lobe.value(geometry, q[:, :, None])

    def lobe_derivatives(
        self, geometry: tuple[FloatArray, ...], q: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """g (P, K), dg/dq (Q_s, P, K), d2g/dq2 (Q_s, Q_s, P, K) at q (Q_s, P)."""
        return self._lobe.derivatives(geometry, q[:, :, None])

    @property
    def _lobe(self) -> Lobe:
        lobe = get_family(self.family).lobe
        assert lobe is not None  # checked at construction
        return lobe


_WARD = _Kernel(
    family="ward",
    shapes=(_Shape("alpha", log=True, step=0.1, max_count=64, default_low=_DEFAULT_LOBE_WIDTH),),
    # a sharp lobe that falls between sparse illuminations leaves rho_s and alpha in a
    # weakly determined valley that takes many steps; the patent's rig needs about 10
    max_iterations=200,
)

_COOK_TORRANCE = _Kernel(
    family="cook_torrance",
    shapes=(
        _Shape("m", log=True, step=0.08, max_count=48, default_low=_DEFAULT_LOBE_WIDTH),
        _Shape("f0", log=False, step=0.1, max_count=11),
    ),
    # rho_s and f0 enter as rho_s F(f0): a curved, weakly determined valley (the Fresnel
    # term varies little across the rays that see the lobe) that damped Newton follows in
    # many short steps when the pixel is noise-free
    max_iterations=300,
)

_GGX = _Kernel(
    family="ggx",
    shapes=(
        _Shape("alpha", log=True, step=0.08, max_count=48, default_low=_DEFAULT_LOBE_WIDTH),
        _Shape("f0", log=False, step=0.1, max_count=11),
    ),
    # the same rho_s F(f0) valley as Cook-Torrance's
    max_iterations=300,
)

_KERNELS: dict[str, _Kernel] = {"ward": _WARD, "cook_torrance": _COOK_TORRANCE, "ggx": _GGX}

MODEL_FIT_FAMILIES: tuple[str, ...] = tuple(_KERNELS)
"""Names of the reflectance families `train_model_fit` can fit."""


def _kernel_for(family: str | ReflectanceFamily) -> tuple[ReflectanceFamily, _Kernel]:
    if isinstance(family, str):
        resolved = get_family(family)
    elif isinstance(family, ReflectanceFamily):
        resolved = family
    else:
        raise InvalidInputError(
            f"family must be a family name or a ReflectanceFamily, got {type(family).__name__}"
        )
    kernel = _KERNELS.get(resolved.name)
    if kernel is None:
        raise UnknownNameError(
            f"model_fit cannot fit the reflectance family {resolved.name!r}; "
            f"expected one of {sorted(_KERNELS)}"
        )
    return resolved, kernel


def _to_internal(values: ArrayLike, shape: _Shape) -> FloatArray:
    array = np.asarray(values, dtype=np.float64)
    return np.log(array) if shape.log else array


def _internal_from_natural(kernel: _Kernel, params: Mapping[str, ArrayLike]) -> FloatArray:
    """Internal parameter matrix (Q, P) from natural parameter arrays (P,)."""
    rows = [np.asarray(params[name]) for name in kernel.names[:2]]
    rows += [_to_internal(params[shape.name], shape) for shape in kernel.shapes]
    return np.stack([np.asarray(row, dtype=np.float64).reshape(-1) for row in rows])
