"""Readers of RTI files (service.rti.formats) against files written here from the formats.

Each file is built byte by byte from its public description (PTM 1.2: text header, scan
lines from the bottom, coefficients (byte - bias) scale of (u^2, v^2, uv, u, v, 1);
RTIViewer HSH: '#' comments, type 3, W H 3, terms, float32 scales and biases, bytes per
pixel per colour, coefficient byte / 255 scale + bias; relight's zip), and the expected
value at a light is computed here with the format's formula.
"""

from __future__ import annotations

import io
import json
import math
import zipfile

import imagecodecs
import numpy as np
import pytest
from numpy.testing import assert_allclose

from service.errors import Unprocessable
from service.rti.formats import read_rti_file

H, W = 5, 7
LIGHTS = np.array([[0.0, 0.0, 1.0], [0.5, -0.3, math.sqrt(1 - 0.34)], [-0.7, 0.2, 0.685]])
#: float32 planes against float64 formulas.
RTOL = 1e-5


def _unit(light):
    return np.asarray(light) / np.linalg.norm(light)


def _ptm_file(fmt: str, raw: np.ndarray, scale, bias) -> bytes:
    header = (
        f"PTM_1.2\n{fmt}\n{W}\n{H}\n"
        + " ".join(f"{s:g}" for s in scale)
        + "\n"
        + " ".join(str(b) for b in bias)
        + "\n"
    )
    return header.encode() + raw.astype(np.uint8).tobytes()


def _ptm_value(a, light):
    u, v = light[0], light[1]
    return a[0] * u * u + a[1] * v * v + a[2] * u * v + a[3] * u + a[4] * v + a[5]


class TestPTM:
    scale = (0.8, 0.9, 1.1, 1.5, 1.4, 1.0)
    bias = (120, 130, 128, 110, 125, 0)

    def test_rgb(self) -> None:
        rng = np.random.default_rng(1)
        raw = rng.integers(0, 256, (3, H, W, 6))  # colour, file row (bottom first), x, coeff
        image = read_rti_file(_ptm_file("PTM_FORMAT_RGB", raw, self.scale, self.bias))
        assert (image.type, image.colorspace, image.planes.shape) == ("ptm", "rgb", (H, W, 18))
        rendered = image.render(LIGHTS)
        for t, light in enumerate(LIGHTS):
            for k in range(3):
                a = (raw[k].astype(float) - self.bias) * self.scale  # (H, W, 6)
                expected = _ptm_value(np.moveaxis(a, -1, 0), _unit(light)) / 255.0
                assert_allclose(rendered[t, ::-1, :, k], expected, rtol=RTOL, atol=1e-6)

    def test_lrgb(self) -> None:
        rng = np.random.default_rng(2)
        luminance = rng.integers(0, 256, (H, W, 6))
        colour = rng.integers(0, 256, (H, W, 3))
        raw = np.concatenate([luminance.ravel(), colour.ravel()])
        image = read_rti_file(_ptm_file("PTM_FORMAT_LRGB", raw, self.scale, self.bias))
        assert image.colorspace == "lrgb"
        rendered = image.render(LIGHTS)
        a = np.moveaxis((luminance - np.array(self.bias)) * self.scale, -1, 0)
        for t, light in enumerate(LIGHTS):
            expected = _ptm_value(a, _unit(light))[..., None] / 255.0 * colour / 255.0
            assert_allclose(rendered[t, ::-1], expected, rtol=RTOL, atol=1e-6)

    def test_truncated_and_unsupported(self) -> None:
        raw = np.zeros((3, H, W, 6))
        content = _ptm_file("PTM_FORMAT_RGB", raw, self.scale, self.bias)
        with pytest.raises(Unprocessable, match="truncated"):
            read_rti_file(content[:-1])
        with pytest.raises(Unprocessable, match="not supported"):
            read_rti_file(_ptm_file("PTM_FORMAT_JPEG_RGB", raw, self.scale, self.bias))
        with pytest.raises(Unprocessable, match="not an RTI file"):
            read_rti_file(b"GIF89a")


