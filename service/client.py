"""Moved to `brdf_client.client` (distribution ``brdf-client``); re-exported for old imports."""

from brdf_client.client import BRDFClient, ClientError, ServiceUnreachableError, Stored

__all__ = ["BRDFClient", "ClientError", "ServiceUnreachableError", "Stored"]
