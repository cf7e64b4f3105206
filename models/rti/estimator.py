"""An imported RTI's relighting as an estimator: the kind ``rti`` (`RTIBasisEstimator`).

An RTI file (PTM, HSH) holds per pixel and colour k coefficients c (k,) of a light basis
b(l) (k,): the value shown under a light l is b(l) . c. Stored as an object, its pixel
vectors are the coefficients, and its "field" on the n directions d_i of its rig is
rho = B c with B (n, k) the basis at the directions: a linear estimator with W = B and
b = 0, so that relighting is the linear operator of every linear kind,
(H_new B) c, which for a directional light of intensity 1 on one of the directions is
b(l) . c exactly and between them the domain's interpolation of the basis
(`models.directions.distribution`).

Offers `RTIBasisEstimator`, `RTI_BASES` (basis name -> function of directions), and
registers the stored kind ``rti`` (`models.estimators.kinds.register_kind`).

References: T. Malzbender, D. Gelb, H. Wolters, "Polynomial texture maps", SIGGRAPH 2001;
P. Gautron et al., "A novel hemispherical basis for accurate and efficient rendering",
EGSR 2004 (bases in `models.rti.bases`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models.errors import InvalidInputError, UnknownNameError
from models.estimators.kinds import Estimation, register_kind
from models.estimators.linear import Estimator
from models.estimators.maps import PixelMap
from models.rti.bases import hsh_basis, legacy_hsh_basis, ptm_basis, unit_directions

__all__ = ["RTI_BASES", "RTIBasisEstimator"]

RTI_BASES: dict[str, Callable[[ArrayLike], NDArray[np.float64]]] = {
    "ptm": ptm_basis,
    "hsh": lambda d: hsh_basis(d, 3),
    "hsh2": lambda d: hsh_basis(d, 2),
    "legacy-hsh": lambda d: legacy_hsh_basis(d, 3),
    "legacy-hsh2": lambda d: legacy_hsh_basis(d, 2),
}
"""Light bases of imported files: relight's ``ptm``/``hsh`` (9 terms)/``hsh2`` (4) and
RTIViewer's ``.rti`` HSH (``legacy-hsh``, ``legacy-hsh2``)."""


class RTIBasisEstimator:
    """The relighting of imported RTI coefficients on a rig's directions.

    Parameters
    ----------
    basis : str
        A key of `RTI_BASES`.
    directions : (n, 3) array_like
        The rig's directions (unit vectors, z up).

    Examples
    --------
    >>> e = RTIBasisEstimator("ptm", [[0, 0, 1], [1, 0, 1]])
    >>> e.kind, e.method, e.basis_matrix.shape
    ('rti', 'rti_ptm', (2, 6))
    >>> from models.estimators.kinds import estimator_from_stored
    >>> estimator_from_stored(*e.to_stored()).basis_matrix.shape
    (2, 6)
    """

    kind = "rti"
    outputs: tuple[str, ...] = ()
    describe = "relights an imported RTI: its basis weighs each pixel's coefficients"

    def __init__(self, basis: str, directions: ArrayLike) -> None:
        if basis not in RTI_BASES:
            raise UnknownNameError(
                f"unknown RTI basis {basis!r}; expected one of {list(RTI_BASES)}"
            )
        D = unit_directions(directions)
        if D.ndim != 2 or D.shape[0] == 0:
            raise InvalidInputError(f"directions must be (n, 3), got shape {D.shape}")
        self.basis = basis
        self.directions = D
        self.method = f"rti_{basis}"
        W = RTI_BASES[basis](D)  # (n, k)
        n = W.shape[0]
        self._linear = Estimator(
            W, np.zeros(n), np.arange(n, dtype=np.float64), "inverse", None, {}, np.zeros((n, n))
        )

    @property
    def basis_matrix(self) -> NDArray[np.float64]:
        """(n, k) ndarray: B, the basis at the directions (the linear map's W)."""
        return self._linear.W

    @property
    def maps(self) -> tuple[str, ...]:
        return self._linear.maps

    @property
    def layers(self) -> tuple[str, ...]:
        return ()

    @property
    def angles_deg(self) -> NDArray[np.float64]:
        """The direction indices 0 .. n - 1 (a hemisphere rig's field has no angles)."""
        return self._linear.angles_deg

    @property
    def predicted_rmse(self) -> float | None:
        return None

    @property
    def predicted_error_std(self) -> NDArray[np.float64] | None:
        return None

    def estimation(
        self,
        v: ArrayLike,
        *,
        include: frozenset[str] = frozenset(),
        saturation: float | None = None,
    ) -> Estimation:
        """The field B c of coefficient vectors c (..., k)."""
        return self._linear.estimation(v, include=include, saturation=saturation)

    def answer_values(self, include: frozenset[str] = frozenset()) -> int:
        return self._linear.answer_values(include)

    def pixel_map(
        self, name: str = "brdf", rows: ArrayLike | None = None, *, headroom: float = 1.0
    ) -> PixelMap:
        return self._linear.pixel_map(name, rows, headroom=headroom)

    def relighting(self, H_new: ArrayLike, *, headroom: float = 1.0) -> PixelMap:
        """(H_new B) c: one dot product per pixel and light."""
        return self._linear.relighting(H_new, headroom=headroom)

    def linear_operator(self, dtype: Any = np.float32) -> Any:
        return self._linear.linear_operator(dtype)

    def to_stored(self) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
        """``({"directions": (n, 3)}, {"kind": "rti", "method", "basis"})``."""
        metadata = {"kind": self.kind, "method": self.method, "basis": self.basis, "summary": {}}
        return {"directions": self.directions}, metadata

    @classmethod
    def from_stored(
        cls, arrays: Mapping[str, ArrayLike], metadata: Mapping[str, Any]
    ) -> RTIBasisEstimator:
        """Rebuild from `to_stored`'s output."""
        if metadata.get("kind") != cls.kind or "directions" not in arrays:
            raise InvalidInputError("a stored rti estimator needs kind 'rti' and directions")
        return cls(str(metadata.get("basis")), arrays["directions"])

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, RTIBasisEstimator):
            return NotImplemented
        return self.basis == other.basis and np.array_equal(self.directions, other.directions)

    __hash__ = None  # type: ignore[assignment]


register_kind("rti", RTIBasisEstimator.from_stored)