def _hsh(light, terms):
    # Gautron et al.'s hemispherical harmonics as relight evaluates .rti files
    phi = math.atan2(light[1], light[0])
    if phi < 0:
        phi += 2 * math.pi
    theta = min(math.acos(light[2]), math.pi / 2 - 0.01)
    c = math.cos(theta)
    r = math.sqrt(c - c * c)
    pi = math.pi
    b = [
        1 / math.sqrt(2 * pi),
        math.sqrt(6 / pi) * math.cos(phi) * r,
        math.sqrt(3 / (2 * pi)) * (2 * c - 1),
        math.sqrt(6 / pi) * r * math.sin(phi),
        math.sqrt(30 / pi) * math.cos(2 * phi) * (c * c - c),
        math.sqrt(30 / pi) * math.cos(phi) * (2 * c - 1) * r,
        math.sqrt(5 / (2 * pi)) * (1 - 6 * c + 6 * c * c),
        math.sqrt(30 / pi) * (2 * c - 1) * r * math.sin(phi),
        math.sqrt(30 / pi) * (c * c - c) * math.sin(2 * phi),
    ]
    return np.array(b[:terms])


class TestHSH:
    @pytest.mark.parametrize("terms", [4, 9])
    def test_rti(self, terms) -> None:
        rng = np.random.default_rng(terms)
        scale = rng.uniform(0.5, 2.0, terms).astype("<f4")
        bias = rng.uniform(-1.0, 0.0, terms).astype("<f4")
        raw = rng.integers(0, 256, (H, W, 3, terms)).astype(np.uint8)
        header = f"#HSH1.2\n# written by a test\n3\n{W} {H} 3\n{terms} 2 1\n".encode()
        content = header + scale.tobytes() + bias.tobytes() + raw.tobytes()
        image = read_rti_file(content)
        rendered = image.render(LIGHTS)
        coefficients = raw / 255.0 * scale.astype(float) + bias.astype(float)
        for t, light in enumerate(LIGHTS):
            expected = coefficients @ _hsh(_unit(light), terms)  # (H, W, 3)
            assert_allclose(rendered[t], expected, rtol=RTOL, atol=1e-5)

    def test_other_types_are_refused(self) -> None:
        content = b"#HSH1.2\n2\n7 5 3\n9 2 1\n" + bytes(72)
        with pytest.raises(Unprocessable, match="type 2"):
            read_rti_file(content)


def _zip(info, images, fmt="png") -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        archive.writestr("rti/info.json", json.dumps(info))
        for j, image in enumerate(images):
            archive.writestr(
                f"rti/plane_{j}.{fmt}", bytes(imagecodecs.png_encode(np.ascontiguousarray(image)))
            )
    return buffer.getvalue()


class TestRelightZip:
    def test_ptm_rgb(self) -> None:
        rng = np.random.default_rng(3)
        codes = rng.integers(0, 256, (H, W, 18)).astype(np.uint8)
        scale, bias = rng.uniform(0.5, 3, 18), rng.uniform(0, 1, 18)
        info = {
            "width": W, "height": H, "format": "png", "type": "ptm", "colorspace": "rgb",
            "nplanes": 18, "materials": [{"scale": scale.tolist(), "bias": bias.tolist()}],
        }  # fmt: skip
        images = [codes[..., 3 * j : 3 * j + 3] for j in range(6)]
        image = read_rti_file(_zip(info, images))
        values = (codes / 255.0 - bias) * scale
        for t, light in enumerate(LIGHTS):
            lx, ly = _unit(light)[:2]
            b = [1, lx, ly, lx * lx, lx * ly, ly * ly]
            for k in range(3):
                expected = sum(b[j] * values[..., 3 * j + k] for j in range(6))
                assert_allclose(image.render(LIGHTS)[t, ..., k], expected, rtol=RTOL, atol=1e-5)

    def test_damaged_zips(self) -> None:
        with pytest.raises(Unprocessable, match=r"info\.json"):
            read_rti_file(_zip_without_info())
        info = {"width": W, "height": H, "format": "png", "type": "rbf", "colorspace": "mrgb",
                "nplanes": 3, "materials": [{"scale": [1] * 3, "bias": [0] * 3}]}  # fmt: skip
        with pytest.raises(Unprocessable, match="not supported"):
            read_rti_file(_zip(info, [np.zeros((H, W, 3), np.uint8)]))
        info.update(type="ptm", colorspace="rgb", nplanes=18)
        with pytest.raises(Unprocessable, match="18 scales"):
            read_rti_file(_zip(info, []))
        info["materials"] = [{"scale": [1] * 18, "bias": [0] * 18}]
        with pytest.raises(Unprocessable, match=r"no plane_0\.png"):
            read_rti_file(_zip(info, []))


def _zip_without_info() -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        archive.writestr("plane_0.png", b"")
    return buffer.getvalue()
