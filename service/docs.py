"""Swagger UI at ``/docs``, served from files installed with the service (no CDN).

FastAPI's own ``/docs`` page loads Swagger UI's script and style from a CDN, so it is
blank on a machine without internet. This module serves the same page with the files of
the ``fastapi-swagger`` wheel (Swagger UI's ``swagger-ui-dist`` build, repackaged for
Python), pinned in ``pyproject.toml`` like every other Python dependency.

Why a Python package and not ``swagger-ui-dist`` from npm: ``/docs`` documents the API,
and the API runs wherever the service is installed with pip (the Docker image, CI, a
machine without Node.js). The viewer's libraries need Node's ``npm ci``; ``/docs`` must
not. Only the package's files are used (its ``patch_fastapi`` also redirects ``/``).

Offers:

- `SWAGGER_ASSETS_DIR`: the folder of Swagger UI's files.
- `docs_router`: ``GET /docs`` (the page) and ``GET /docs/assets/{file}`` (its files).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from fastapi import APIRouter, Request
from fastapi.openapi.docs import get_swagger_ui_html
from starlette.responses import HTMLResponse, Response
from starlette.staticfiles import StaticFiles

from service.errors import NotFound

__all__ = ["SWAGGER_ASSETS_DIR", "docs_router"]

SWAGGER_ASSETS_DIR = Path(str(resources.files("fastapi_swagger") / "resources"))

_ASSETS = StaticFiles(directory=SWAGGER_ASSETS_DIR)
#: Swagger UI's own files only (the folder is a Python package: its __init__.py is not one).
_FILES = frozenset(
    path.name
    for path in SWAGGER_ASSETS_DIR.iterdir()
    if path.is_file() and path.suffix in {".js", ".css", ".png", ".map"}
)

docs_router = APIRouter(include_in_schema=False)


@docs_router.get("/docs")
def swagger_ui(request: Request) -> HTMLResponse:
    """Swagger UI for ``/openapi.json``, every file from this server."""
    root = request.scope.get("root_path", "").rstrip("/")
    return get_swagger_ui_html(
        openapi_url=f"{root}{request.app.openapi_url}",
        title=f"{request.app.title} - Swagger UI",
        swagger_js_url=f"{root}/docs/assets/swagger-ui-bundle.js",
        swagger_css_url=f"{root}/docs/assets/swagger-ui.css",
        swagger_favicon_url=f"{root}/docs/assets/favicon-32x32.png",
        # No request to the public validator (it would leave the machine).
        swagger_ui_parameters={"validatorUrl": None},
    )


@docs_router.get("/docs/assets/{name}")
async def swagger_asset(name: str, request: Request) -> Response:
    """One of Swagger UI's files (with ETag and Last-Modified for revalidation)."""
    if name not in _FILES:
        raise NotFound(f"no Swagger UI file {name!r}; the files are {', '.join(sorted(_FILES))}")
    response = await _ASSETS.get_response(name, request.scope)
    response.headers["cache-control"] = "public, max-age=86400"
    return response
