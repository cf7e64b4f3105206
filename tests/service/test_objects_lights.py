"""The light of a rendering given as the hemisphere shorthand (DESIGN 5 in the issue 18
contract): ``azimuth_deg`` (from +x towards +y) and ``elevation_deg`` (above z = 0) make a
directional light of intensity 1; a half-given or mixed shorthand is a 400."""

from __future__ import annotations

import math

import pytest
from numpy.testing import assert_allclose

from service.errors import BadRequest
from service.objects.lights import parse_light
from service.settings import Settings

SETTINGS = Settings()


@pytest.mark.parametrize(("azimuth", "elevation"), [(0, 90), (90, 30), (-135, 10), (200, 47)])
def test_azimuth_and_elevation_make_a_directional_light(azimuth, elevation):
    light = parse_light(
        None, {"azimuth_deg": str(azimuth), "elevation_deg": str(elevation)}, None, SETTINGS
    )
    body = light.spec["directional"]
    a, e = math.radians(azimuth), math.radians(elevation)
    expected = [math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)]
    assert_allclose(body["direction"], expected, atol=1e-12)
    assert body["intensity"] == 1.0


def test_an_elevation_alone_is_a_400():
    with pytest.raises(BadRequest, match="azimuth_deg and elevation_deg"):
        parse_light(None, {"elevation_deg": "30"}, None, SETTINGS)


def test_the_shorthand_does_not_mix_with_an_in_plane_form():
    with pytest.raises(BadRequest, match="do not name one form"):
        parse_light(None, {"azimuth_deg": "10", "elevation_deg": "30", "theta_deg": "5"},
                    None, SETTINGS)  # fmt: skip
