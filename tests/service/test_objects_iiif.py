"""HTTP tests of the IIIF Image API 3.0 of objects against the specification's rules.

One synthetic object (real TIFF/PNG files, `tests.service._images_synthetic`) is uploaded
once per module; info.json and region/size/rotation/quality/format requests are checked
against the rules of https://iiif.io/api/image/3.0/ and against the relit values computed
in process from the flat-fielded stack.

The tests whose fixtures start with ``kind_`` (what a rig's kind can change: the default
view's relit values and exposure, the pyramid's levels, views under a light of that kind
and under the rig's own illuminations) run on the in-plane object and on its hemisphere
twin; the region, size, rotation, quality and format parsing is one code for both.
"""

from __future__ import annotations

import base64
import io
import json

import imagecodecs
import numpy as np
import pytest
import tifffile

from tests.service.test_objects_api import (
    FIRST,
    HEIGHT,
    WIDTH,
    _flat_fielded,
    _h_new,
    _halve,
    _open,
    _relit,
    _upload,
    make_scene,
    train_estimator,
)

MAX_AREA = 100_000
#: 8-bit samples may differ by one step from the in-process rounding.
#: One count of 8-bit rounding, and one of auto exposure's float32 reference.
QUANTUM = 2


@pytest.fixture(scope="module")
def scene():
    return make_scene()


@pytest.fixture(scope="module")
def estimator(scene):
    return train_estimator(scene)


@pytest.fixture(scope="module")
def served(tmp_path_factory, scene, estimator):
    client = _open(
        {"data_dir": tmp_path_factory.mktemp("iiif")},
        scene,
        estimator,
        object_max_region_pixels=MAX_AREA,
    )
    object_id = _upload(client, scene).json()["id"]
    yield client, object_id
    client.__exit__(None, None, None)


@pytest.fixture(scope="module")
def kind_scene(request):
    """The in-plane object, then its hemisphere twin (parametrised by the conftest)."""
    if request.param == "plane":
        return request.getfixturevalue("scene")
    return make_scene(hemisphere=True)


@pytest.fixture(scope="module")
def kind_estimator(request, kind_scene):
    if not kind_scene.hemisphere:
        return request.getfixturevalue("estimator")
    return train_estimator(kind_scene)


@pytest.fixture(scope="module")
def kind_served(request, tmp_path_factory, kind_scene, kind_estimator):
    """`served`, or the hemisphere twin served the same way."""
    if not kind_scene.hemisphere:
        yield request.getfixturevalue("served")
        return
    client = _open(
        {"data_dir": tmp_path_factory.mktemp("iiif-dome")},
        kind_scene,
        kind_estimator,
        object_max_region_pixels=MAX_AREA,
    )
    object_id = _upload(client, kind_scene).json()["id"]
    yield client, object_id
    client.__exit__(None, None, None)


def _first_light(scene):
    """The rig's first illumination, the default view's light."""
    return FIRST if not scene.hemisphere else scene.lights[0]


def _white_under(scene, spec) -> float:
    """A perfect diffuser's relit value under ``spec``: h_new f_white, with f_white = 1 on
    a grid and max(0, w_z) on a dome (`models.system.white_response`)."""
    h = _h_new(scene, spec)
    return float(h @ np.maximum(scene.domain.vectors[:, 2], 0.0) if scene.hemisphere else h.sum())


def _default_view(scene, estimator):
    """The full-resolution relit image under the rig's first light, as the default view
    shows it: at the capture's own exposure, the white target (a perfect diffuser under
    the light; the object has white frames) at full scale."""
    light = _first_light(scene)
    values = _relit(scene, estimator, _flat_fielded(scene), light)
    return np.clip(np.rint(values / _white_under(scene, light) * 255), 0, 255)


@pytest.fixture(scope="module")
def relit8(scene, estimator):
    return _default_view(scene, estimator)


@pytest.fixture(scope="module")
def kind_relit8(request, kind_scene, kind_estimator):
    if not kind_scene.hemisphere:
        return request.getfixturevalue("relit8")
    return _default_view(kind_scene, kind_estimator)


def _get(served, path, **kwargs):
    client, object_id = served
    return client.get(f"/v1/objects/{object_id}/iiif/default/{path}", **kwargs)


def _image(served, path):
    response = _get(served, path)
    assert response.status_code == 200, response.text
    if path.endswith(".png"):
        return imagecodecs.png_decode(response.content).astype(float)
    if path.endswith(".jpg"):
        return imagecodecs.jpeg8_decode(response.content).astype(float)
    return tifffile.imread(io.BytesIO(response.content))


def _bad(served, path, *fragments):
    response = _get(served, path)
    assert response.status_code == 400, response.text
    assert response.headers["content-type"].startswith("application/problem+json")
    for fragment in fragments:
        assert fragment in response.json()["detail"]


