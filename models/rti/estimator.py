"""An imported RTI's relighting as an estimator: the kind ``rti`` (`RTIBasisEstimator`).

An RTI file (PTM, HSH) holds per pixel and colour k coefficients c (k,) of a light basis
b(l) (k,): the value shown under a light l is b(l) . c. Stored as an object, its pixel
vectors are the coefficients, and its "field" on the n directions d_i of its rig is
rho = B c with B (n, k) the basis at the directions: a linear estimator with W = B and
b = 0, so that relighting is the linear operator of every linear kind,
(H_new B) c, which for a directional light of intensity 1 on one of the directions is
b(l) . c exactly and between them the domain's interpolation of the basis
(`models.directions.distribution`).

A bilinear (PCA) file's basis differs per colour; it is stored with its own matrix
(`bilinear_matrix`, basis ``bilinear``) and pixel vectors that hold each colour's plane
values in a block of their own (`bilinear_vectors`).

Offers `RTIBasisEstimator`, `RTI_BASES` (basis name -> function of directions),
`bilinear_matrix`, `bilinear_vectors`, and registers the stored kind ``rti``
(`models.estimators.kinds.register_kind`).

References: T. Malzbender, D. Gelb, H. Wolters, "Polynomial texture maps", SIGGRAPH 2001;
P. Gautron et al., "A novel hemispherical basis for accurate and efficient rendering",
EGSR 2004 (bases in `models.rti.bases`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._validation import finite_array
from models.errors import InvalidInputError, ShapeError, UnknownNameError
from models.estimators.kinds import Estimation, register_kind
from models.estimators.linear import Estimator
from models.estimators.maps import PixelMap
from models.rti.bases import (
    bilinear_weights,
    hsh_basis,
    legacy_hsh_basis,
    ptm_basis,
    unit_directions,
)

__all__ = ["BILINEAR", "RTI_BASES", "RTIBasisEstimator", "bilinear_matrix", "bilinear_vectors"]

RTI_BASES: dict[str, Callable[[ArrayLike], NDArray[np.float64]]] = {
    "ptm": ptm_basis,
    "hsh": lambda d: hsh_basis(d, 3),
    "hsh2": lambda d: hsh_basis(d, 2),
    "legacy-hsh": lambda d: legacy_hsh_basis(d, 3),
    "legacy-hsh2": lambda d: legacy_hsh_basis(d, 2),
}
"""Light bases of imported files: relight's ``ptm``/``hsh`` (9 terms)/``hsh2`` (4) and
RTIViewer's ``.rti`` HSH (``legacy-hsh``, ``legacy-hsh2``)."""
BILINEAR = "bilinear"
"""The basis of a relight bilinear (PCA) file: its matrix is the file's (`bilinear_matrix`)."""


def bilinear_matrix(
    directions: ArrayLike, basis: ArrayLike, resolution: int
) -> NDArray[np.float64]:
    """W (n, 3 (K + 1)) of a bilinear file's relighting on directions, per colour in blocks.

    A bilinear (``mrgb``) file shows colour c at light l as
    ``sum_p w(l) . basis[p, :, c] x_p`` with x = (1, r_1 .. r_K) (the mean, then the K
    plane values) and w(l) the bilinear node weights (`models.rti.bases.bilinear_weights`):
    its basis differs per colour. Stored with colour c's pixel vector holding x in block
    c (indices c (K + 1) .. c (K + 1) + K) and zeros elsewhere (`bilinear_vectors`), one W
    serves every colour: block c of W is colour c's basis at the directions.

    Parameters
    ----------
    directions : (n, 3) array_like
    basis : (K + 1, R^2, 3) array_like
        The file's dequantised basis (mean first).
    resolution : int
        R.

    Examples
    --------
    >>> basis = np.zeros((2, 4, 3)); basis[0] = 0.5; basis[1, :, 0] = 1.0
    >>> W = bilinear_matrix([[0, 0, 1]], basis, 2)
    >>> W.round(3).tolist()
    [[0.5, 1.0, 0.5, 0.0, 0.5, 0.0]]
    """
    B = finite_array(basis, "basis")
    if B.ndim != 3 or B.shape[1] != resolution * resolution or B.shape[2] != 3:
        raise ShapeError(f"basis must be (K + 1, {resolution}^2, 3), got {B.shape}")
    w = bilinear_weights(unit_directions(directions), resolution)  # (n, R^2)
    return np.concatenate([w @ B[:, :, c].T for c in range(3)], axis=1)


def bilinear_vectors(planes: ArrayLike) -> NDArray[np.float32]:
    """Pixel vectors (H, W, 3, 3 (K + 1)) of plane values (H, W, K) for `bilinear_matrix`.

    Examples
    --------
    >>> v = bilinear_vectors(np.full((1, 1, 1), 0.25))
    >>> v[0, 0, 1].tolist()  # green: its block is the second
    [0.0, 0.0, 1.0, 0.25, 0.0, 0.0]
    """
    r = finite_array(planes, "planes")
    if r.ndim != 3:
        raise ShapeError(f"planes must be (H, W, K), got {r.shape}")
    K = r.shape[-1]
    out = np.zeros((*r.shape[:2], 3, 3 * (K + 1)), dtype=np.float32)
    for c in range(3):
        out[:, :, c, c * (K + 1)] = 1.0
        out[:, :, c, c * (K + 1) + 1 : (c + 1) * (K + 1)] = r
    return out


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

    def __init__(self, basis: str, directions: ArrayLike, matrix: ArrayLike | None = None) -> None:
        if basis not in RTI_BASES and basis != BILINEAR:
            raise UnknownNameError(
                f"unknown RTI basis {basis!r}; expected one of {[*RTI_BASES, BILINEAR]}"
            )
        D = unit_directions(directions)
        if D.ndim != 2 or D.shape[0] == 0:
            raise InvalidInputError(f"directions must be (n, 3), got shape {D.shape}")
        self.basis = basis
        self.directions = D
        self.method = f"rti_{basis}"
        if basis == BILINEAR:
            if matrix is None:
                raise InvalidInputError("a bilinear rti estimator needs its matrix (n, k)")
            W = finite_array(matrix, "matrix")
            if W.ndim != 2 or W.shape[0] != D.shape[0]:
                raise ShapeError(f"matrix must be ({D.shape[0]}, k), got {W.shape}")
        else:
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
        arrays = {"directions": self.directions}
        if self.basis == BILINEAR:
            arrays["matrix"] = self.basis_matrix
        return arrays, metadata

    @classmethod
    def from_stored(
        cls, arrays: Mapping[str, ArrayLike], metadata: Mapping[str, Any]
    ) -> RTIBasisEstimator:
        """Rebuild from `to_stored`'s output."""
        if metadata.get("kind") != cls.kind or "directions" not in arrays:
            raise InvalidInputError("a stored rti estimator needs kind 'rti' and directions")
        return cls(str(metadata.get("basis")), arrays["directions"], arrays.get("matrix"))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, RTIBasisEstimator):
            return NotImplemented
        return (
            self.basis == other.basis
            and np.array_equal(self.directions, other.directions)
            and np.array_equal(self.basis_matrix, other.basis_matrix)
        )

    __hash__ = None  # type: ignore[assignment]


register_kind("rti", RTIBasisEstimator.from_stored)
