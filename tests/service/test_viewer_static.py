"""Serving the viewer (/viewer/), its npm libraries, and Swagger UI's local files (/docs).

These run without Node or a browser: the library folders are made in a temporary
node_modules with the files the viewer checks for, so the serving rules (which folder is
served, what happens when one is missing, headers, no path escapes) are tested on every
machine. The pages themselves run in Chromium in tests/viewer.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.docs import SWAGGER_ASSETS_DIR
from service.settings import Settings
from service.viewer import NOT_INSTALLED, STATIC_DIR, VENDOR_FILES
from tests.service.conftest import assert_problem


def _make_vendor(root: Path) -> Path:
    for folder, probe in VENDOR_FILES.values():
        (root / folder).mkdir(parents=True)
        (root / folder / probe).write_text("// library\n")
    (root / "uplot" / "dist" / "uPlot.min.css").write_text(".uplot {}\n")
    (root / "secret.txt").write_text("not served\n")
    return root


@pytest.fixture
def vendor(tmp_path: Path) -> Path:
    return _make_vendor(tmp_path / "node_modules")


def _client(tmp_path: Path, vendor_dir: Path) -> Iterator[TestClient]:
    settings = Settings(data_dir=tmp_path / "data", viewer_vendor_dir=vendor_dir)
    with TestClient(create_app(settings)) as client:
        yield client


@pytest.fixture
def client(tmp_path: Path, vendor: Path) -> Iterator[TestClient]:
    yield from _client(tmp_path, vendor)


class TestViewerPages:
    def test_index_with_policy_allowing_this_origin_only(self, client: TestClient) -> None:
        response = client.get("/viewer/")
        assert response.status_code == 200
        assert response.headers["content-type"].startswith("text/html")
        policy = response.headers["content-security-policy"]
        assert "default-src 'self'" in policy
        assert "script-src 'self';" in policy
        assert "Rigs, estimators and objects" in response.text

    def test_viewer_without_slash_redirects(self, client: TestClient) -> None:
        response = client.get("/viewer", follow_redirects=False)
        assert response.status_code in (307, 308)
        assert response.headers["location"].endswith("/viewer/")

    @pytest.mark.parametrize("page", sorted(p.name for p in STATIC_DIR.glob("*.html")))
    def test_every_page_loads_only_local_files(self, client: TestClient, page: str) -> None:
        response = client.get(f"/viewer/{page}")
        assert response.status_code == 200
        references = re.findall(r'(?:src|href)="([^"]+)"', response.text)
        assert references, page
        for reference in references:
            assert not re.match(r"^(https?:)?//", reference), f"{page} loads {reference}"
            if reference.startswith(("data:", "#")):
                continue
            target = client.get(f"/viewer/{reference}")
            assert target.status_code == 200, f"{page}: {reference} -> {target.status_code}"

    def test_javascript_modules_have_a_javascript_type(self, client: TestClient) -> None:
        response = client.get("/viewer/js/api.js")
        assert response.status_code == 200
        assert "javascript" in response.headers["content-type"]
        assert response.headers["cache-control"] == "no-cache"
        assert response.headers["etag"]
        again = client.get("/viewer/js/api.js", headers={"if-none-match": response.headers["etag"]})
        assert again.status_code == 304

    def test_unknown_page_is_a_problem(self, client: TestClient) -> None:
        assert_problem(client.get("/viewer/nothing.html"), 404, "/viewer/nothing.html")


class TestVendorFiles:
    def test_library_served_from_its_folder(self, client: TestClient) -> None:
        response = client.get("/viewer/vendor/uplot/uPlot.esm.js")
        assert response.status_code == 200
        assert response.text == "// library\n"
        css = client.get("/viewer/vendor/uplot/uPlot.min.css")
        assert css.status_code == 200
        assert css.headers["content-type"].startswith("text/css")

    @pytest.mark.parametrize(
        "path",
        [
            "/viewer/vendor/uplot/../../secret.txt",
            "/viewer/vendor/uplot/%2e%2e/%2e%2e/secret.txt",
            "/viewer/vendor/secret.txt",
            "/viewer/vendor/other/index.js",
        ],
    )
    def test_nothing_outside_the_library_folders(self, client: TestClient, path: str) -> None:
        response = client.get(path)
        assert response.status_code == 404
        assert "not served" not in response.text

    def test_missing_libraries_say_how_to_enable_them(self, tmp_path: Path) -> None:
        for client in _client(tmp_path, tmp_path / "absent"):
            for path in ("/viewer/", "/viewer/rig.html", "/viewer/vendor/uplot/uPlot.esm.js"):
                response = client.get(path)
                assert response.status_code == 503
                assert response.text.strip() == NOT_INSTALLED
                assert "scripts/setup-viewer" in response.text
            # the API runs as usual
            assert client.get("/v1/health").json() == {"status": "ok"}
            assert client.get("/docs").status_code == 200

    def test_library_installed_while_running_is_served_on_reload(self, tmp_path: Path) -> None:
        late = tmp_path / "late"
        for client in _client(tmp_path, late):
            assert client.get("/viewer/").status_code == 503
            _make_vendor(late)
            assert client.get("/viewer/").status_code == 200


class TestDocs:
    def test_page_loads_swagger_ui_from_this_server(self, client: TestClient) -> None:
        response = client.get("/docs")
        assert response.status_code == 200
        references = re.findall(r"""(?:src|href|url)\s*[=:]\s*['"]([^'"]+)['"]""", response.text)
        assert "/openapi.json" in references
        assets = [r for r in references if r != "/openapi.json"]
        assert assets
        assert all(r.startswith("/docs/assets/") for r in assets), references
        assert "cdn" not in response.text.lower()
        assert '"validatorUrl": null' in response.text
        for asset in assets:
            assert client.get(asset).status_code == 200, asset

    def test_assets_are_swagger_ui_files(self, client: TestClient) -> None:
        response = client.get("/docs/assets/swagger-ui-bundle.js")
        assert response.status_code == 200
        assert "javascript" in response.headers["content-type"]
        assert "SwaggerUIBundle" in response.text[:2000]
        assert len(response.content) == (SWAGGER_ASSETS_DIR / "swagger-ui-bundle.js").stat().st_size

    @pytest.mark.parametrize("name", ["nothing.js", "..%2Fmain.py", "__init__.py"])
    def test_other_names_are_not_found(self, client: TestClient, name: str) -> None:
        response = client.get(f"/docs/assets/{name}")
        assert response.status_code == 404

    def test_redoc_and_its_cdn_are_gone(self, client: TestClient) -> None:
        assert client.get("/redoc").status_code == 404