class TestInfo:
    def test_info_json_follows_the_spec(self, served):
        response = _get(served, "info.json")
        assert response.status_code == 200
        assert response.headers["content-type"].startswith("application/json")
        assert response.headers["access-control-allow-origin"] == "*"
        info = response.json()
        assert info["@context"] == "http://iiif.io/api/image/3/context.json"
        assert info["type"] == "ImageService3"
        assert info["protocol"] == "http://iiif.io/api/image"
        assert info["profile"] == "level2"
        assert (info["width"], info["height"]) == (WIDTH, HEIGHT)
        assert info["id"] == str(response.url).removesuffix("/info.json")
        assert info["id"].startswith("http")
        (tiles,) = info["tiles"]
        assert (tiles["width"], tiles["height"]) == (256, 256)
        assert tiles["scaleFactors"] == [2**k for k in range(10)]
        assert {"width": WIDTH, "height": HEIGHT} in info["sizes"]
        assert info["maxArea"] == MAX_AREA
        assert "tif" in info["extraFormats"]

    def test_json_ld_on_request_and_base_uri_redirects(self, served):
        response = _get(served, "info.json", headers={"Accept": "application/ld+json"})
        assert response.headers["content-type"].startswith("application/ld+json")
        assert (
            'profile="http://iiif.io/api/image/3/context.json"' in response.headers["content-type"]
        )
        client, object_id = served
        base = client.get(f"/v1/objects/{object_id}/iiif/default", follow_redirects=False)
        assert base.status_code == 303
        assert base.headers["location"].endswith(f"/{object_id}/iiif/default/info.json")

    def test_unknown_object_and_bad_view(self, served):
        client, object_id = served
        assert client.get(f"/v1/objects/{'0' * 64}/iiif/default/info.json").status_code == 404
        # a segment that is no view names no image service: 404, as for an unknown identifier
        response = client.get(f"/v1/objects/{object_id}/iiif/%21%21/info.json")
        assert response.status_code == 404
        assert response.headers["content-type"].startswith("application/problem+json")
        assert "image service" in response.json()["detail"]


