"""Tests of brdf-ingest against a real uvicorn server on a loopback port.

The rig is registered and the estimator trained through the client (the whole HTTP
flow); the archive's files are real TIFF and PNG files of the synthetic object.

The tests of ``kind_scene`` run on the in-plane object and on its hemisphere twin
(`make_object(hemisphere=True)`, its rig registered and trained on the same server):
the dome's outputs are the estimator's fields of the flat-fielded stack, its relit
images those under directional lights. Folder discovery, atomic writes, warnings and
estimator lookup are the client's, the same for both kinds of rig: they stay in-plane.
"""

from __future__ import annotations

import io
import json
import threading
import time

import numpy as np
import pytest
import tifffile
import uvicorn
from numpy.testing import assert_allclose

from brdf_client.client import BRDFClient
from brdf_client.ingest import find_objects, ingest, main, output_name, write_atomically
from harness.process import free_port
from service.app import create_app
from service.settings import Settings
from tests.service._images_synthetic import (
    NOISE_RELATIVE,
    TRAINING,
    make_object,
    png_bytes,
    rig_definition,
)
from tests.service.test_objects_api import _flat_fielded, _h_new

UNKNOWN_ESTIMATOR_ID = "e" * 64
SERVER_START_TIMEOUT_S = 20.0


@pytest.fixture(scope="module")
def scene():
    return make_object(height=16, width=24)


@pytest.fixture(scope="module")
def server(tmp_path_factory, scene):
    """(url, estimator id) of a served app with the synthetic rig and its estimator."""
    app = create_app(Settings(data_dir=tmp_path_factory.mktemp("data")))
    port = free_port()
    config = uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning")
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + SERVER_START_TIMEOUT_S
    while not server.started:
        if time.monotonic() > deadline or not thread.is_alive():
            raise RuntimeError("the test server did not start")
        time.sleep(0.02)
    url = f"http://127.0.0.1:{port}"
    with BRDFClient(url, retries=0) as client:
        rig = client.register_rig(rig_definition(scene.sensitivity))
        request = {
            "method": "wiener",
            "samples": {"model": "ward", "parameters": TRAINING},
            "noise": {"relative": NOISE_RELATIVE},
        }
        estimator = client.train_estimator(rig.id, request)
    yield url, estimator.id
    server.should_exit = True
    thread.join(SERVER_START_TIMEOUT_S)


@pytest.fixture(scope="module")
def kind_scene(request):
    """The in-plane object, then its hemisphere twin (parametrised by the conftest)."""
    if request.param == "plane":
        return request.getfixturevalue("scene")
    return make_object(height=16, width=24, hemisphere=True)


@pytest.fixture(scope="module")
def kind_server(server, kind_scene):
    """`server`, or its url and an estimator of the hemisphere twin's rig trained there."""
    if not kind_scene.hemisphere:
        return server
    url, _ = server
    with BRDFClient(url, retries=0) as client:
        rig = client.register_rig(rig_definition(kind_scene.sensitivity, hemisphere=True))
        request = {
            "method": "wiener",
            "samples": {"model": "ward", "parameters": TRAINING},
            "noise": {"relative": NOISE_RELATIVE},
        }
        return url, client.train_estimator(rig.id, request).id


@pytest.fixture
def root(tmp_path, scene):
    return _archive(tmp_path, scene)


@pytest.fixture
def kind_root(tmp_path, kind_scene):
    return _archive(tmp_path, kind_scene)


def _archive(tmp_path, scene):
    """An archive folder: two good objects, one with 6 images, one ambiguous."""
    root = tmp_path / "archive"
    vase = root / "vase"
    vase.mkdir(parents=True)
    for i, frame in enumerate(scene.raw):
        tifffile.imwrite(vase / f"vase_{i + 1:02d}.tif", frame)
        tifffile.imwrite(vase / f"white_{i + 1:02d}.tif", scene.white[i])
    tifffile.imwrite(vase / "dark.tif", scene.dark)
    (vase / "notes.txt").write_text("not an image")
    bowl = root / "bowl"
    bowl.mkdir()
    for i, frame in enumerate(scene.raw):  # numbered from 0, names without padding
        (bowl / f"bowl-{i}.png").write_bytes(png_bytes(frame))
    short = root / "short"
    short.mkdir()
    for i, frame in enumerate(scene.raw[:6]):
        tifffile.imwrite(short / f"s_{i + 1}.tif", frame)
    muddled = root / "muddled"
    muddled.mkdir()
    tifffile.imwrite(muddled / "m_1.tif", scene.raw[0])
    tifffile.imwrite(muddled / "m_01.tif", scene.raw[1])
    return root


