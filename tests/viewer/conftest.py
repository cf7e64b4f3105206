"""Fixtures of the browser tests: the real server, Debian's Chromium driven by Playwright.

The server is the real ``python -m service`` on a loopback port (`ServerProcess`), with
its own temporary data directory. Chromium is Debian's ``/usr/bin/chromium`` (installed by
``scripts/setup-chromium``, which ``scripts/test`` runs); Playwright's own browser download
is never used. Every request a page makes to anywhere but the server is aborted and
recorded, and a test fails if a page tried one (the viewer and ``/docs`` are local only)
or raised a JavaScript error.

Screenshots go to ``screenshots/`` in the project's folder (git-ignored), or to
``$BRDF_SCREENSHOTS``; the run prints where.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import pytest

from harness.process import ServerProcess
from service.viewer import default_vendor_dir, vendor_missing

CHROMIUM = Path("/usr/bin/chromium")

#: The flags this machine needs (its closed network refuses Chromium's own connections).
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]

VIEWPORT = {"width": 1400, "height": 1000}

PROJECT_ROOT = Path(__file__).resolve().parents[2]


def _skip_reason() -> str | None:
    missing = vendor_missing(default_vendor_dir())
    if missing:
        return (
            f"VIEWER BROWSER TESTS SKIPPED: the viewer's npm libraries ({', '.join(missing)}) "
            "are not installed; install Node.js with npm and run scripts/setup-viewer"
        )
    if not CHROMIUM.exists():
        return (
            "VIEWER BROWSER TESTS SKIPPED: /usr/bin/chromium is missing; run "
            "scripts/setup-chromium (as root, with Debian's registry)"
        )
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "VIEWER BROWSER TESTS SKIPPED: the playwright package is missing (scripts/setup)"
    return None


#: Lines the browser tests report at the end of the run (figures, where screenshots are).
REPORT: list[str] = []


def pytest_terminal_summary(terminalreporter: Any) -> None:
    """Show the browser tests' figures and the screenshot folder after the run."""
    if REPORT:
        terminalreporter.section("viewer (browser tests)")
        for line in REPORT:
            terminalreporter.write_line(line)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Skip the browser tests, loudly, where Chromium or the npm libraries are missing."""
    reason = _skip_reason()
    if reason is None:
        return
    marker = pytest.mark.skip(reason=reason)
    here = Path(__file__).parent
    for item in items:
        if here in Path(str(item.fspath)).parents:
            item.add_marker(marker)


@pytest.fixture(scope="session")
def screenshot_dir() -> Path:
    """The folder the screenshots of this run go to (emptied first)."""
    folder = Path(os.environ.get("BRDF_SCREENSHOTS") or PROJECT_ROOT / "screenshots")
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob("*.png"):
        old.unlink()
    REPORT.append(f"screenshots of each page: {folder}")
    return folder


@pytest.fixture(scope="session")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    """The real service on a loopback port, on a fresh data directory."""
    data = tmp_path_factory.mktemp("viewer-data")
    with (
        (data / "server.log").open("w+b") as log,
        ServerProcess(data, log=log, log_level="warning", ready_timeout_s=120.0) as process,
    ):
        yield process


@pytest.fixture(scope="session")
def api(server: ServerProcess) -> Iterator[httpx.Client]:
    """An HTTP client of the server's API."""
    with httpx.Client(base_url=server.url, timeout=60.0) as client:
        yield client


@dataclass
class PageLog:
    """What a page did that a test must see: requests blocked, errors (JS, missing files)."""

    blocked: list[str] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)

    def check(self) -> None:
        """Fail on a request that left the server's origin or on a JavaScript error."""
        assert not self.blocked, f"the page tried to load from elsewhere: {self.blocked}"
        assert not self.errors, f"JavaScript errors on the page: {self.errors}"


@pytest.fixture(scope="session")
def browser_context(server: ServerProcess) -> Iterator[Any]:
    """A Chromium context with a fresh profile; the network beyond the server is blocked."""
    from playwright.sync_api import sync_playwright

    profile = tempfile.mkdtemp(prefix="brdf-chromium-")
    try:
        with sync_playwright() as playwright:
            context = playwright.chromium.launch_persistent_context(
                profile,
                executable_path=str(CHROMIUM),
                headless=True,
                args=CHROMIUM_ARGS,
                viewport=VIEWPORT,
                device_scale_factor=1,
            )
            yield context
            context.close()
    finally:
        shutil.rmtree(profile, ignore_errors=True)


@pytest.fixture
def page(browser_context: Any, server: ServerProcess) -> Iterator[tuple[Any, PageLog]]:
    """A new tab whose requests beyond the server are aborted and recorded."""
    log = PageLog()
    tab = browser_context.new_page()
    origin = server.url

    def only_the_server(route: Any) -> None:
        url = route.request.url
        if url.startswith(origin + "/") or url.startswith(("data:", "blob:")):
            route.continue_()
        else:
            log.blocked.append(url)
            route.abort()

    tab.route("**/*", only_the_server)
    tab.on("pageerror", lambda error: log.errors.append(str(error)))

    def asset_failed(response: Any) -> None:
        # an API answer may be an error the page shows; a page's own file may not
        path = response.url.removeprefix(origin)
        if response.status >= 400 and not path.startswith("/v1/"):
            log.errors.append(f"{response.status} for {response.url}")

    tab.on("response", asset_failed)
    yield tab, log
    tab.close()
