"""Settings of the service, read from ``BRDF_*`` environment variables (pydantic-settings).

Offers:

- `Settings`: every tunable of the service: where data lives, how the server listens,
  API keys, and the request limits that protect it from oversized input.

Each field is also an environment variable with the prefix ``BRDF_`` (``BRDF_DATA_DIR``,
``BRDF_PORT``, ``BRDF_API_KEYS``, ``BRDF_MAX_BODY_BYTES``, ...). ``BRDF_DATABASE_URL``
selects the shared PostgreSQL store (several replicas on one database) instead of SQLite.
``BRDF_API_KEYS`` takes a comma-separated list (``key1,key2``) or a JSON list. There is no
default key: without keys every write is open, and the service logs a warning at start.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from service.schemas import (
    MAX_ANGLES,
    MAX_DIRECTIONS,
    MAX_ILLUMINATIONS,
    MAX_PAGE_SIZE,
    MAX_SOURCES,
)

__all__ = ["DEFAULT_TILE_PIXELS", "Settings"]

_MIB = 1024 * 1024

#: Pixels per tile of the image pipeline (`service.images.pipeline`). 16,384 keeps a
#: tile's m float32 vectors (448 KB for m = 7) within a core's cache and its product below
#: OpenBLAS's threading threshold: measured 1.4-2x less CPU per pixel than 262,144 with one
#: BLAS thread, and 3x+ faster in wall time on the shared 2-core machine, where 32,768 and
#: more fall off a cliff (multi-threaded BLAS per tile). Fits (model_fit tiles) are not
#: measured here; their per-tile work dominates.
DEFAULT_TILE_PIXELS = 1 << 14


class Settings(BaseSettings):
    """Configuration of one service process.

    Limits are checked before the work they protect; a request over a limit gets a 413
    problem that names the limit and its setting.
    """

    model_config = SettingsConfigDict(env_prefix="BRDF_", extra="ignore", frozen=True)

    # -- where and how ------------------------------------------------------------------
    data_dir: Path = Field(
        default=Path("./data"),
        description="Directory of the embedded store (SQLite file brdf.sqlite3 inside).",
    )
    store_url: str | None = Field(
        default=None,
        description="Store to open instead of the default SQLite file in data_dir.",
    )
    objects_location: str | None = Field(
        default=None,
        description=(
            "Where the chunks of stored objects live: a directory or an fsspec URL "
            "(s3://bucket/prefix, ...) that replicas may share. Default: DATA_DIR/objects."
        ),
    )
    object_dtype: Literal["float32", "float16"] = Field(
        default="float32",
        description=(
            "How normalised stacks of objects are stored: float32, or float16 (half the "
            "bytes, ~3 significant digits; objects whose values do not fit stay float32)."
        ),
    )
    database_url: SecretStr | None = Field(
        default=None,
        description=(
            "PostgreSQL database shared by every replica (postgresql://user:password@host:"
            "port/db); wins over data_dir and store_url. Secret: never logged in full."
        ),
    )
    database_pool_min_size: int = Field(
        default=1, ge=0, le=1000, description="Connections each process keeps open to PostgreSQL."
    )
    database_pool_max_size: int = Field(
        default=10,
        ge=1,
        le=1000,
        description=(
            "Most connections each process opens to PostgreSQL (replicas x workers x this "
            "must stay under the server's max_connections)."
        ),
    )
    database_pool_timeout_s: float = Field(
        default=5.0,
        gt=0,
        le=600,
        description="Wait for a free database connection before answering 503, seconds.",
    )
    database_connect_timeout_s: float = Field(
        default=3.0, gt=0, le=600, description="Bound on one connection attempt, seconds."
    )
    database_startup_timeout_s: float = Field(
        default=30.0,
        gt=0,
        le=3600,
        description="How long a starting process waits for PostgreSQL to answer, seconds.",
    )
    host: str = Field(default="127.0.0.1", description="Interface the server binds to.")
    port: int = Field(default=8000, ge=1, le=65535, description="TCP port of the server.")
    workers: int = Field(default=1, ge=1, le=64, description="Number of worker processes.")
    viewer_vendor_dir: Path | None = Field(
        default=None,
        description=(
            "node_modules folder holding the viewer's npm libraries (default: the one "
            "beside pyproject.toml, where scripts/setup-viewer installs them)."
        ),
    )

    # -- security -----------------------------------------------------------------------
    api_keys: Annotated[list[SecretStr], NoDecode] = Field(
        default_factory=list,
        description=(
            "Accepted API keys (Authorization: Bearer <key>). When set, every request that "
            "changes state needs one. Comma-separated in BRDF_API_KEYS."
        ),
    )
    auth_reads: bool = Field(
        default=False,
        description=(
            "When API keys are set, also require a key for reads and estimation, and for "
            "the API documents (/docs, /openapi.json)."
        ),
    )
    auth_metrics: bool = Field(
        default=False,
        description="When API keys are set, also require a key for GET /metrics.",
    )
    allow_open_writes: bool = Field(
        default=False,
        description=(
            "Start on a non-loopback address without API keys (every write open to anyone "
            "who can reach it); refused unless set."
        ),
    )

    # -- limits -------------------------------------------------------------------------
    max_body_bytes: int = Field(
        default=64 * _MIB,
        ge=1024,
        description="Largest request body accepted, in bytes (checked before reading).",
    )
    max_json_body_bytes: int = Field(
        default=16 * _MIB,
        ge=1024,
        description=(
            "Largest JSON request body, in bytes (decoded JSON numbers take ~30x their text "
            "in memory; send large arrays as .npy)."
        ),
    )
    body_idle_timeout_s: float = Field(
        default=15.0,
        gt=0.0,
        description="Longest pause while a request body arrives, seconds (then 408).",
    )
    body_timeout_s: float = Field(
        default=300.0,
        gt=0.0,
        description="Longest time to receive a whole request body, seconds (then 408).",
    )
    max_concurrent_heavy: int = Field(
        default=2,
        ge=1,
        description=(
            "Computing requests (register, train, simulate, estimate) run at once per "
            "worker; others wait their turn (at most heavy_queue_timeout_s)."
        ),
    )
    heavy_queue_timeout_s: float = Field(
        default=60.0,
        gt=0.0,
        le=3600,
        description=(
            "Longest wait of a computing request for its slot, seconds; then 503 with Retry-After."
        ),
    )
    max_pixels_per_request: int = Field(
        default=1_000_000,
        ge=1,
        description="Most pixel vectors in one estimation or simulation request.",
    )
    max_result_values: int = Field(
        default=100_000_000,
        ge=1,
        description=(
            "Most numbers one simulation or estimation computes (simulate: P x (n + m), "
            "estimate: every array of the answer, P x n and more); checked before anything "
            "is allocated."
        ),
    )
    max_json_result_values: int = Field(
        default=10_000_000,
        ge=1,
        description=(
            "Most numbers of one estimation answered as JSON (encoding holds the worker "
            "for about 0.1 s of CPU per million); larger answers go as .npy or .npz."
        ),
    )
    max_angles: int = Field(
        default=MAX_ANGLES,
        ge=1,
        le=MAX_ANGLES,  # the schemas state the ceiling (service.schemas)
        description="Most incidence angles n in a rig's grid.",
    )
    max_directions: int = Field(
        default=MAX_DIRECTIONS,
        ge=1,
        le=MAX_DIRECTIONS,  # the schemas state the ceiling (service.schemas)
        description="Most incidence directions n in a hemisphere rig's domain.",
    )
    max_illuminations: int = Field(
        default=MAX_ILLUMINATIONS,
        ge=1,
        le=MAX_ILLUMINATIONS,  # the schemas state the ceiling (service.schemas)
        description="Most illuminations m of a rig.",
    )
    max_sources: int = Field(
        default=MAX_SOURCES,
        ge=1,
        le=MAX_SOURCES,  # the schemas state the ceiling (service.schemas)
        description="Most point sources in one illumination.",
    )
    max_rig_sources: int = Field(
        default=100_000,
        ge=1,
        description="Most point sources of all illuminations of one rig together.",
    )
    max_samples: int = Field(
        default=200_000,
        ge=1,
        description="Most training samples N (explicit BRDFs or parameter combinations).",
    )
    max_sample_values: int = Field(
        default=50_000_000,
        ge=1,
        description="Most numbers N * n in a training sample set.",
    )
    max_page_size: int = Field(
        default=MAX_PAGE_SIZE,
        ge=1,
        le=MAX_PAGE_SIZE,  # the schemas state the ceiling (service.schemas)
        description="Largest page of a list endpoint (query parameter limit).",
    )
    # image stacks (service/images): checked from the file headers before decoding
    image_max_body_bytes: int = Field(
        default=4096 * _MIB,
        ge=1024,
        description="Largest multipart body of the image endpoints, in bytes.",
    )
    image_max_frame_pixels: int = Field(
        default=100_000_000,
        ge=1,
        description="Most pixels H * W of one uploaded image (decompression-bomb guard).",
    )
    image_max_stack_bytes: int = Field(
        default=4096 * _MIB,
        ge=1,
        description="Most decoded bytes of one uploaded stack (images, dark or white).",
    )
    image_max_request_bytes: int = Field(
        default=1536 * _MIB,
        ge=_MIB,
        description=(
            "Memory budget of one image request, bytes: its decoded stacks (images, dark, "
            "white) plus its float32 output, checked from the headers before decoding."
        ),
    )
    image_max_output_values: int = Field(
        default=512_000_000,
        ge=1,
        description="Most output values pixels x channels x angles (or targets) per request.",
    )
    image_max_pages: int = Field(
        default=2048,
        ge=1,
        description="Most pages (previews included) one uploaded TIFF may chain.",
    )
    image_request_timeout_s: float = Field(
        default=300.0,
        gt=0.0,
        description=(
            "Time budget of one image request's work (decoding, estimating; rendering a tile, "
            "pixel or IIIF image), seconds; past it the work is abandoned with a 413 problem."
        ),
    )
    image_max_concurrent: int = Field(
        default=2,
        ge=1,
        description=(
            "Image requests (uploads of stacks; tiles, pixels and IIIF images of objects) "
            "processed at once per worker; others wait their turn (at most "
            "image_queue_timeout_s)."
        ),
    )
    image_queue_timeout_s: float = Field(
        default=60.0,
        gt=0.0,
        le=3600,
        description=(
            "Longest wait of an image request for its slot, seconds; then 503 with Retry-After."
        ),
    )
    image_tile_pixels: int = Field(
        default=DEFAULT_TILE_PIXELS,
        ge=1024,
        description="Pixels processed per tile (bounds temporary memory per request).",
    )

    # -- caches -------------------------------------------------------------------------
    estimator_cache_size: int = Field(
        default=64,
        ge=1,
        description="Most trained estimators kept in memory for the estimation hot path.",
    )
    estimator_cache_bytes: int = Field(
        default=512 * _MIB,
        ge=_MIB,
        description="Most bytes of estimator arrays kept in memory.",
    )

    object_cache_size: int = Field(
        default=32,
        ge=1,
        description="Most objects kept open (their rows, opened arrays and light operators).",
    )
    object_max_region_pixels: int = Field(
        default=16_777_216,
        ge=65_536,
        description="Most pixels of one IIIF image answer (its size, width x height).",
    )
    object_max_region_side: int = Field(
        default=16_384,
        ge=256,
        le=65_535,  # JPEG's largest side
        description="Most pixels of each side of one IIIF image answer (maxWidth, maxHeight).",
    )

    @field_validator("api_keys", mode="before")
    @classmethod
    def _split_keys(cls, value: object) -> object:
        """Accept ``"k1,k2"`` (and a JSON list) as well as a list of keys."""
        if isinstance(value, str):
            text = value.strip()
            if text.startswith("["):
                return json.loads(text)
            return [key.strip() for key in text.split(",") if key.strip()]
        return value

    @field_validator("api_keys")
    @classmethod
    def _keys_not_blank(cls, keys: list[SecretStr]) -> list[SecretStr]:
        """Refuse empty keys: an empty bearer token must never authenticate."""
        for key in keys:
            if not key.get_secret_value().strip():
                raise ValueError("API keys must not be empty")
        return keys

    def store_location(self) -> str:
        """The store to open: ``database_url``, else ``store_url``, else ``data_dir``."""
        if self.database_url is not None:
            return self.database_url.get_secret_value()
        return self.store_url or str(self.data_dir)

    def store_options(self) -> dict[str, object]:
        """Options of `service.storage.open_store` for the chosen store (pool sizing)."""
        if self.database_url is None:
            return {}
        return {
            "pool_min_size": self.database_pool_min_size,
            "pool_max_size": self.database_pool_max_size,
            "pool_timeout_s": self.database_pool_timeout_s,
            "connect_timeout_s": self.database_connect_timeout_s,
            "startup_timeout_s": self.database_startup_timeout_s,
        }

    @property
    def chunk_location(self) -> str:
        """The chunk root of stored objects (``objects_location`` or DATA_DIR/objects)."""
        return self.objects_location or str(self.data_dir / "objects")

    @property
    def auth_enabled(self) -> bool:
        """Whether API keys are configured (writes then need a key)."""
        return bool(self.api_keys)
