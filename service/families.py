"""Operation families: what every route of one operation depends on, declared once.

An operation often has several routes: a JSON route and its ``.npy`` / ``.npz`` twins
(estimate, estimate.npy, estimate.npz), or several views of one stored object (its tiles
and its IIIF images). Every route of a family takes the family's dependencies in its
decorator (``dependencies=ESTIMATE``), so twins cannot differ in their key, their slot
or their time budget: a new twin gets them by naming its family.

Offers (tuples of FastAPI ``Depends``, in the order they run):

- `REGISTER`: registerRig (write key, a computing slot; its body is JSON or an ``.lp``
  file, told apart by the endpoint).
- `TRAIN`: trainEstimator, trainEstimatorNpy (write key, a computing slot).
- `SIMULATE`: simulate, simulateNpy (read key, JSON body, a computing slot).
- `ESTIMATE`: estimate, estimateNpy, estimateNpz (read key, a computing slot).
- `RENDER`: getObjectTile, getObjectIiifImage (read key, ``If-None-Match``, an image slot
  with the image time budget).
- `PIXEL`: getObjectPixel (read key, an image slot with the image time budget).
- `EXPORT`: exportRelight, exportOpenlimeBrdf, getObjectRtiInfo, getObjectRtiPlaneInfo,
  getObjectRtiPlaneImage (read key, an image slot with the image time budget).

The image uploads (estimateImages, relightImages, createObject) take the same image slot
inside `service.images.router` (after the media type is checked, before the body is
read; their time budget starts once the upload is in). The computing slot is taken once
the body is in and the store is at hand (`service.deps.heavy_slot`).
"""

from __future__ import annotations

from fastapi import Depends

from service.arrays import require_json
from service.deps import ConditionalGet, HeavySlot, ImageWork, ReadAuth, WriteAuth

__all__ = ["ESTIMATE", "EXPORT", "PIXEL", "REGISTER", "RENDER", "SIMULATE", "TRAIN"]

_JSON = Depends(require_json)

REGISTER = (WriteAuth, HeavySlot)
TRAIN = (WriteAuth, HeavySlot)
SIMULATE = (ReadAuth, _JSON, HeavySlot)
ESTIMATE = (ReadAuth, HeavySlot)
RENDER = (ReadAuth, ConditionalGet, ImageWork)
PIXEL = (ReadAuth, ImageWork)
EXPORT = (ReadAuth, ImageWork)
