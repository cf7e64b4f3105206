"""The IIIF image services under hostile and careful clients (issue 16, item 3).

One object (an 8-bit RGB capture, one illumination, an inverse estimator: relit under its
own light every pixel is what was captured) is served with small limits (maxArea 65,536,
maxWidth = maxHeight = 300) so that every size form meets them:

- ``max`` and ``^max`` are clamped to maxArea, maxWidth and maxHeight; other sizes over
  them are a 400; a region thinner than a pixel is a 400;
- parameters too large, too precise or not finite are a 400 problem, never a 500;
- a segment that is no view answers 404, as the Image API answers an unknown identifier;
- HEAD answers as GET without a body, OPTIONS as a CORS preflight (Authorization allowed);
- the default view shows the capture at its own exposure (scale 1), auto is asked for.

The tests marked ``both_rigs`` (what a rig's kind can change: the limits advertised, the
views, HEAD, the default view) run on the in-plane object and on its hemisphere twin
(`ONE_LIGHT_DOME`); the parsing of regions and sizes is the same code for both.
"""

from __future__ import annotations

import base64
import io
import json
import uuid

import imagecodecs
import numpy as np
import pytest
import tifffile

from service.errors import PROBLEM_MEDIA_TYPE
from tests.service._one_light import store_image
from tests.service.conftest import assert_problem, both_rigs

MAX_AREA, MAX_SIDE = 65_536, 300
HEIGHT, WIDTH = 120, 200
KEY = "iiif-test-key"


def _capture() -> np.ndarray:
    rng = np.random.default_rng(16)
    return rng.integers(0, 256, size=(HEIGHT, WIDTH, 3), dtype=np.uint8)


@pytest.fixture(scope="module")
def capture() -> np.ndarray:
    return _capture()


@pytest.fixture
def served(make_client, capture, rig_kind):
    with make_client(
        object_max_region_pixels=MAX_AREA,
        object_max_region_side=MAX_SIDE,
        raise_server_exceptions=False,
    ) as client:
        stored = store_image(client, capture, hemisphere=rig_kind.hemisphere)
        yield client, f"/v1/objects/{stored}/iiif"


def _view(body: dict) -> str:
    return base64.urlsafe_b64encode(json.dumps(body).encode()).decode().rstrip("=")


def _png(response) -> np.ndarray:
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == "image/png"
    return imagecodecs.png_decode(response.content)


class TestSizesKeepToTheLimits:
    @both_rigs
    def test_info_advertises_the_limits(self, served) -> None:
        client, base = served
        info = client.get(f"{base}/default/info.json").json()
        assert (info["maxArea"], info["maxWidth"], info["maxHeight"]) == (
            MAX_AREA,
            MAX_SIDE,
            MAX_SIDE,
        )
        for size in info["sizes"]:
            assert size["width"] <= MAX_SIDE and size["height"] <= MAX_SIDE
            assert size["width"] * size["height"] <= MAX_AREA

    @pytest.mark.parametrize(
        ("region", "size", "shape"),
        [
            ("full", "max", (HEIGHT, WIDTH)),  # never upscaled without ^
            ("full", "^max", (180, 300)),  # maxWidth binds: 1.5 x
            ("0,0,16,16", "^max", (256, 256)),  # maxArea binds: 16 x
            ("0,0,1,120", "^max", (300, 2)),  # maxHeight binds: 2.5 x
            ("0,0,200,1", "^max", (1, 300)),
            # leading zeros are digits like any other: the region is one pixel wide
            ("0,0," + "0" * 185 + "1,120", "^max", (300, 2)),
        ],
    )
    def test_max_and_caret_max_are_clamped(self, served, region, size, shape) -> None:
        client, base = served
        image = _png(client.get(f"{base}/default/{region}/{size}/0/default.png"))
        assert image.shape[:2] == shape
        assert image.shape[0] <= MAX_SIDE and image.shape[1] <= MAX_SIDE
        assert image.shape[0] * image.shape[1] <= MAX_AREA

    @pytest.mark.parametrize(
        ("region", "size", "fragment"),
        [
            # the 60,000,000 x 1 TIFF: a region far thinner than a pixel
            ("pct:0,0,0.00000031,100", "^max", "pixel"),
            ("pct:0,0,0." + "0" * 185 + "1,100", "^max", "pixel"),
            ("full", "^301,", "maxWidth"),
            ("full", "^,301", "maxHeight"),
            ("full", "^pct:200", "maxWidth"),
            ("full", "^!1000,1000", "maxWidth"),
            ("full", "^" + "9" * 98 + ",", "maxWidth"),
            ("0,0,16,16", "^256,257", "maxArea"),
        ],
    )
    def test_other_sizes_over_the_limits_are_400(self, served, region, size, fragment) -> None:
        client, base = served
        response = client.get(f"{base}/default/{region}/{size}/0/default.tif")
        assert_problem(response, 400, fragment)


