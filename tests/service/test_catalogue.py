"""The typed catalogue of the app's stores and caches, injected as one dependency.

`service.deps.CatalogueDep` is assembled from the dependencies of its parts, so an
override of one part (here `service.deps.get_store`) reaches the routes that take the
catalogue (image uploads, objects), as it reaches every other route.
"""

from __future__ import annotations

import typing
from typing import Any

import numpy as np
from fastapi.testclient import TestClient

from brdf_client.wire import NPY_MEDIA_TYPE, encode_npy
from service.catalogue import Catalogue
from service.deps import get_store
from service.estimators.service import LoadedEstimator
from service.objects.service import LoadedObject
from service.rigs.service import Rig
from service.settings import Settings
from service.storage.base import StorageUnavailableError, Store
from service.storage.cache import ValueCache
from service.storage.chunks import ChunkStore
from tests.service.conftest import assert_problem


class _UnavailableStore:
    """A store whose every call raises `StorageUnavailableError`."""

    def __getattr__(self, name: str) -> Any:
        def fail(*args: Any, **kwargs: Any) -> Any:
            raise StorageUnavailableError("database is locked")

        return fail


def test_every_part_is_typed() -> None:
    hints = typing.get_type_hints(Catalogue)
    assert hints == {
        "settings": Settings,
        "store": Store,
        "chunks": ChunkStore,
        "estimators": ValueCache[LoadedEstimator],
        "rigs": ValueCache[Rig],
        "objects": ValueCache[LoadedObject],
    }


def test_the_app_holds_the_parts_the_catalogue_names(client: TestClient) -> None:
    state = client.app.state
    for cache in (state.cache, state.rigs, state.objects):
        assert isinstance(cache, ValueCache)
    assert isinstance(state.chunks, ChunkStore)
    assert isinstance(state.settings, Settings)


def test_an_override_of_the_store_reaches_the_routes_that_take_the_catalogue(
    client: TestClient,
) -> None:
    stack = encode_npy(np.ones((2, 4, 4), dtype=np.float32))
    client.app.dependency_overrides[get_store] = _UnavailableStore
    try:
        images = client.post(
            "/v1/estimators/" + "e" * 64 + "/estimate/images",
            content=stack,
            headers={"content-type": NPY_MEDIA_TYPE},
        )
        created = client.post(
            "/v1/objects",
            params={"estimator_id": "e" * 64},
            content=stack,
            headers={"content-type": NPY_MEDIA_TYPE},
        )
    finally:
        client.app.dependency_overrides.clear()
    assert_problem(images, 503, "database is locked")
    assert_problem(created, 503, "database is locked")
