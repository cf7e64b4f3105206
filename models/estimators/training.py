"""`train`: the one entry point that trains every estimator method of this package.

It dispatches over `models.estimators.methods.METHODS` (the linear methods) and
``wiener_mixture``, trained here: one affine MMSE estimator per component (the sets
given, or one set split by `models.estimators.kmeans`) and the mixture's predicted error
measured on the training samples (`models.estimators.mixture.MixtureEstimator`).

Each of these methods registers its `models.estimators.kinds.Training` here: it trains on
a rig from a `models.estimators.kinds.TrainingInput`, a linear method from the one set
its samples pool into (explicit vectors, a parameter grid evaluated on the rig's domain,
or every sample set), ``wiener_mixture`` from one component per set.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._validation import finite_array, matrix
from models.domain import is_hemisphere, training_samples
from models.errors import IllConditionedError, InvalidInputError, ShapeError, UnknownNameError
from models.estimators.kinds import Training, TrainingInput, TrainingRig, register_training
from models.estimators.kmeans import _split
from models.estimators.linear import Estimator
from models.estimators.methods import FULL_COVARIANCE_MAX_N, METHODS, STREAMED
from models.estimators.mixture import MAX_COMPONENTS, MixtureEstimator
from models.estimators.prior import _angles, _prior, _samples
from models.estimators.solve import (
    MAX_CONDITION_SYSTEM,
    _json_float,
    _numerical_rank,
    _singular_values,
    _solve_spd,
    _summary,
    _symmetric,
)
from models.grid import AngleGrid
from models.lights import PointLight, PointLights
from models.noise import NoiseModel, noise_from_spec
from models.reflectance import sample_brdfs
from models.sample_rows import SampleRows
from models.sample_sets import sample_set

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
    samples : (N, n) array_like or SampleRows, or a sequence of them, optional
        Training BRDFs on the grid (`models.sample_rows.SampleRows`: rows made when
        asked; ``wiener`` and ``wiener_affine`` on a domain of more than
        `FULL_COVARIANCE_MAX_N` sum them block by block, never holding them all).
        Required by the Wiener methods; for the others they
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
        if isinstance(samples, SampleRows):
            samples = samples.array()
        elif isinstance(samples, Sequence) and not isinstance(samples, np.ndarray):
            samples = [s.array() if isinstance(s, SampleRows) else s for s in samples]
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
    if isinstance(samples, SampleRows):
        if samples.n != n:
            raise ShapeError(
                f"the training rows have {samples.n} values each but H has {n} columns"
            )
        if method in STREAMED and n > FULL_COVARIANCE_MAX_N:  # summed as they are made
            return trainer(H, samples, noise_from_spec(noise), _angles(angles_deg, n))
        samples = samples.array()
    return trainer(H, _samples(samples, n), noise_from_spec(noise), _angles(angles_deg, n))


# --- training a wiener_mixture ------------------------------------------------------

_PREDICTION_SEED = 0
"""Seed of the noise drawn for the predicted error of a mixture estimator."""


def _component_samples(
    samples: ArrayLike | Sequence[ArrayLike] | None, n: int, components: int | None
) -> list[NDArray[np.float64]]:
    """The K component sets of wiener_mixture: the sets given, or one set split."""
    if samples is None:
        raise InvalidInputError(
            "wiener_mixture learns from training samples: give a list of (N_k, n) sets (one "
            "per component), or one (N, n) set and a number of components"
        )
    if isinstance(samples, np.ndarray) or (
        isinstance(samples, Sequence) and samples and not isinstance(samples[0], np.ndarray)
        and np.ndim(samples[0]) == 1
    ):  # fmt: skip
        pooled = _samples(samples, n)
        assert pooled is not None
        K = 1 if components is None else int(components)
        if not 1 <= K <= MAX_COMPONENTS:
            raise InvalidInputError(f"components must lie in [1, {MAX_COMPONENTS}], got {K}")
        return _split(pooled, K)
    if components is not None:
        raise InvalidInputError(
            "components splits one sample set; a list of sets is already one component each"
        )
    if not isinstance(samples, Sequence) or not 1 <= len(samples) <= MAX_COMPONENTS:
        raise InvalidInputError(
            f"wiener_mixture takes 1 to {MAX_COMPONENTS} component sample sets, got "
            f"{len(samples) if isinstance(samples, Sequence) else type(samples).__name__}"
        )
    sets = []
    for k, values in enumerate(samples):
        S = _samples(values, n)
        assert S is not None
        if S.shape[0] < 2:
            raise InvalidInputError(
                f"component {k} has {S.shape[0]} sample; a component needs at least 2 to have "
                "a covariance"
            )
        sets.append(S)
    return sets


def _mixture_weights(weights: ArrayLike | None, counts: list[int]) -> NDArray[np.float64]:
    if weights is None:
        pi = np.asarray(counts, dtype=np.float64)
    else:
        pi = finite_array(weights, "mixture weights")
        if pi.shape != (len(counts),) or np.any(pi <= 0):
            raise InvalidInputError(
                f"mixture weights must be {len(counts)} positive numbers (one per component), "
                f"got {np.asarray(weights).tolist()}"
            )
    return pi / pi.sum()


@dataclass(frozen=True)
class _LargeMoments:
    """A component's moments on a large domain without n x n matrices: count, mean mu
    (n,), C the covariance's diagonal (n,), R = H R H^t (m, m) (for relative noise) and
    HC = H C (m, n)."""

    count: int
    mu: NDArray[np.float64]
    C: NDArray[np.float64]
    R: NDArray[np.float64]
    HC: NDArray[np.float64]


def _moments(samples: NDArray[np.float64], H: NDArray[np.float64]) -> _LargeMoments:
    """`_LargeMoments` of samples (N, n): about 2 N m n flops."""
    N = samples.shape[0]
    mu = samples.mean(axis=0)
    G = samples @ H.T  # (N, m)
    R_v = G.T @ G / N
    G -= G.mean(axis=0)  # G^t (F - 1 mu^t) = (G - <G>)^t F
    variance = np.einsum("ij,ij->j", samples, samples) / N - mu * mu
    return _LargeMoments(N, mu, variance, R_v, G.T @ samples / N)


def _train_wiener_mixture(
    H: NDArray[np.float64],
    components: list[NDArray[np.float64]],
    noise: NoiseModel,
    angles_deg: NDArray[np.float64],
    weights: ArrayLike | None,
    labels: list[str],
) -> MixtureEstimator:
    """One affine MMSE estimator per component, and the mixture's predicted error."""
    pooled = np.concatenate(components)
    n = H.shape[1]
    large = n > FULL_COVARIANCE_MAX_N  # no n x n matrix: the diagonals of E only
    pooled_prior = _moments(pooled, H) if large else _prior(pooled, centred=True)
    assert pooled_prior is not None
    # relative noise: from the pooled samples (diag(H R H^t) only)
    R_nn = noise.covariance(*((np.eye(H.shape[0]), pooled_prior.R) if large else
                              (H, pooled_prior.R)))  # fmt: skip
    counts = [int(c.shape[0]) for c in components]
    pi = _mixture_weights(weights, counts)
    parts: dict[str, list[NDArray[np.float64]]] = {k: [] for k in ("mu", "W", "b", "L", "E", "Hmu")}
    conditions = []
    for k, samples in enumerate(components):
        if len(components) == 1:
            prior = pooled_prior
        else:
            prior = _moments(samples, H) if large else _prior(samples, centred=True)
        assert prior is not None
        HC = prior.HC if large else H @ prior.C
        S = HC @ H.T + R_nn
        X, condition = _solve_spd(
            S, HC, f"H C H^t + R_nn of component {k} ({labels[k]})",
            "does not vary over the component's samples",
        )  # fmt: skip
        conditions.append(condition)
        W = X.T
        S = (S + S.T) / 2.0
        scale = 1.0 / np.sqrt(np.diag(S))
        try:  # S = D L_s L_s^t D with D = diag(1 / scale): L = D L_s
            L_scaled = np.linalg.cholesky(S * np.outer(scale, scale))
        except np.linalg.LinAlgError:
            raise IllConditionedError(
                f"H C H^t + R_nn of component {k} ({labels[k]}) is not positive definite "
                "(Cholesky failed)",
                condition,
            ) from None
        parts["L"].append(L_scaled / scale[:, None])
        parts["mu"].append(prior.mu)
        parts["W"].append(W)
        parts["b"].append(prior.mu - W @ (H @ prior.mu))
        if large:
            parts["E"].append(prior.C - np.einsum("ij,ji->i", W, HC))  # prior.C: diag(C)
        else:
            parts["E"].append(_symmetric(prior.C - W @ HC))
        parts["Hmu"].append(H @ prior.mu)
    stacked = {k: np.stack(v) for k, v in parts.items()}
    provisional = MixtureEstimator(
        pi, stacked["mu"], stacked["W"], stacked["b"], stacked["L"], stacked["E"],
        stacked["Hmu"], angles_deg, noise, {}, np.zeros((n,) if large else (n, n)),
        tuple(labels),
    )  # fmt: skip
    # the predicted error over the prior: every training sample seen through H with the
    # noise model's noise (seeded), estimated, each component weighted by pi_k
    rng = np.random.default_rng(_PREDICTION_SEED)
    E = np.zeros((n,) if large else (n, n))
    for k, samples in enumerate(components):
        v = noise.sample(samples @ H.T, rng)
        error = provisional.estimate(v, workers=1) - samples
        if large:
            E += pi[k] * np.einsum("ij,ij->j", error, error) / samples.shape[0]
        else:
            E += pi[k] * (error.T @ error) / samples.shape[0]
    E = E if large else _symmetric(E)
    svals = _singular_values(H)
    summary = _summary(
        H, svals, pooled_prior.count, max(conditions), MAX_CONDITION_SYSTEM,
        _numerical_rank(svals, H.shape), E,
    )  # fmt: skip
    known = float(np.einsum("k,ki->" if large else "k,kii->", pi, stacked["E"]))
    summary.update(
        prior="mixture",
        components=len(components),
        component_labels=list(labels),
        component_counts=counts,
        weights=[float(x) for x in pi],
        component_conditions=[_json_float(c) for c in conditions],
        predicted_rmse_component_known=math.sqrt(max(known, 0.0) / n),
    )
    return MixtureEstimator(
        pi, stacked["mu"], stacked["W"], stacked["b"], stacked["L"], stacked["E"],
        stacked["Hmu"], angles_deg, noise, summary, E, tuple(labels),
    )  # fmt: skip


