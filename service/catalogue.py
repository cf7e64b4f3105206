"""The application's stores and caches, typed, as one value a route depends on.

A `Catalogue` holds what the work behind an endpoint reads: the settings, the store of
rigs, estimators and objects, the chunks of objects, and the three in-memory caches of
loaded values (estimators, rig values, opened objects). `service.deps.CatalogueDep`
injects it as one dependency, assembled from the dependencies of its parts, so
``app.dependency_overrides`` of any one of them (e.g. `service.deps.get_store`) holds for
it too.

- `Catalogue`: the typed value.
- `LoadedEstimatorCache`, `RigValueCache`, `OpenedObjectCache`: the types of the three caches.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypeAlias

from service.estimators.service import LoadedEstimator
from service.objects.service import LoadedObject
from service.rigs.service import Rig
from service.settings import Settings
from service.storage.base import Store
from service.storage.cache import ValueCache
from service.storage.chunks import ChunkStore

__all__ = ["Catalogue", "LoadedEstimatorCache", "OpenedObjectCache", "RigValueCache"]

#: Loaded estimators by id (`service.estimators.service.load_estimator`).
LoadedEstimatorCache: TypeAlias = ValueCache[LoadedEstimator]
#: Rig values by id (`service.rigs.service.load_rig`).
RigValueCache: TypeAlias = ValueCache[Rig]
#: Opened objects by id (`service.objects.service.load_object`).
OpenedObjectCache: TypeAlias = ValueCache[LoadedObject]


@dataclass(frozen=True)
class Catalogue:
    """What the work of a request reads, each part typed.

    Attributes
    ----------
    settings : Settings
        The application's settings.
    store : Store
        The open store (rigs, estimators, objects' rows).
    chunks : ChunkStore
        The chunk arrays of objects.
    estimators : LoadedEstimatorCache
        Loaded estimators.
    rigs : RigValueCache
        Rig values (system matrices, white responses).
    objects : OpenedObjectCache
        Opened objects.
    """

    settings: Settings
    store: Store
    chunks: ChunkStore
    estimators: LoadedEstimatorCache
    rigs: RigValueCache
    objects: OpenedObjectCache