class TestRegions:
    def test_full_max(self, kind_served, kind_relit8):
        image = _image(kind_served, "full/max/0/default.png")
        assert image.shape == (HEIGHT, WIDTH)
        assert np.abs(image - kind_relit8).max() <= QUANTUM

    def test_square_is_the_central_square(self, served, relit8):
        image = _image(served, "square/max/0/default.png")
        side = min(WIDTH, HEIGHT)
        x0 = (WIDTH - side) // 2
        assert image.shape == (side, side)
        assert np.abs(image - relit8[:, x0 : x0 + side]).max() <= QUANTUM

    def test_pixels_and_cropping_at_the_edge(self, served, relit8):
        image = _image(served, "10,20,30,40/max/0/default.png")
        assert np.abs(image - relit8[20:60, 10:40]).max() <= QUANTUM
        edge = _image(served, "280,250,100,100/max/0/default.png")
        assert edge.shape == (HEIGHT - 250, WIDTH - 280)
        assert np.abs(edge - relit8[250:, 280:]).max() <= QUANTUM

    def test_percent(self, served, relit8):
        image = _image(served, "pct:50,50,50,50/max/0/default.png")
        assert image.shape == (HEIGHT // 2, WIDTH // 2)
        assert np.abs(image - relit8[HEIGHT // 2 :, WIDTH // 2 :]).max() <= QUANTUM

    @pytest.mark.parametrize(
        "region",
        [
            "1,2,3",
            "0,0,0,10",
            "0,0,10,0",
            "300,0,10,10",
            "0,260,5,5",
            "pct:1,2,3",
            "all",
            "-1,0,5,5",
        ],
    )
    def test_bad_regions_are_400(self, served, region):
        _bad(served, f"{region}/max/0/default.png", "region")


class TestSizes:
    def test_w_comma_reads_the_next_level_exactly(self, kind_served, kind_scene, kind_estimator):
        scene, estimator = kind_scene, kind_estimator
        image = _image(kind_served, "full/150,/0/default.tif")
        half = _relit(scene, estimator, _halve(_flat_fielded(scene)), _first_light(scene))
        assert image.shape == (HEIGHT // 2, WIDTH // 2)
        np.testing.assert_allclose(image, half, rtol=1e-5, atol=1e-5 * half.max())

    @pytest.mark.parametrize(
        ("size", "shape"),
        [
            (",65", (65, 75)),
            ("pct:50", (130, 150)),
            ("!100,100", (87, 100)),
            ("100,50", (50, 100)),
            ("^320,", (277, 320)),
            ("^pct:110", (286, 330)),
            ("^!320,320", (277, 320)),
            ("!600,600", (HEIGHT, WIDTH)),  # best fit, but never larger than the region
        ],
    )
    def test_sizes(self, served, size, shape):
        assert _image(served, f"full/{size}/0/default.png").shape == shape

    def test_max_and_caret_max_against_max_area(self, served):
        assert _image(served, "0,0,16,16/max/0/default.png").shape == (16, 16)
        up = _image(served, "0,0,16,16/^max/0/default.png")
        assert up.shape == (316, 316) and up.size <= MAX_AREA

    @pytest.mark.parametrize(
        ("size", "fragment"),
        [
            ("600,", "^"),
            ("pct:150", "^"),
            ("301,260", "^"),
            ("0,", "zero"),
            ("pct:0", "> 0"),
            (",", "not"),
            ("big", "not"),
            ("^1000,1000", "maxArea"),
        ],
    )
    def test_bad_sizes_are_400(self, served, size, fragment):
        _bad(served, f"full/{size}/0/default.png", fragment)


class TestNonSquareRegionsAndBoxes:
    """Width and height are never swapped or scaled by each other: the image is 300 x 260,
    so every case here tells them apart (the other tests' regions and boxes are square)."""

    def test_percent_region_of_a_non_square_image(self, served, relit8):
        image = _image(served, "pct:0,0,50,25/max/0/default.png")
        height, width = round(0.25 * HEIGHT), WIDTH // 2  # 65 rows, 150 columns
        assert image.shape == (height, width)
        assert np.abs(image - relit8[:height, :width]).max() <= QUANTUM

    @pytest.mark.parametrize(
        ("size", "shape"),
        [
            ("!100,200", (round(100 * HEIGHT / WIDTH), 100)),  # the width limits: (87, 100)
            ("!200,100", (100, round(100 * WIDTH / HEIGHT))),  # the height limits: (100, 115)
        ],
    )
    def test_best_fit_box_that_is_not_square(self, served, size, shape):
        assert _image(served, f"full/{size}/0/default.png").shape == shape


class TestRotationQualityFormat:
    def test_rotation_and_mirroring(self, served, relit8):
        crop = relit8[0:40, 0:30]
        assert (
            np.abs(_image(served, "0,0,30,40/max/90/default.png") - np.rot90(crop, -1)).max() <= 1
        )
        assert np.abs(_image(served, "0,0,30,40/max/180/default.png") - crop[::-1, ::-1]).max() <= 1
        assert np.abs(_image(served, "0,0,30,40/max/!0/default.png") - crop[:, ::-1]).max() <= 1

    def test_qualities_and_formats(self, served, relit8):
        gray = _image(served, "0,0,30,40/max/0/gray.png")
        assert np.abs(gray - relit8[0:40, 0:30]).max() <= QUANTUM
        bitonal = _image(served, "0,0,30,40/max/0/bitonal.png")
        assert set(np.unique(bitonal)) <= {0.0, 255.0}
        jpeg = _image(served, "0,0,64,64/max/0/color.jpg")
        assert jpeg.shape == (64, 64)
        assert np.abs(jpeg - relit8[0:64, 0:64]).mean() < 3  # lossy, but the same picture

    @pytest.mark.parametrize(
        ("path", "fragment"),
        [
            ("full/max/45/default.png", "90"),
            ("full/max/400/default.png", "360"),
            ("full/max/x/default.png", "rotation"),
            ("full/max/0/sepia.png", "quality"),
            ("full/max/0/default.gif", "format"),
        ],
    )
    def test_bad_rotation_quality_format_are_400(self, served, path, fragment):
        _bad(served, path, fragment)

    def test_etag_304_and_cors(self, served):
        first = _get(served, "0,0,256,256/256,/0/default.png")
        assert first.headers["access-control-allow-origin"] == "*"
        again = _get(
            served,
            "0,0,256,256/256,/0/default.png",
            headers={"If-None-Match": first.headers["etag"]},
        )
        assert again.status_code == 304


class TestViews:
    def test_a_view_encodes_light_and_scale(self, kind_served, kind_scene, kind_estimator):
        client, object_id = kind_served
        scene, estimator = kind_scene, kind_estimator
        light = {"distant": {"theta_deg": 20}}
        if scene.hemisphere:
            light = {"directional": {"direction": [0.3, -0.2, 0.87**0.5]}}
        view = base64.urlsafe_b64encode(json.dumps({"light": light, "scale": 0.01}).encode())
        segment = view.decode().rstrip("=")
        response = client.get(f"/v1/objects/{object_id}/iiif/{segment}/0,0,32,32/max/0/default.png")
        assert response.status_code == 200, response.text
        expected = _relit(scene, estimator, _flat_fielded(scene)[:32, :32], light)
        image = imagecodecs.png_decode(response.content).astype(float)
        assert np.abs(image - np.clip(np.rint(expected * 0.01), 0, 255)).max() <= QUANTUM

    def test_illumination_views_differ(self, kind_served):
        client, object_id = kind_served
        base = f"/v1/objects/{object_id}/iiif"
        default = client.get(f"{base}/default/full/max/0/default.png")
        first = client.get(f"{base}/illumination-0/full/max/0/default.png")
        other = client.get(f"{base}/illumination-4/full/max/0/default.png")
        assert default.content == first.content != other.content
        assert client.get(f"{base}/illumination-9/info.json").status_code == 422
