"""The k-means++ split of one pooled sample set into the components of a mixture prior.

Fixed seed: the same set, the same split. Reference: D. Arthur and S. Vassilvitskii,
"k-means++: the advantages of careful seeding", SODA 2007 (`scipy.cluster.vq.kmeans2`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from models.errors import InvalidInputError

_KMEANS_SEED = 0
"""Seed of the k-means++ split of one pooled set into components: the same set, the same
split."""

_KMEANS_ITERATIONS = 50


def _split(samples: NDArray[np.float64], K: int) -> list[NDArray[np.float64]]:
    """Split one pooled set into K clusters: k-means++ in BRDF space, fixed seed."""
    if K == 1:
        return [samples]
    if samples.shape[0] < 2 * K:
        raise InvalidInputError(
            f"{samples.shape[0]} samples cannot be split into {K} components of at least 2 "
            "samples each; give more samples or fewer components"
        )
    import scipy.cluster.vq  # only this path needs it

    try:
        _, label = scipy.cluster.vq.kmeans2(
            samples, K, iter=_KMEANS_ITERATIONS, minit="++", missing="raise",
            check_finite=False, rng=np.random.default_rng(_KMEANS_SEED),
        )  # fmt: skip
    except scipy.cluster.vq.ClusterError:
        raise InvalidInputError(
            f"k-means left a component empty when splitting {samples.shape[0]} samples into "
            f"{K}: the samples have fewer than {K} distinct clusters; use fewer components"
        ) from None
    return [samples[label == k] for k in range(K)]