def _load(path):
    return np.load(io.BytesIO(path.read_bytes()), allow_pickle=False)


class TestFindObjects:
    def test_files_are_ordered_by_illumination_number(self, root):
        objects = {o.name: o for o in find_objects(root)}
        assert [p.name for p in objects["vase"].images] == [
            f"vase_{i:02d}.tif" for i in range(1, 8)
        ]
        assert [p.name for p in objects["vase"].dark] == ["dark.tif"]
        assert len(objects["vase"].white) == 7
        assert [p.name for p in objects["bowl"].images] == [f"bowl-{i}.png" for i in range(7)]
        assert objects["muddled"].problem is not None
        assert "both have illumination number 1" in objects["muddled"].problem


class TestIngest:
    def test_run_then_rerun_skips_done_objects(self, kind_root, kind_server, kind_scene):
        root, scene, (url, estimator_id) = kind_root, kind_scene, kind_server
        with BRDFClient(url, retries=1, timeout=60.0) as client:
            summary = ingest(root, client, estimator_id, parallel=2, progress=False)
            assert summary.done == ["bowl", "vase"]
            assert set(summary.failed) == {"short", "muddled"}
            assert "422" in summary.failed["short"]
            assert "m = 7" in summary.failed["short"]
            vase = summary.outputs["vase"]
            assert vase.name == output_name(estimator_id, "npy")
            assert vase.parent == root / "vase"
            direct = client.estimate_images(
                estimator_id,
                sorted((root / "vase").glob("vase_*.tif")),
                dark=root / "vase" / "dark.tif",
                white=sorted((root / "vase").glob("white_*.tif")),
            ).decode()
            assert_allclose(_load(vase), direct, rtol=0, atol=0)
            # the estimator's own estimate of the flat-fielded stack (fields on the dome)
            matrix = client.estimator_matrix_json(estimator_id)
            W, b = np.asarray(matrix["W"]), np.asarray(matrix["b"])
            expected = _flat_fielded(scene) @ W.T + b
            assert _load(vase).shape == expected.shape == (16, 24, scene.domain.n)
            scale = float(np.abs(expected).max())
            assert_allclose(_load(vase), expected, rtol=2e-5, atol=2e-5 * scale)
            bowl_direct = client.estimate_images(estimator_id, list(scene.raw)).decode()
            assert_allclose(_load(summary.outputs["bowl"]), bowl_direct, rtol=1e-6, atol=1e-6)

            again = ingest(root, client, estimator_id, parallel=2, progress=False)
            assert again.done == []
            assert again.skipped == ["bowl", "vase"]
            assert set(again.failed) == {"short", "muddled"}
            assert "objects done: 0, skipped (already done): 2, failed: 2" in again.format()

    def test_a_partial_file_from_an_interrupted_run_does_not_count_as_done(
        self, root, server, tmp_path
    ):
        url, estimator_id = server
        out = tmp_path / "out"
        name = output_name(estimator_id, "coefficients")
        (out / "vase").mkdir(parents=True)
        (out / "vase" / f".{name}.x1y2.partial").write_bytes(b"half a file")
        with BRDFClient(url, retries=1, timeout=60.0) as client:
            summary = ingest(
                root,
                client,
                estimator_id,
                output_dir=out,
                output_format="coefficients",
                parallel=1,
                progress=False,
            )
        assert "vase" in summary.done
        with np.load(out / "vase" / name, allow_pickle=False) as npz:
            assert npz["v"].shape == (16, 24, 7)
        assert not list((root / "vase").glob("coefficients-*"))  # nothing beside the images

    def test_atomic_write_leaves_nothing_when_writing_fails(self, tmp_path):
        destination = tmp_path / "brdf-x.npy"
        with pytest.raises(TypeError):
            write_atomically(destination, None)  # type: ignore[arg-type]
        assert list(tmp_path.iterdir()) == []

    def test_command_line_prints_the_summary_and_fails_on_failures(self, root, server, capsys):
        url, estimator_id = server
        status = main(
            [
                str(root),
                "--estimator",
                estimator_id,
                "--url",
                url,
                "--quiet",
                "--format",
                "tiff",
                "--angles",
                "0,40",
                "--parallel",
                "3",
            ]
        )
        printed = capsys.readouterr().out
        assert status == 1
        assert "objects done: 2" in printed
        assert "FAILED muddled" in printed
        output = root / "vase" / output_name(estimator_id, "tiff")
        with tifffile.TiffFile(output) as tif:
            assert len(tif.pages) == 2

    def test_unreachable_service_fails_every_object_with_the_reason(self, root):
        with BRDFClient(f"http://127.0.0.1:{free_port()}", retries=0, timeout=2.0) as client:
            summary = ingest(root, client, UNKNOWN_ESTIMATOR_ID, progress=False)
        assert summary.done == []
        assert "ServiceUnreachableError" in summary.failed["vase"]


