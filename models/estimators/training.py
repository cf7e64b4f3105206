"""`train`: the one entry point that trains every estimator method of this package.

It dispatches over `models.estimators.methods.METHODS` (the linear methods) and
``wiener_mixture`` (`models.estimators.mixture`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from numpy.typing import ArrayLike

from models._validation import matrix
from models.errors import InvalidInputError, UnknownNameError
from models.estimators.linear import Estimator
from models.estimators.methods import METHODS
from models.estimators.mixture import MixtureEstimator, _component_samples, _train_wiener_mixture
from models.estimators.prior import _angles, _samples
from models.grid import AngleGrid
from models.noise import NoiseModel, noise_from_spec

__all__ = ["train"]


def train(
    method: str,
    H: ArrayLike,
    samples: ArrayLike | None = None,
    noise: NoiseModel | Mapping[str, Any] | None = None,
    angles_deg: ArrayLike | AngleGrid | None = None,
    *,
    components: int | None = None,
    weights: ArrayLike | None = None,
    labels: Sequence[str] | None = None,
) -> Estimator | MixtureEstimator:
    """Train an estimator.

    Parameters
    ----------
    method : str
        ``inverse``, ``pseudo_inverse``, ``wiener``, ``wiener_affine`` (see `METHODS`) or
        ``wiener_mixture``.
    H : (m, n) array_like
        The system matrix.
    samples : (N, n) array_like, or sequence of (N_k, n) array_like, optional
        Training BRDFs on the grid. Required by the Wiener methods; for the others they
        are the prior of the predicted error (without them only the noise term is
        predicted and ``summary["prior"]`` is ``"none"``). For ``wiener_mixture``: a
        sequence of K sets, one component each, or one set split into `components`.
    noise : NoiseModel or mapping or None
        The noise model or its JSON form (None: no noise). Relative noise needs samples;
        for ``wiener_mixture`` its R_nn = diag(r^2 diag(H R H^t)) takes R = <rho rho^t>
        over all samples pooled (docs/method.md, 'The mixture prior'), one R_nn for all components.
    angles_deg : (n,) array_like or AngleGrid, optional
        The grid's angles in degrees (default: the indices 0 .. n-1).
    components : int, optional
        ``wiener_mixture`` with one set: split it into this many components by k-means++
        in BRDF space (fixed seed; default 1).
    weights : (K,) array_like, optional
        ``wiener_mixture``: the prior weights pi_k (positive, normalised here; default
        proportional to the components' sample counts).
    labels : sequence of str, optional
        ``wiener_mixture``: a name per component (default ``"component k"``).

    Returns
    -------
    Estimator or MixtureEstimator
        A `MixtureEstimator` for ``wiener_mixture``: its predicted error is measured on
        the training samples themselves, seen through H with noise drawn from the noise
        model (fixed seed) and estimated, each component weighted by pi_k.

    Raises
    ------
    UnknownNameError
        For an unknown method.
    IllConditionedError
        For a non-square, singular or ill-conditioned H (inverse, pseudo_inverse) or a
        singular or ill-conditioned H R H^t + R_nn (wiener, wiener_affine); it carries
        the condition number.
    ShapeError, NonFiniteError, InvalidInputError
        For inputs of the wrong shape, with NaN or inf, or missing samples.

    Examples
    --------
    >>> from models.grid import AngleGrid
    >>> from models.lights import SourceArray
    >>> from models.reflectance import sample_brdfs
    >>> from models.system import system_matrix
    >>> grid = AngleGrid.from_range(0, 89, 1)
    >>> rig = [SourceArray(centre_deg=c, distance_cm=10) for c in range(15, 80, 10)]
    >>> H = system_matrix(rig, grid)
    >>> values = {'rho_d': [0.1, 0.5, 0.9], 'rho_s': [0.1, 0.5], 'alpha': [0.1, 0.3]}
    >>> samples = sample_brdfs('ward', grid, 45.0, values)
    >>> W = train('wiener', H, samples, {'relative': 0.02}, angles_deg=grid)
    >>> W.method, W.W.shape, round(W.predicted_rmse, 4)
    ('wiener', (90, 7), 0.0479)
    >>> W.estimate(H @ samples[0]).shape
    (90,)
    """
    if method == "wiener_mixture":
        H = matrix(H, "system matrix H")
        n = H.shape[1]
        sets = _component_samples(samples, n, components)
        if labels is None:
            labels = [f"component {k}" for k in range(len(sets))]
        elif len(labels) != len(sets):
            raise InvalidInputError(
                f"{len(sets)} components need {len(sets)} labels, got {len(labels)}"
            )
        return _train_wiener_mixture(
            H, sets, noise_from_spec(noise), _angles(angles_deg, n), weights, list(labels)
        )
    trainer = METHODS.get(method) if isinstance(method, str) else None
    if trainer is None:
        raise UnknownNameError(
            f"unknown estimator method {method!r}; expected one of {[*METHODS, 'wiener_mixture']}"
        )
    given = [k for k, v in (("components", components), ("weights", weights), ("labels", labels))
             if v is not None]  # fmt: skip
    if given:
        raise InvalidInputError(f"{', '.join(given)} apply to wiener_mixture only, not {method}")
    H = matrix(H, "system matrix H")
    n = H.shape[1]
    return trainer(H, _samples(samples, n), noise_from_spec(noise), _angles(angles_deg, n))
