"""Tests of brdf_client.rig_files: each light-file format's corner cases.

Files are written by the tests into temporary folders (``.mat`` with scipy.io.savemat in
near_ps's variable names); the readers' answers are compared with the closed forms of
their conversions.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import scipy.io
from numpy.testing import assert_allclose

from brdf_client.rig_files import (
    DEFAULT_DIRECTIONS,
    RigFile,
    RigFileError,
    parse_dome,
    parse_lp,
    read_diligent,
    read_dome,
    read_lp,
    read_near_ps,
)

CLIENT = Path(__file__).resolve().parents[2] / "client"
ROUNDING = 1e-12


def _directions(rig: RigFile) -> np.ndarray:
    return np.array([i["directional"]["direction"] for i in rig.illuminations])


class TestLp:
    def test_spaces_in_file_names_crlf_blank_lines_and_bom(self) -> None:
        text = (
            "\ufeff3\r\n"
            "\r\n"
            "IMG 0001 left side.jpg 0.5 0.5 0.7071067811865476\r\n"
            "  \r\n"
            "C:\\captures\\shot two.tif\t-0.2\t0.1\t0.9\r\n"
            "three.jpg 0 0 1\r\n"
            "\r\n"
        )
        rig = parse_lp(text.encode("utf-8"), label="dome")
        assert rig.filenames == (
            "IMG 0001 left side.jpg",
            "C:\\captures\\shot two.tif",
            "three.jpg",
        )
        assert rig.definition["label"] == "dome"
        assert rig.definition["directions"] == {"hemisphere": {"resolution_deg": 3.0}}
        assert len(rig.illuminations) == 3
        assert rig.illuminations[2] == {
            "directional": {"direction": [0.0, 0.0, 1.0], "intensity": 1.0}
        }

    def test_unnormalised_vectors_are_normalised(self) -> None:
        rig = parse_lp("2\na.jpg 3 0 4\nb.jpg 0 -10 10\n")
        assert_allclose(_directions(rig), [[0.6, 0, 0.8], [0, -(0.5**0.5), 0.5**0.5]], rtol=1e-15)
        assert_allclose(np.linalg.norm(_directions(rig), axis=1), 1.0, rtol=ROUNDING)

    def test_exponent_notation(self) -> None:
        rig = parse_lp("1\na.jpg 1e-1 -2.5E-1 9.6e-01\n")
        expected = np.array([0.1, -0.25, 0.96])
        assert_allclose(_directions(rig)[0], expected / np.linalg.norm(expected), rtol=1e-15)

    @pytest.mark.parametrize(
        ("text", "count", "lines"), [("3\na 0 0 1\nb 0 0 1\n", 3, 2), ("1\na 0 0 1\nb 0 1 1", 1, 2)]
    )
    def test_count_that_disagrees_names_both_numbers(
        self, text: str, count: int, lines: int
    ) -> None:
        with pytest.raises(RigFileError, match=f"declares {count} lights.*lists {lines} light"):
            parse_lp(text)

    @pytest.mark.parametrize(
        ("text", "match"),
        [
            ("", "empty"),
            ("\n\r\n  \n", "empty"),
            ("three\na 0 0 1\n", "line 1: expected the number of lights"),
            ("1\na 0 0\n", "line 2: expected 'filename x y z'"),
            ("1\n0 0 1\n", "line 2: expected 'filename x y z'"),
            ("1\na 0 zero 1\n", "line 2: the last three fields must be numbers"),
            ("1\na 0.5 0 0\n", "line 2.*z must be > 0"),
            ("2\na 0 0 1\nb 0.5 0 -0.5\n", "line 3.*does not point above"),
            ("1\na 0 0 nan\n", "not finite"),
            ("1\na 0 0 inf\n", "not finite"),
        ],
    )
    def test_refused(self, text: str, match: str) -> None:
        with pytest.raises(RigFileError, match=match):
            parse_lp(text)

    def test_not_utf8(self) -> None:
        with pytest.raises(RigFileError, match="UTF-8"):
            parse_lp(b"1\n\xff\xfe 0 0 1\n")

    def test_read_from_a_file_label_and_domain(self, tmp_path: Path) -> None:
        path = tmp_path / "museum dome.lp"
        path.write_bytes(b"2\r\na b.jpg 0 0 1\r\nc.jpg 1 0 1\r\n")
        rig = read_lp(path)
        assert rig.definition["label"] == "museum dome"
        domain = [[0, 0, 1], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]]
        rig = read_lp(path, label="A", directions=domain)
        assert rig.definition["label"] == "A"
        assert rig.definition["directions"] == domain
        assert rig.filenames == ("a b.jpg", "c.jpg")

    def test_definition_is_json_and_its_own(self) -> None:
        directions = {"hemisphere": {"resolution_deg": 5}}
        rig = parse_lp("1\na 0 0 1\n", directions=directions)
        directions["hemisphere"]["resolution_deg"] = 1
        assert rig.definition["directions"] == {"hemisphere": {"resolution_deg": 5}}
        assert json.loads(json.dumps(rig.definition)) == rig.definition
        assert DEFAULT_DIRECTIONS == {"hemisphere": {"resolution_deg": 3.0}}


def _dome(**members: object) -> str:
    return json.dumps(members)


def _xyz(vectors: list[list[float]]) -> list[dict[str, float]]:
    return [{"x": x, "y": y, "z": z} for x, y, z in vectors]


class TestDome:
    def test_directional_with_led_adjust(self) -> None:
        text = _dome(
            label="Dome B",
            notes="calibrated 2024",
            imageWidth=120.0,
            domeDiameter=900.0,
            verticalOffset=0.0,
            lightConfiguration="directional",
            directions=_xyz([[0, 0, 2], [3, 0, 4], [0, -1, 1]]),
            positionsSphere=[],
            positions3d=[],
            ledAdjust=[
                {"r": 1, "g": 2, "b": 4},
                {"r": 0.5, "g": 0.5, "b": 0.5},
                {"r": 1, "g": 1, "b": 1},
            ],
        )
        rig = parse_dome(text)
        assert rig.definition["label"] == "Dome B"
        assert rig.filenames == ()
        assert rig.metadata == {
            "notes": "calibrated 2024",
            "lightConfiguration": "directional",
            "domeDiameter": 900.0,
            "imageWidth": 120.0,
            "verticalOffset": 0.0,
        }
        assert_allclose(
            _directions(rig), [[0, 0, 1], [0.6, 0, 0.8], [0, -(0.5**0.5), 0.5**0.5]], rtol=1e-15
        )
        intensities = [i["directional"]["intensity"] for i in rig.illuminations]
        assert intensities == [[1.0, 0.5, 0.25], [2.0, 2.0, 2.0], [1.0, 1.0, 1.0]]

    def test_no_configuration_is_directional_and_no_adjust_is_one(self) -> None:
        rig = parse_dome(_dome(directions=_xyz([[0, 0, 1]])), label="x")
        assert rig.illuminations == [
            {"directional": {"direction": [0.0, 0.0, 1.0], "intensity": 1.0}}
        ]
        assert rig.definition["label"] == "x"

    @pytest.mark.parametrize(
        ("configuration", "key"), [("spherical", "positionsSphere"), ("lights3d", "positions3d")]
    )
    def test_positions_in_mm_become_point_lights_in_cm(self, configuration: str, key: str) -> None:
        positions = [[0.0, 0.0, 450.0], [318.2, -12.5, 318.2]]
        members = {
            "lightConfiguration": configuration,
            "directions": _xyz([[0, 0, 1], [1, 0, 1]]),
            key: _xyz(positions),
        }
        rig = parse_dome(_dome(**members))
        points = [i["point"] for i in rig.illuminations]
        assert_allclose([p["position_cm"] for p in points], np.array(positions) / 10.0, rtol=1e-15)
        assert all(p["mu"] == 0.0 and p["intensity"] == 1.0 and "axis" not in p for p in points)

    @pytest.mark.parametrize(
        ("members", "match"),
        [
            ({"directions": []}, "no lights"),
            ({}, "no lights"),
            ({"directions": {"x": 0}}, "must be an array"),
            ({"directions": [{"x": 0, "y": 0}]}, r"directions\[0\] must be an object"),
            ({"directions": [{"x": 0, "y": 0, "z": "1"}]}, "numbers x, y, z"),
            ({"directions": [{"x": 0, "y": 0, "z": True}]}, "numbers x, y, z"),
            ({"directions": _xyz([[1, 0, 0]])}, r"directions\[0\].*z must be > 0"),
            ({"directions": _xyz([[0, 0, 0]])}, "zero vector"),
            ({"lightConfiguration": "fisheye", "directions": _xyz([[0, 0, 1]])}, "fisheye"),
            (
                {"lightConfiguration": "lights3d", "directions": _xyz([[0, 0, 1]])},
                "positions3d' array is empty",
            ),
            (
                {"lightConfiguration": "spherical", "positionsSphere": _xyz([[10, 0, -5]])},
                "not above the object",
            ),
            (
                {
                    "directions": _xyz([[0, 0, 1], [0, 1, 1]]),
                    "ledAdjust": [{"r": 1, "g": 1, "b": 1}],
                },
                "ledAdjust holds 1 entries but directions holds 2",
            ),
            (
                {"directions": _xyz([[0, 0, 1]]), "ledAdjust": [{"r": 0, "g": 1, "b": 1}]},
                "must be positive",
            ),
        ],
    )
    def test_refused(self, members: dict, match: str) -> None:
        with pytest.raises(RigFileError, match=match):
            parse_dome(_dome(**members))

    @pytest.mark.parametrize(("text", "match"), [("[1, 2]", "JSON object"), ("{nope", "not JSON")])
    def test_not_a_dome(self, text: str, match: str) -> None:
        with pytest.raises(RigFileError, match=match):
            parse_dome(text)

    def test_read_label_from_the_dome_else_the_stem(self, tmp_path: Path) -> None:
        named = tmp_path / "a.dome"
        named.write_text(_dome(label="Named", directions=_xyz([[0, 0, 1]])))
        assert read_dome(named).definition["label"] == "Named"
        unnamed = tmp_path / "lab dome.dome"
        unnamed.write_text(_dome(label="", directions=_xyz([[0, 0, 1]])))
        assert read_dome(unnamed).definition["label"] == "lab dome"
        assert read_dome(unnamed, label="L").definition["label"] == "L"
        broken = tmp_path / "broken.dome"
        broken.write_text("[]")
        with pytest.raises(RigFileError, match="JSON object"):
            read_dome(broken)


@pytest.fixture
def diligent(tmp_path: Path) -> Path:
    folder = tmp_path / "ballPNG"
    folder.mkdir()
    (folder / "light_directions.txt").write_text(
        "-0.06059872 -0.05786623 0.99648342\r\n0.30 0.40 1.20\r\n\r\n-0.2 0.0 0.98\r\n"
    )
    (folder / "light_intensities.txt").write_text("1.24 1.04 0.88\n0.5,0.6,0.7\n2 2 2\n")
    (folder / "filenames.txt").write_text("001.png\n002 b.png\n003.png\n")
    return folder


class TestDiligent:
    def test_directions_rgb_intensities_and_names(self, diligent: Path) -> None:
        rig = read_diligent(
            diligent / "light_directions.txt",
            diligent / "light_intensities.txt",
            filenames=diligent / "filenames.txt",
        )
        assert rig.definition["label"] == "ballPNG"
        assert rig.filenames == ("001.png", "002 b.png", "003.png")
        raw = np.array([[-0.06059872, -0.05786623, 0.99648342], [0.3, 0.4, 1.2], [-0.2, 0, 0.98]])
        assert_allclose(_directions(rig), raw / np.linalg.norm(raw, axis=1)[:, None], rtol=1e-15)
        intensities = [i["directional"]["intensity"] for i in rig.illuminations]
        assert intensities == [[1.24, 1.04, 0.88], [0.5, 0.6, 0.7], [2.0, 2.0, 2.0]]

    def test_without_intensities_every_light_is_one(self, diligent: Path) -> None:
        rig = read_diligent(diligent / "light_directions.txt", label="ball")
        assert [i["directional"]["intensity"] for i in rig.illuminations] == [1.0] * 3
        assert rig.definition["label"] == "ball" and rig.filenames == ()

    def test_counts_that_disagree(self, diligent: Path) -> None:
        (diligent / "light_intensities.txt").write_text("1 1 1\n1 1 1\n")
        with pytest.raises(RigFileError, match=r"lists 2 lights but light_directions\.txt lists 3"):
            read_diligent(diligent / "light_directions.txt", diligent / "light_intensities.txt")
        (diligent / "filenames.txt").write_text("001.png\n")
        with pytest.raises(RigFileError, match=r"names 1 images but .* lists 3 lights"):
            read_diligent(diligent / "light_directions.txt", filenames=diligent / "filenames.txt")

    @pytest.mark.parametrize(
        ("directions", "intensities", "match"),
        [
            ("0 0 1\n0 1\n", "1 1 1\n1 1 1\n", "light_directions.txt line 2: expected three"),
            ("0 0 1\n", "1 1 x\n", "light_intensities.txt line 1: expected three numbers"),
            ("0 0 1\n", "1 -1 1\n", "line 1: intensities must be >= 0"),
            ("0 0 1\n0.5 0 -0.1\n", "1 1 1\n1 1 1\n", "line 2.*z must be > 0"),
            ("0 0 1\n0 0 nan\n", "1 1 1\n1 1 1\n", "line 2: expected three finite"),
            ("\n\n", "", "holds no lights"),
        ],
    )
    def test_refused(self, tmp_path: Path, directions: str, intensities: str, match: str) -> None:
        (tmp_path / "light_directions.txt").write_text(directions)
        (tmp_path / "light_intensities.txt").write_text(intensities)
        with pytest.raises(RigFileError, match=match):
            read_diligent(tmp_path / "light_directions.txt", tmp_path / "light_intensities.txt")


def _light_mat(path: Path, **variables: np.ndarray) -> Path:
    scipy.io.savemat(path, variables)
    return path


class TestNearPs:
    S = np.array([[-120.0, 80.0, 10.0], [95.0, -100.0, -5.0], [0.0, 130.0, 0.0]])
    Dir = np.array([[0.2, -0.1, 0.97], [-0.15, 0.2, 0.96], [0.0, -0.2, 0.98]])
    mu = np.array([[0.45], [0.6], [0.0]])
    Phi = np.array([[2100.0, 1900.0, 1700.0], [2000.0, 2000.0, 2000.0], [1800.0, 2200.0, 1500.0]])

    def test_frame_units_axis_mu_and_rgb_intensity(self, tmp_path: Path) -> None:
        path = _light_mat(tmp_path / "light.mat", S=self.S, Dir=self.Dir, mu=self.mu, Phi=self.Phi)
        rig = read_near_ps(path, object_distance_mm=500.0)
        assert rig.definition["label"] == "light"
        assert rig.metadata == {"object_distance_mm": 500.0}
        points = [i["point"] for i in rig.illuminations]
        flip = np.array([1.0, -1.0, -1.0])
        expected = (self.S * flip + [0, 0, 500.0]) / 10.0
        assert_allclose([p["position_cm"] for p in points], expected, rtol=1e-15)
        axis = self.Dir * flip / np.linalg.norm(self.Dir, axis=1)[:, None]
        assert_allclose([p["axis"] for p in points], axis, rtol=1e-15)
        assert [p["mu"] for p in points] == [0.45, 0.6, 0.0]
        assert_allclose([p["intensity"] for p in points], self.Phi / 100.0, rtol=1e-15)

    def test_irradiance_is_near_ps_s_in_cm(self, tmp_path: Path) -> None:
        # near_ps's model (mm, camera frame) and the rig's (cm, object frame) give the
        # same irradiance at a point of the object's plane
        path = _light_mat(tmp_path / "light.mat", S=self.S, Dir=self.Dir, mu=self.mu, Phi=self.Phi)
        d = 450.0
        light = read_near_ps(path, object_distance_mm=d).illuminations[0]["point"]
        x_camera = np.array([30.0, -20.0, d])  # mm, on the plane, camera frame
        t = self.S[0] - x_camera
        near_ps = self.Phi[0] * (-(t @ self.Dir[0]) / np.linalg.norm(t)) ** 0.45 / (t @ t)
        x = np.array([3.0, 2.0, 0.0])  # the same point in cm, object frame
        to_x = x - np.array(light["position_cm"])
        ours = (
            np.array(light["intensity"])
            * (np.array(light["axis"]) @ to_x / np.linalg.norm(to_x)) ** light["mu"]
            / (to_x @ to_x)
        )
        assert_allclose(ours, near_ps / np.linalg.norm(self.Dir[0]) ** 0.45, rtol=1e-12)

    def test_only_positions(self, tmp_path: Path) -> None:
        path = _light_mat(tmp_path / "S only.mat", S=self.S)
        rig = read_near_ps(path, object_distance_mm=700, label="bench", directions=[[0, 0, 1]])
        assert rig.definition["label"] == "bench"
        assert rig.definition["directions"] == [[0, 0, 1]]
        assert rig.illuminations[0] == {
            "point": {"position_cm": [-12.0, -8.0, 69.0], "mu": 0.0, "intensity": 1.0}
        }

    def test_grey_intensity_is_a_number(self, tmp_path: Path) -> None:
        path = _light_mat(tmp_path / "light.mat", S=self.S, Phi=self.Phi.mean(axis=1))
        points = [i["point"] for i in read_near_ps(path, object_distance_mm=500).illuminations]
        assert_allclose([p["intensity"] for p in points], self.Phi.mean(axis=1) / 100, rtol=1e-15)
        assert all(isinstance(p["intensity"], float) for p in points)

    @pytest.mark.parametrize(
        ("variables", "distance", "match"),
        [
            ({"Dir": np.eye(3)}, 500, "no variable S"),
            ({"S": np.zeros((3, 2))}, 500, r"S must be \(m, 3\)"),
            ({"S": S, "Dir": Dir[:2]}, 500, "Dir has 2 rows but S has 3 LEDs"),
            ({"S": S, "Phi": Phi[:2]}, 500, "Phi has 2 rows but S has 3"),
            ({"S": S, "mu": np.ones((3, 2))}, 500, r"mu must be \(m, 1\)"),
            ({"S": S, "mu": -mu - 1}, 500, "mu must be >= 0"),
            ({"S": S, "Phi": -Phi}, 500, "Phi must be >= 0"),
            ({"S": S, "Dir": np.zeros((3, 3))}, 500, "Dir row 0 is the zero vector"),
            ({"S": S * [1, 1, np.nan]}, 500, "S holds NaN or inf"),
            (
                {"S": S + np.array([0, 0, 600])},
                500,
                r"LED 0 .* not above the object's plane at 500 mm",
            ),
            ({"S": S}, 0, "object_distance_mm must be a finite number > 0"),
            ({"S": S}, float("nan"), "object_distance_mm"),
        ],
    )
    def test_refused(self, tmp_path: Path, variables: dict, distance: float, match: str) -> None:
        path = _light_mat(tmp_path / "light.mat", **variables)
        with pytest.raises(RigFileError, match=match):
            read_near_ps(path, object_distance_mm=distance)

    def test_not_a_mat_file(self, tmp_path: Path) -> None:
        path = tmp_path / "light.mat"
        path.write_bytes(b"not a MATLAB file at all" * 10)
        with pytest.raises(RigFileError, match=r"not a MATLAB \.mat file"):
            read_near_ps(path, object_distance_mm=500)


_NO_SCIPY = textwrap.dedent(
    """
    import importlib.abc, sys

    class Block(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in {"scipy", "service", "models"}:
                raise ModuleNotFoundError(f"blocked: {name}", name=name)
            return None

    sys.meta_path.insert(0, Block())
    sys.path.insert(0, sys.argv[1])
    from brdf_client.rig_files import RigFileError, parse_lp, read_near_ps
    assert parse_lp("1\\na 0 0 1\\n").filenames == ("a",)
    try:
        read_near_ps("light.mat", object_distance_mm=500)
    except RigFileError as exc:
        print(exc)
    leaked = {"scipy", "service", "models"} & {m.split(".")[0] for m in sys.modules}
    assert not leaked, leaked
    """
)


def test_the_readers_import_without_scipy_and_say_how_to_get_it() -> None:
    result = subprocess.run(
        [sys.executable, "-I", "-c", _NO_SCIPY, str(CLIENT)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert "pip install scipy" in result.stdout


def test_examples_in_the_docstrings() -> None:
    # the client's doctests are not collected with models/'s; run this module's here
    import doctest

    import brdf_client.rig_files as module

    failures, tried = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert tried >= 8 and failures == 0


def test_point_lights_are_above_the_object(tmp_path: Path) -> None:
    # every reader's point light has z > 0 and every direction unit length, z > 0
    rig = read_near_ps(_light_mat(tmp_path / "l.mat", S=TestNearPs.S), object_distance_mm=300.0)
    assert all(i["point"]["position_cm"][2] > 0 for i in rig.illuminations)
    lp = parse_lp("2\na 1 1 1\nb -1 2 0.1\n")
    assert all(
        math.isclose(math.hypot(*d), 1.0, rel_tol=ROUNDING) and d[2] > 0 for d in _directions(lp)
    )