class TestIngestStore:
    def test_store_uploads_each_folder_as_an_object_once(self, root, server, capsys):
        url, estimator_id = server
        code = main([str(root), "--url", url, "--estimator", estimator_id, "--store", "--quiet"])
        assert code == 1  # short and muddled fail, as for estimates
        record = root / "vase" / f"object-{estimator_id[:12]}.json"
        stored = json.loads(record.read_text())
        assert (stored["label"], stored["m"], stored["white"]) == ("vase", 7, True)
        with BRDFClient(url, retries=0) as client:
            assert client.get_object(stored["id"])["estimator_id"] == estimator_id
            again = client.create_object(
                estimator_id,
                sorted((root / "vase").glob("vase_*.tif")),
                dark=root / "vase" / "dark.tif",
                white=sorted((root / "vase").glob("white_*.tif")),
            )
            assert (again.id, again.created) == (stored["id"], False)
            bowl = json.loads((root / "bowl" / record.name).read_text())
            assert bowl["white"] is False and bowl["id"] != stored["id"]
        rerun = main([str(root), "--url", url, "--estimator", estimator_id, "--store", "--quiet"])
        assert rerun == 1
        assert "skipped (already done): 2" in capsys.readouterr().out


@pytest.fixture(scope="module")
def uncalibrated(server, scene):
    """(url, estimator id) of the scene's rig registered with a camera sensitivity 1e5 too
    small: uploads without white frames give BRDFs about 1e5 too large (a warning)."""
    url, _ = server
    with BRDFClient(url, retries=0) as client:
        rig = client.register_rig(rig_definition(scene.sensitivity * 1e-5))
        request = {
            "method": "wiener",
            "samples": {"model": "ward", "parameters": TRAINING},
            "noise": {"relative": NOISE_RELATIVE},
        }
        return url, client.train_estimator(rig.id, request).id