# --- the registered training methods ------------------------------------------------


def _grid_angles(rig: TrainingRig) -> NDArray[np.float64] | None:
    """The grid angles an estimator carries (None on a hemisphere rig: the indices)."""
    return None if is_hemisphere(rig.domain) else rig.domain.degrees


def _pooled(rig: TrainingRig, given: TrainingInput) -> NDArray[np.float64] | SampleRows | None:
    """The one sample set of a pooling method: every set, a grid on the domain, or vectors
    (sets given as `SampleRows` pool into one, made when asked: no copy of a dome's
    prior, 1.9 GB)."""
    if given.components is not None:
        parts = [vectors for _, vectors in given.components]
        if len(parts) == 1:
            return parts[0]
        if all(isinstance(part, SampleRows) for part in parts):
            return SampleRows.pooled(parts)
        return np.concatenate([_vectors(part) for part in parts])
    if given.samples is None and given.parameters is not None:
        assert given.family is not None
        if is_hemisphere(rig.domain):
            grid_set = sample_set({"model": given.family, "parameters": given.parameters})
            return training_samples(grid_set, rig.domain, camera=rig.camera)
        return sample_brdfs(given.family, rig.domain, rig.view_deg, given.parameters)
    return given.samples


def _vectors(samples: Any) -> Any:
    """Rows made into one array (`SampleRows.array`); anything else as it is."""
    return samples.array() if isinstance(samples, SampleRows) else samples


