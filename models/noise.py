"""Camera noise models: the noise covariance R_nn = <n n^t> and noise sampling.

The observation model is v = H rho + n with the noise n uncorrelated with the signal
(the patent's eq. 22). Following docs/method.md, 'Noise models':

- relative r:   each pixel value v_i gets noise of standard deviation r |v_i|, so
                R_nn = diag(r^2 <(H rho)_i^2>) = diag(r^2 diag(H R H^t)), R = <rho rho^t>;
- absolute sigma: R_nn = sigma^2 I;
- a full m x m covariance matrix (symmetric positive semi-definite).

Offers
------
- `NoiseModel`: the base class (`covariance`, `sample`, `to_spec`).
- `NoNoise`, `RelativeNoise`, `AbsoluteNoise`, `CovarianceNoise`: the models.
- `noise_from_spec`: build a model from its JSON form (``None``/``{}``, ``{"relative": r}``,
  ``{"sigma": s}``, ``{"covariance": [[...]]}``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._validation import finite_array, matrix, non_negative
from models.errors import InvalidInputError, ShapeError, UnknownNameError

__all__ = [
    "AbsoluteNoise",
    "CovarianceNoise",
    "NoNoise",
    "NoiseModel",
    "RelativeNoise",
    "noise_from_spec",
]

_PSD_TOLERANCE = 1e-10
"""Relative tolerance (to the largest |entry|) for symmetry and for negative eigenvalues
of a given covariance: round-off of a matrix written as decimal JSON, not real asymmetry."""


class NoiseModel:
    """Base class of the noise models.

    Subclasses implement `covariance`, `sample` and `to_spec`; models are immutable
    values that compare equal when their specifications are equal.

    Examples
    --------
    >>> noise = noise_from_spec({'relative': 0.02})
    >>> noise.to_spec()
    {'relative': 0.02}
    >>> H = np.array([[1.0, 1.0], [0.0, 2.0]])
    >>> noise.covariance(H, R=np.eye(2)).round(6)
    array([[0.0008, 0.    ],
           [0.    , 0.0016]])
    """

    __slots__ = ()

    def covariance(self, H: ArrayLike, R: ArrayLike | None = None) -> NDArray[np.float64]:
        """Return the noise covariance R_nn for a system.

        Parameters
        ----------
        H : (m, n) array_like
            The system matrix.
        R : (n, n) array_like, optional
            The correlation matrix <rho rho^t> of the training BRDFs (needed by models
            whose noise depends on the signal).

        Returns
        -------
        R_nn : (m, m) ndarray
        """
        raise NotImplementedError

    def sample(self, v: ArrayLike, rng: np.random.Generator) -> NDArray[np.float64]:
        """Return the pixel values with noise drawn from the model added.

        Parameters
        ----------
        v : (..., m) array_like
            Noise-free pixel values.
        rng : numpy.random.Generator
            The random source (seed it for reproducible draws).

        Returns
        -------
        (..., m) ndarray
            Noisy values (float64), same shape as `v`.
        """
        raise NotImplementedError

    def to_spec(self) -> dict[str, Any] | None:
        """Return the JSON form (None for no noise); `noise_from_spec` inverts it."""
        raise NotImplementedError

    @property
    def is_zero(self) -> bool:
        """bool: True if the model adds no noise at all."""
        return False

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, NoiseModel):
            return NotImplemented
        return type(self) is type(other) and self.to_spec() == other.to_spec()

    def __hash__(self) -> int:
        return hash(repr(self.to_spec()))

    def __repr__(self) -> str:
        return f"noise_from_spec({self.to_spec()!r})"

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError(f"{type(self).__name__} is immutable")

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        # rebuilt from the JSON form, so pickling and deep copies go through validation
        return (noise_from_spec, (self.to_spec(),))


class NoNoise(NoiseModel):
    """No noise: R_nn = 0 and sampling returns the values unchanged.

    Examples
    --------
    >>> NoNoise().to_spec() is None
    True
    >>> NoNoise().covariance(np.ones((3, 2)))
    array([[0., 0., 0.],
           [0., 0., 0.],
           [0., 0., 0.]])
    """

    __slots__ = ()

    def covariance(self, H: ArrayLike, R: ArrayLike | None = None) -> NDArray[np.float64]:
        m = matrix(H, "system matrix H").shape[0]
        return np.zeros((m, m))

    def sample(self, v: ArrayLike, rng: np.random.Generator) -> NDArray[np.float64]:
        return np.array(finite_array(v, "pixel values v"), dtype=np.float64)

    def to_spec(self) -> None:
        return None

    @property
    def is_zero(self) -> bool:
        return True


class RelativeNoise(NoiseModel):
    """Noise proportional to the signal: each value v_i gets N(0, (r v_i)^2).

    Parameters
    ----------
    r : float
        Relative standard deviation, >= 0 (0.02 for the patent's 2 %).

    Examples
    --------
    >>> noise = RelativeNoise(0.1)
    >>> noise.covariance(np.array([[1.0, 0.0], [0.0, 3.0]]), R=np.eye(2)).round(6)
    array([[0.01, 0.  ],
           [0.  , 0.09]])
    >>> noise.sample(np.ones((2, 2)), np.random.default_rng(0)).shape
    (2, 2)
    """

    __slots__ = ("r",)
    r: float

    def __init__(self, r: float) -> None:
        object.__setattr__(self, "r", non_negative(r, "relative noise r"))

    def covariance(self, H: ArrayLike, R: ArrayLike | None = None) -> NDArray[np.float64]:
        H = matrix(H, "system matrix H")
        if R is None:
            raise InvalidInputError(
                "relative noise scales with the signal, so its covariance needs the training "
                "samples' correlation R; give samples, or use absolute (sigma) or covariance noise"
            )
        R = finite_array(R, "correlation matrix R")
        n = H.shape[1]
        if R.shape != (n, n):
            raise ShapeError(
                f"correlation matrix R must be ({n}, {n}) for H {H.shape}, got {R.shape}"
            )
        signal_power = np.einsum("ij,ij->i", H @ R, H)  # diag(H R H^t) = <(H rho)_i^2>
        return np.diag(self.r**2 * signal_power)

    def sample(self, v: ArrayLike, rng: np.random.Generator) -> NDArray[np.float64]:
        v = finite_array(v, "pixel values v")
        return v + self.r * v * rng.standard_normal(v.shape)

    def to_spec(self) -> dict[str, Any]:
        return {"relative": self.r}

    @property
    def is_zero(self) -> bool:
        return self.r == 0.0


class AbsoluteNoise(NoiseModel):
    """Signal-independent white noise of standard deviation sigma: R_nn = sigma^2 I.

    Parameters
    ----------
    sigma : float
        Standard deviation in pixel units, >= 0.

    Examples
    --------
    >>> AbsoluteNoise(0.5).covariance(np.ones((2, 4)))
    array([[0.25, 0.  ],
           [0.  , 0.25]])
    """

    __slots__ = ("sigma",)
    sigma: float

    def __init__(self, sigma: float) -> None:
        object.__setattr__(self, "sigma", non_negative(sigma, "noise sigma"))

    def covariance(self, H: ArrayLike, R: ArrayLike | None = None) -> NDArray[np.float64]:
        m = matrix(H, "system matrix H").shape[0]
        return self.sigma**2 * np.eye(m)

    def sample(self, v: ArrayLike, rng: np.random.Generator) -> NDArray[np.float64]:
        v = finite_array(v, "pixel values v")
        return v + self.sigma * rng.standard_normal(v.shape)

    def to_spec(self) -> dict[str, Any]:
        return {"sigma": self.sigma}

    @property
    def is_zero(self) -> bool:
        return self.sigma == 0.0


class CovarianceNoise(NoiseModel):
    """Gaussian noise with a given m x m covariance (symmetric positive semi-definite).

    Parameters
    ----------
    matrix : (m, m) array_like
        The covariance R_nn. It is symmetrised; asymmetry or negative eigenvalues beyond
        round-off (1e-10 of the largest entry) are refused.

    Attributes
    ----------
    matrix : (m, m) ndarray
        The covariance (read-only), symmetrised.

    Its specification (`to_spec`) holds the matrix as given, not the symmetrised one, so
    a model serialises back to the numbers it was made from (a request and the stored
    estimator carry one form of the noise, bit for bit).

    Examples
    --------
    >>> CovarianceNoise([[1.0, 0.5], [0.5, 2.0]]).to_spec()
    {'covariance': [[1.0, 0.5], [0.5, 2.0]]}
    """

    __slots__ = ("_factor", "_given", "matrix")
    matrix: NDArray[np.float64]

    def __init__(self, matrix: ArrayLike) -> None:
        C = finite_array(matrix, "noise covariance")
        given = np.array(C, dtype=np.float64)
        given.flags.writeable = False
        if C.ndim != 2 or C.shape[0] != C.shape[1] or C.shape[0] == 0:
            raise ShapeError(
                f"noise covariance must be a square (m, m) matrix, got shape {C.shape}"
            )
        scale = float(np.abs(C).max()) or 1.0
        # Checks run on C / scale so that entries near the float64 limit cannot overflow.
        C_unit = C / scale
        asymmetry = float(np.abs(C_unit - C_unit.T).max())
        if asymmetry > _PSD_TOLERANCE:
            raise InvalidInputError(
                f"noise covariance must be symmetric; max |C - C^t| is {asymmetry * scale:.3g} "
                f"(largest entry {scale:.3g})"
            )
        C_unit = (C_unit + C_unit.T) / 2.0
        try:
            eigenvalues, eigenvectors = np.linalg.eigh(C_unit)
        except np.linalg.LinAlgError:
            raise InvalidInputError(
                "noise covariance has no reliable eigen-decomposition (LAPACK did not "
                "converge); expected a symmetric positive semi-definite matrix"
            ) from None
        if eigenvalues[0] < -_PSD_TOLERANCE:
            raise InvalidInputError(
                "noise covariance must be positive semi-definite; its smallest eigenvalue is "
                f"{eigenvalues[0]:.3g} times its largest entry ({scale:.3g})"
            )
        C = C_unit * scale
        # n = z @ factor^t with z ~ N(0, I) has covariance factor factor^t = C
        factor = eigenvectors * (np.sqrt(np.clip(eigenvalues, 0.0, None)) * math.sqrt(scale))
        C.flags.writeable = False
        factor.flags.writeable = False
        object.__setattr__(self, "matrix", C)
        object.__setattr__(self, "_factor", factor)
        object.__setattr__(self, "_given", given)

    @property
    def m(self) -> int:
        """int: the number of illuminations the covariance is for."""
        return int(self.matrix.shape[0])

    def covariance(self, H: ArrayLike, R: ArrayLike | None = None) -> NDArray[np.float64]:
        m = matrix(H, "system matrix H").shape[0]
        if m != self.m:
            raise ShapeError(
                f"noise covariance is {self.m} x {self.m} but the system has {m} illuminations; "
                f"expected a {m} x {m} matrix"
            )
        return self.matrix.copy()

    def sample(self, v: ArrayLike, rng: np.random.Generator) -> NDArray[np.float64]:
        v = finite_array(v, "pixel values v")
        if v.ndim == 0 or v.shape[-1] != self.m:
            raise ShapeError(
                f"pixel values must have {self.m} values on the last axis (the covariance's "
                f"size), got shape {v.shape}"
            )
        return v + rng.standard_normal(v.shape) @ self._factor.T

    def to_spec(self) -> dict[str, Any]:
        return {"covariance": self._given.tolist()}

    @property
    def is_zero(self) -> bool:
        return not np.any(self.matrix)


_SPEC_KEYS = {"relative": RelativeNoise, "sigma": AbsoluteNoise, "covariance": CovarianceNoise}


def noise_from_spec(spec: Mapping[str, Any] | NoiseModel | None) -> NoiseModel:
    """Build a noise model from its JSON form.

    Parameters
    ----------
    spec : mapping or NoiseModel or None
        None or ``{}`` for no noise; ``{"relative": r}``, ``{"sigma": s}`` or
        ``{"covariance": [[...], ...]}``. A `NoiseModel` is returned as it is.

    Returns
    -------
    NoiseModel

    Raises
    ------
    UnknownNameError
        For a key other than relative, sigma and covariance.
    InvalidInputError
        For more than one key or an invalid value.

    Examples
    --------
    >>> noise_from_spec({'sigma': 0.01})
    noise_from_spec({'sigma': 0.01})
    >>> noise_from_spec(None)
    noise_from_spec(None)
    """
    if spec is None:
        return NoNoise()
    if isinstance(spec, NoiseModel):
        return spec
    if not isinstance(spec, Mapping):
        raise InvalidInputError(f"noise must be an object or null, got {spec!r}")
    if not spec:
        return NoNoise()
    unknown = sorted(str(k) for k in spec if k not in _SPEC_KEYS)
    if unknown:
        raise UnknownNameError(
            f"unknown noise model {unknown[0]!r}; expected one of {sorted(_SPEC_KEYS)}"
        )
    if len(spec) != 1:
        raise InvalidInputError(
            f"noise must name exactly one model, got {sorted(spec)}; expected one of "
            f"{sorted(_SPEC_KEYS)}"
        )
    ((name, value),) = spec.items()
    return _SPEC_KEYS[name](value)