class TestEveryParameterIsValidated:
    @pytest.mark.parametrize(
        "path",
        [
            "full/pct:1e308/0/default.png",
            "full/^pct:1e308/0/default.png",
            "full/pct:inf/0/default.png",
            "full/pct:nan/0/default.png",
            "full/^pct:" + "9" * 90 + "/0/default.png",
            "full/pct:0.5e3/0/default.png",
            "full/" + "9" * 99 + ",/0/default.png",
            "full/!0,5/0/default.png",
            "99999999999999999999,0,1,1/max/0/default.png",
            "pct:" + "9" * 150 + ",0,1,1/max/0/default.png",
            "pct:1e2,0,1,1/max/0/default.png",
            "1,2,3,4%0A/max/0/default.png",
            "full/max/1e308/default.png",
            "full/max/" + "9" * 30 + "/default.png",
        ],
    )
    def test_hostile_parameters_are_400(self, served, path) -> None:
        client, base = served
        response = client.get(f"{base}/default/{path}")
        assert response.status_code == 400, response.text
        assert response.headers["content-type"].startswith(PROBLEM_MEDIA_TYPE)

    def test_huge_box_without_caret_is_the_region(self, served) -> None:
        client, base = served
        big = "9" * 40
        assert _png(client.get(f"{base}/default/full/!{big},{big}/0/default.png")).shape[:2] == (
            HEIGHT,
            WIDTH,
        )

    @both_rigs
    @pytest.mark.parametrize(
        "text",
        [
            '{"angle_deg": NaN, "layer": "brdf"}',
            '{"scale": Infinity}',
            '{"scale": 1e999}',
            '{"scale": -1}',
            '{"scale": "bright"}',
            '{"scale": true}',
            '{"illumination": true}',
            '{"illumination": 1e3}',
            '{"light": {"distant": {"theta_deg": 1e999}}}',
            '{"layer": 5}',
            '{"angle_deg": 1e308, "layer": "brdf"}',
            '{"colour": 1}',
        ],
    )
    def test_bad_views_are_400_everywhere(self, served, text) -> None:
        client, base = served
        view = base64.urlsafe_b64encode(text.encode()).decode()
        for path in ("info.json", "full/max/0/default.png"):
            response = client.get(f"{base}/{view}/{path}")
            assert response.status_code == 400, (text, response.text)
            assert response.headers["content-type"].startswith(PROBLEM_MEDIA_TYPE)

    def test_a_random_identifier_is_404(self, served) -> None:
        client, base = served
        identifier = str(uuid.uuid1())
        for path in ("", "/info.json", "/full/max/0/default.jpg"):
            response = client.get(f"{base}/{identifier}{path}", follow_redirects=False)
            assert_problem(response, 404, "image service")