def _linear(method: str) -> Training:
    def fit(rig: TrainingRig, given: TrainingInput) -> Any:
        samples = _pooled(rig, given)
        if _near(rig, method):  # each pixel's own estimator needs every sample
            samples = _vectors(samples)
        estimator = train(method, rig.H, samples, given.noise, _grid_angles(rig))
        assert isinstance(estimator, Estimator)
        return _across_image(rig, estimator, samples, given)

    return Training(method, fit)


def _fit_mixture(rig: TrainingRig, given: TrainingInput) -> Estimator | MixtureEstimator:
    angles = _grid_angles(rig)
    if given.components is None:
        return train("wiener_mixture", rig.H, _pooled(rig, given), given.noise, angles,
                     components=given.split)  # fmt: skip
    if given.split:
        ((label, pooled),) = given.components
        labels = [label] if given.split == 1 else [f"{label} {k}" for k in range(given.split)]
        return train("wiener_mixture", rig.H, _vectors(pooled), given.noise, angles,
                     components=given.split, labels=labels)  # fmt: skip
    return train(
        "wiener_mixture",
        rig.H,
        [_vectors(vectors) for _, vectors in given.components],
        given.noise,
        angles,
        weights=given.weights,
        labels=[label for label, _ in given.components],
    )


def _across_image(
    rig: TrainingRig, estimator: Estimator, samples: Any, given: TrainingInput
) -> Any:
    """A rig whose pixels are points (``pixel_size_cm``) under point LEDs: the estimator
    of each pixel's own point (`models.estimators.varying`), ``estimator`` the origin's."""
    from models.estimators.varying import vary_across_image  # it imports models.near_field
    from models.near_field import train_near_field

    if not _near(rig, estimator.method):
        return estimator
    pixel_size_cm = getattr(rig, "pixel_size_cm", None)
    factor = train_near_field(
        estimator.method, rig.illuminations, rig.domain, samples, given.noise,
        sensitivity=rig.sensitivity,
    )  # fmt: skip
    return vary_across_image(
        estimator, factor, pixel_size_cm, getattr(rig, "principal_point_px", None)
    )


def _near(rig: TrainingRig, method: str) -> bool:
    """Whether `_across_image` trains each pixel's estimator on this rig."""
    from models.near_field import NEAR_FIELD_METHODS

    near = any(isinstance(light, PointLight | PointLights) for light in rig.illuminations)
    return (
        getattr(rig, "pixel_size_cm", None) is not None and near and (method in NEAR_FIELD_METHODS)
    )


for _method in METHODS:
    register_training(_linear(_method))
register_training(Training("wiener_mixture", _fit_mixture, mixes_sets=True, from_vectors=False))
