"""The Python client of the BRDF estimation service (distribution ``brdf-client``).

It needs only httpx, NumPy and tenacity (orjson and tqdm are used when installed), so
an ingest machine installs it without the server's dependencies::

    pip install ./client            # from a clone; the server's install includes it too

- `brdf_client.client`: `BRDFClient`, one method per endpoint of the v1 contract.
- `brdf_client.transfer`: the image endpoints' multipart parts and answers.
- `brdf_client.ingest`: the ``brdf-ingest`` command for archive folders.
- `brdf_client.rig_files`: readers of RTI ``.lp``, relight ``.dome``, DiLiGenT and near_ps
  light files into hemisphere rig definitions.
- `brdf_client.wire`: the wire format shared with the service (media types, formats,
  JSON, ``.npy``).
"""

from brdf_client.client import BRDFClient, ClientError, ServiceUnreachableError, Stored

__all__ = ["BRDFClient", "ClientError", "ServiceUnreachableError", "Stored"]