class TestHeadAndOptions:
    PATHS = ("default/info.json", "default/full/max/0/default.png", "TILE")

    def _url(self, base: str, path: str) -> str:
        return (
            base.removesuffix("/iiif") + "/tiles/8/0/0.png" if path == "TILE" else f"{base}/{path}"
        )

    @both_rigs
    @pytest.mark.parametrize("path", PATHS)
    def test_head_is_get_without_a_body(self, served, path) -> None:
        client, base = served
        url = self._url(base, path)
        got = client.get(url)
        head = client.head(url)
        assert (head.status_code, got.status_code) == (200, 200)
        assert head.content == b""
        for name in ("content-type", "content-length", "etag", "access-control-allow-origin"):
            assert head.headers.get(name) == got.headers.get(name), name
        assert int(head.headers["content-length"]) == len(got.content) > 0

    @pytest.mark.parametrize("path", PATHS)
    def test_options_is_a_cors_preflight(self, served, path) -> None:
        client, base = served
        response = client.options(
            self._url(base, path),
            headers={
                "Origin": "https://viewer.example",
                "Access-Control-Request-Method": "GET",
                "Access-Control-Request-Headers": "authorization, if-none-match",
            },
        )
        assert response.status_code == 204
        assert response.headers["access-control-allow-origin"] == "*"
        methods = {m.strip() for m in response.headers["access-control-allow-methods"].split(",")}
        assert {"GET", "HEAD"} <= methods
        allowed = {
            h.strip().lower() for h in response.headers["access-control-allow-headers"].split(",")
        }
        assert {"authorization", "if-none-match"} <= allowed
        assert int(response.headers["access-control-max-age"]) > 0

    def test_with_keys_the_preflight_needs_none_and_errors_are_readable(
        self, make_client, capture, rig_kind
    ) -> None:
        auth = {"Authorization": f"Bearer {KEY}"}
        with make_client(api_keys=[KEY], auth_reads=True) as client:
            stored = store_image(client, capture, auth, hemisphere=rig_kind.hemisphere)
            base = f"/v1/objects/{stored}/iiif/default"
            url = f"{base}/full/max/0/default.png"
            preflight = client.options(
                url,
                headers={
                    "Origin": "https://viewer.example",
                    "Access-Control-Request-Method": "GET",
                },
            )
            assert preflight.status_code == 204
            refused = client.get(url, headers={"Origin": "https://viewer.example"})
            assert_problem(refused, 401)
            assert refused.headers["access-control-allow-origin"] == "*"
            assert client.head(url).status_code == 401
            head = client.head(url, headers=auth)
            assert head.status_code == 200 and head.content == b""
            assert client.get(url, headers=auth).headers["access-control-allow-origin"] == "*"


@both_rigs
class TestTheDefaultViewIsTheCapture:
    def test_default_png_and_tif_are_the_captured_values(self, served, capture) -> None:
        client, base = served
        png = _png(client.get(f"{base}/default/full/max/0/default.png"))
        np.testing.assert_array_equal(png, capture)
        tif = client.get(f"{base}/default/full/max/0/default.tif")
        values = tifffile.imread(io.BytesIO(tif.content))
        # float32 storage of 8-bit values: exact
        np.testing.assert_array_equal(values, capture.astype(np.float32))
        jpeg = client.get(f"{base}/default/full/max/0/default.jpg")
        decoded = imagecodecs.jpeg8_decode(jpeg.content).astype(float)
        # lossy (and noise is JPEG's worst case), but at the same exposure
        np.testing.assert_allclose(decoded.mean(axis=(0, 1)), capture.mean(axis=(0, 1)), atol=2)

    def test_auto_and_factors_are_asked_for(self, served, capture) -> None:
        client, base = served
        same = _png(client.get(f"{base}/{_view({'scale': 1})}/full/max/0/default.png"))
        np.testing.assert_array_equal(same, capture)
        half = _png(client.get(f"{base}/{_view({'scale': 0.5})}/full/max/0/default.png"))
        # half of each 8-bit value, rounded (float32 products of exact halves)
        assert np.abs(half.astype(int) - capture.astype(int) / 2).max() <= 0.5
        auto = _png(client.get(f"{base}/{_view({'scale': 'auto'})}/full/max/0/default.png"))
        # auto maps the object's bright pixels (its white reference) to full scale
        assert not np.array_equal(auto, capture)
        assert client.get(f"{base}/{_view({'scale': 'auto'})}/info.json").status_code == 200