class TestWarningsAndEstimatorLookup:
    """Issue 16, items 6.2 and 6.6: the server's warnings reach the user; ids and URLs."""

    def test_a_folder_without_white_frames_warns_in_result_console_and_summary(
        self, root, uncalibrated, scene, capsys
    ):
        url, estimator_id = uncalibrated
        with BRDFClient(url, retries=0) as client:
            result = client.estimate_images(estimator_id, list(scene.raw))
            calibrated = client.estimate_images(
                estimator_id, list(scene.raw), dark=scene.dark, white=list(scene.white)
            )
        assert result.warnings and "white" in " ".join(result.warnings).lower()
        assert calibrated.warnings == []
        status = main([str(root), "--estimator", estimator_id, "--url", url, "--quiet"])
        captured = capsys.readouterr()
        assert status == 1  # short and muddled
        assert "WARNING bowl:" in captured.err  # as it arrives
        assert "WARNING bowl:" in captured.out  # and in the summary
        assert "WARNING vase" not in captured.out + captured.err  # white frames: none
        assert "with warnings: 1" in captured.out

    def test_the_summary_keeps_the_warnings(self, root, uncalibrated):
        url, estimator_id = uncalibrated
        with BRDFClient(url, retries=0) as client:
            summary = ingest(root, client, estimator_id, progress=False)
        assert set(summary.warnings) == {"bowl"}
        assert summary.warnings["bowl"][0]

    def test_stored_objects_keep_their_warnings_too(self, root, uncalibrated, capsys):
        url, estimator_id = uncalibrated
        main([str(root), "--estimator", estimator_id, "--url", url, "--quiet", "--store"])
        assert "WARNING bowl:" in capsys.readouterr().out

    def test_the_readme_variable_brdf_gives_the_url(self, root, server, monkeypatch, capsys):
        url, estimator_id = server
        monkeypatch.delenv("BRDF_URL", raising=False)
        monkeypatch.setenv("BRDF", url)  # as the README's quickstart sets it
        assert main([str(root), "--estimator", estimator_id, "--quiet"]) == 1
        assert "objects done: 2" in capsys.readouterr().out
        monkeypatch.setenv("BRDF_URL", f"http://127.0.0.1:{free_port()}")  # BRDF_URL wins
        assert main([str(root), "--estimator", estimator_id, "--quiet", "--retries", "0"]) == 2

    def test_a_12_character_prefix_is_resolved(self, root, server, capsys):
        url, estimator_id = server
        prefix = estimator_id[:12]  # the form in output file names
        status = main([str(root), "--estimator", prefix, "--url", url, "--quiet"])
        assert status == 1  # short and muddled, as with the full id
        assert "objects done: 2" in capsys.readouterr().out
        assert (root / "vase" / output_name(estimator_id, "npy")).exists()

    def test_an_unknown_estimator_stops_before_any_folder(self, root, server, capsys):
        url, _ = server
        for unknown in ("0123456789ab", UNKNOWN_ESTIMATOR_ID):
            status = main([str(root), "--estimator", unknown, "--url", url, "--quiet"])
            captured = capsys.readouterr()
            assert status == 2
            assert unknown in captured.err and "no folder was uploaded" in captured.err
            assert "FAILED" not in captured.out  # not one 404 per folder
            assert not list(root.glob("*/brdf-*"))

    def test_relight_decodes_to_arrays_as_the_readme_says(self, kind_server, kind_scene):
        scene, (url, estimator_id) = kind_scene, kind_server
        targets = [{"distant": {"theta_deg": 30}}, {"distant": {"theta_deg": 50}}]
        if scene.hemisphere:
            targets = [{"directional": {"direction": d}} for d in ([0, 0, 1], [0.3, -0.2, 0.93])]
        with BRDFClient(url, retries=0) as client:
            one = client.relight(estimator_id, list(scene.raw), targets[:1]).decode()
            two = client.relight(estimator_id, list(scene.raw), targets).decode()
            tiff = client.relight(estimator_id, list(scene.raw), targets, format="tiff")
            flat = client.relight(
                estimator_id, list(scene.raw), targets, dark=scene.dark,
                white=list(scene.white), format="npy",
            ).decode()  # fmt: skip
            matrix = client.estimator_matrix_json(estimator_id)
        # the relit values: h_new (W v + b) of the flat-fielded stack, h_new by `models`
        W, b = np.asarray(matrix["W"]), np.asarray(matrix["b"])
        v = _flat_fielded(scene)
        expected = np.stack([v @ (_h_new(scene, t) @ W) + _h_new(scene, t) @ b for t in targets])
        assert flat.shape == expected.shape
        scale = float(np.abs(expected).max())
        assert_allclose(flat, expected, rtol=2e-5, atol=2e-5 * scale)
        assert isinstance(one, np.ndarray) and one.dtype == np.uint16
        assert one.shape == scene.raw.shape[1:3]
        assert sorted(two) == ["target_01.png", "target_02.png"]
        assert all(isinstance(image, np.ndarray) for image in two.values())
        assert tiff.decode().shape == (2, *scene.raw.shape[1:3])
