"""The per-pixel maps of a model fit on images: `FitPixelMaps`, shared by both fit kinds.

`ModelFitEstimator` and `ModelSelectionEstimator` inherit it, so that both answer the
image calls of `models.estimators.kinds.BrdfEstimator` (`models.estimators.maps`): the
fitted BRDF at chosen angles, the parameter maps (with the chosen family's index under
model selection), each parameter, the residual and the convergence flag as a layer, and
the relit value under new illuminations (the fitted BRDF times ``H_new``, through a
`models.estimators.LinearOperator`).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models.estimators.maps import (
    PixelMap,
    function_map,
    relighting_targets,
    target_names,
    unknown_map,
)
from models.estimators.operator import LinearOperator

__all__ = ["FitPixelMaps"]


class FitPixelMaps:
    """The image maps of a model fit (a mixin of both fit kinds).

    ``maps``: ``brdf`` and ``parameters`` (every parameter, then, under model selection,
    ``family_index``, the chosen family's position in ``families`` or -1 without signal,
    then ``residual`` and ``converged``; the metadata names the ``parameters``, the
    ``family`` and the ``families``). ``layers``: each parameter (full scale its upper
    bound), ``residual`` (in pixel units) and ``converged``.

    Examples
    --------
    >>> from models.lights import SourceArray
    >>> from models.model_fit import train_model_fit
    >>> rig = [SourceArray(centre_deg=c, distance_cm=10.0) for c in range(15, 80, 10)]
    >>> fit = train_model_fit('ward', rig, {'start': 0, 'stop': 89, 'step': 1}, 45.0,
    ...                       predict=False)
    >>> fit.layers
    ('rho_d', 'rho_s', 'alpha', 'residual', 'converged')
    >>> fit.pixel_map("parameters").names
    ('rho_d', 'rho_s', 'alpha', 'residual', 'converged')
    >>> fit.pixel_map("alpha").full_scale == fit.bounds["alpha"][1]
    True
    """

    maps: ClassVar[tuple[str, ...]] = ("brdf", "parameters")
    method: str
    family: str
    angles_deg: NDArray[np.float64]
    parameter_names: tuple[str, ...]
    estimate: Any  # each fit kind's ``estimate(v)``, a `models.model_fit.ModelFitResult`

    @property
    def layers(self) -> tuple[str, ...]:
        """The tile layers besides the relit image and the BRDF."""
        return (*self.parameter_names, "residual", "converged")

    def _families(self) -> tuple[str, ...]:
        return tuple(getattr(self, "families", ()))

    def _upper_bound(self, name: str) -> float:
        """The largest value a parameter is fitted to (over every family that has it)."""
        fits = getattr(self, "estimators", (self,))
        highs = [float(e.bounds[name][1]) for e in fits if name in e.bounds]
        return max(highs, default=0.0) or 1.0

    def pixel_map(
        self, name: str = "brdf", rows: ArrayLike | None = None, *, headroom: float = 1.0
    ) -> PixelMap:
        """Its per-pixel work on images (`models.estimators.maps`); ``headroom`` unused."""
        n = len(self.angles_deg)
        if name == "brdf":
            index = np.arange(n) if rows is None else np.asarray(rows, dtype=np.intp)

            def brdf(v: NDArray[Any]) -> NDArray[Any]:
                return self.estimate(v).brdf[:, index]

            return function_map([f"{a:g}" for a in self.angles_deg[index]], brdf)
        if name == "parameters":
            return self._parameters_map()
        if name not in self.layers:
            raise unknown_map(name, self.method, (*self.maps, *self.layers))
        if name in ("residual", "converged"):

            def flag(v: NDArray[Any]) -> NDArray[Any]:
                return getattr(self.estimate(v), name)

            return function_map((name,), flag, full_scale=None if name == "residual" else 1.0)

        def parameter(v: NDArray[Any]) -> NDArray[Any]:
            return np.nan_to_num(np.asarray(self.estimate(v).parameters[name], np.float32))

        return function_map((name,), parameter, full_scale=self._upper_bound(name))

    def _parameters_map(self) -> PixelMap:
        names = self.parameter_names
        families = self._families()
        columns = (*names, *(("family_index",) if families else ()), "residual", "converged")

        def parameters(v: NDArray[Any]) -> NDArray[Any]:
            result = self.estimate(v)
            out = np.empty((v.shape[0], len(columns)), dtype=np.float32)
            for j, parameter in enumerate(names):
                out[:, j] = result.parameters[parameter]
            if families:
                index = np.full(result.family.shape, -1.0)
                for position, family in enumerate(families):
                    index[result.family == family] = position
                out[:, len(names)] = index
            out[:, -2] = result.residual
            out[:, -1] = result.converged
            return out

        metadata = {"parameters": names, "family": str(self.family), "families": families}
        return function_map(columns, parameters, metadata=metadata)

    def relighting(self, H_new: ArrayLike, *, headroom: float = 1.0) -> PixelMap:
        """Relit values under T new illuminations: ``H_new rho_fit(v)`` per pixel."""
        H_new = relighting_targets(H_new, len(self.angles_deg))
        operator = LinearOperator(H_new, None, np.float32)

        def relit(v: NDArray[Any]) -> NDArray[Any]:
            rho = np.ascontiguousarray(self.estimate(v).brdf, dtype=np.float32)
            return operator.apply(rho, np.empty((rho.shape[0], operator.k), np.float32))

        return function_map(target_names(H_new.shape[0]), relit)
