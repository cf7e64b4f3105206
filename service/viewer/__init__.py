"""The browser viewer at ``/viewer/``: our own static pages and the npm libraries they use.

Offers:

- `VENDOR_FILES`: the third-party libraries the pages load, each served under
  ``/viewer/vendor/<name>/`` from its folder in ``node_modules`` (installed by
  ``scripts/setup-viewer`` with ``npm ci`` from the committed ``package-lock.json``;
  never committed, never from a CDN).
- `default_vendor_dir()`: the ``node_modules`` folder of the source tree.
- `vendor_missing(vendor_dir)`: the libraries that are not installed there.
- `ViewerApp`: the ASGI application mounted at ``/viewer`` by `service.app.create_app`.
- `NOT_INSTALLED`: the one line the viewer answers with while a library is missing.

The pages are plain ES modules (no bundler) in ``static/``; they talk to the public HTTP
API only (``../v1/...`` relative to the page, so a proxy prefix keeps working). Every
HTML page carries a Content-Security-Policy that allows this origin only, so a page that
tried to load anything from elsewhere would fail in the browser tests.
"""

from __future__ import annotations

from pathlib import Path

from starlette.responses import PlainTextResponse, Response
from starlette.staticfiles import StaticFiles
from starlette.types import Message, Receive, Scope, Send

__all__ = ["NOT_INSTALLED", "VENDOR_FILES", "ViewerApp", "default_vendor_dir", "vendor_missing"]

STATIC_DIR = Path(__file__).parent / "static"

#: name -> (folder inside node_modules that is served, a file that must exist in it).
VENDOR_FILES: dict[str, tuple[str, str]] = {
    "openseadragon": ("openseadragon/build/openseadragon", "openseadragon.min.js"),
    "uplot": ("uplot/dist", "uPlot.esm.js"),
}

NOT_INSTALLED = (
    "The viewer's JavaScript libraries are not installed: install Node.js with npm, run "
    "scripts/setup-viewer (npm ci) in the project's folder, then reload this page."
)

#: Only this origin: no CDN, no inline script. Inline styles are allowed because uPlot and
#: OpenSeadragon set element styles; images may be blobs and data URLs (saved views).
CONTENT_SECURITY_POLICY = (
    "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data: blob:; connect-src 'self'; object-src 'none'; base-uri 'self'; "
    "frame-ancestors 'self'"
)


def default_vendor_dir() -> Path:
    """The ``node_modules`` folder beside ``pyproject.toml`` in the source tree."""
    return Path(__file__).resolve().parents[2] / "node_modules"


def vendor_missing(vendor_dir: Path) -> list[str]:
    """Names of the libraries of `VENDOR_FILES` not installed under ``vendor_dir``."""
    return [
        name
        for name, (folder, probe) in VENDOR_FILES.items()
        if not (vendor_dir / folder / probe).is_file()
    ]


class ViewerApp:
    """ASGI app serving ``/viewer/``: the pages, and ``vendor/<name>/`` from node_modules.

    Parameters
    ----------
    vendor_dir : Path
        The ``node_modules`` folder. It is looked at on every request, so running
        ``scripts/setup-viewer`` while the server runs enables the viewer on reload.
    """

    def __init__(self, vendor_dir: Path) -> None:
        self.vendor_dir = vendor_dir
        self._pages = StaticFiles(directory=STATIC_DIR, html=True)
        self._vendor = {
            name: StaticFiles(directory=vendor_dir / folder, check_dir=False)
            for name, (folder, _) in VENDOR_FILES.items()
        }

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        """Serve one request (``scope["root_path"]`` ends with the mount point)."""
        root = scope.get("root_path", "")
        full = scope["path"]
        path = full[len(root) :] if full.startswith(root) else full
        parts = path.lstrip("/").split("/", 2)
        missing = vendor_missing(self.vendor_dir)
        if parts[0] == "vendor" and len(parts) >= 2 and parts[1] in self._vendor:
            if parts[1] in missing:
                await _not_installed()(scope, receive, send)
                return
            inner = dict(scope, root_path=f"{root}/vendor/{parts[1]}")
            await self._vendor[parts[1]](inner, receive, _with_headers(send, html=False))
            return
        if missing and (path.endswith(".html") or path.endswith("/") or path == ""):
            await _not_installed()(scope, receive, send)
            return
        await self._pages(scope, receive, _with_headers(send, html=path.endswith((".html", "/"))))


def _not_installed() -> Response:
    return PlainTextResponse(NOT_INSTALLED + "\n", status_code=503)


def _with_headers(send: Send, *, html: bool) -> Send:
    """Add the viewer's response headers: revalidate with the ETag; CSP on pages."""

    async def wrapped(message: Message) -> None:
        if message["type"] == "http.response.start":
            headers = list(message.get("headers", []))
            names = {name.lower() for name, _ in headers}
            headers.append((b"cache-control", b"no-cache"))
            headers.append((b"x-content-type-options", b"nosniff"))
            content_type = dict(headers).get(b"content-type", b"")
            if html or content_type.startswith(b"text/html"):
                headers.append((b"content-security-policy", CONTENT_SECURITY_POLICY.encode()))
            if b"referrer-policy" not in names:
                headers.append((b"referrer-policy", b"same-origin"))
            message = dict(message, headers=headers)
        await send(message)

    return wrapped
