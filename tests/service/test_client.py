"""Tests of `brdf_client.client`: the typed client against the real application and real sockets.

- Against the application: the service runs in uvicorn on a loopback port in a thread
  (no mocks); every client method is driven over HTTP, data and errors checked.
- Transport behaviour (retries, backoff, error mapping of non-problem bodies, the API key
  header): a tiny real HTTP server on loopback that answers from a script.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np
import pytest
import uvicorn
from numpy.testing import assert_allclose, assert_array_equal

from brdf_client.client import (
    NPY_MEDIA_TYPE,
    BRDFClient,
    ClientError,
    ServiceUnreachableError,
    decode_npy,
    encode_npy,
)

#: float64 round-off of one GEMM over m = 7 terms, relative.
GEMM_RTOL = 1e-12
#: float32 products (the service keeps float32 in float32), relative.
FLOAT32_RTOL = 1e-5
#: Bound on any wait for a thread or server to start or stop, seconds.
STARTUP_TIMEOUT_S = 20.0

#: Seven source arrays of five point sources 0.17 cm apart, 10 cm away (the patent's rig).
CENTRES_DEG = (10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0)


def rig_definition(label: str = "client test rig") -> dict:
    """The patent's rig: 7 source arrays, view at 45 degrees, 2-degree grid over 0..88."""
    return {
        "label": label,
        "view_deg": 45.0,
        "angles_deg": {"start": 0, "stop": 88, "step": 2},
        "sensitivity": 1.0,
        "illuminations": [
            {"source_array": {"centre_deg": centre, "distance_cm": 10.0, "count": 5}}
            for centre in CENTRES_DEG
        ],
    }


WARD_GRID = {
    "rho_d": [0.1, 0.3, 0.5, 0.7],
    "rho_s": [0.05, 0.2, 0.4],
    "alpha": [0.1, 0.2, 0.3],
}


def wiener_request() -> dict:
    """A Wiener estimator trained on a Ward parameter grid with 2 % relative noise."""
    return {
        "method": "wiener",
        "samples": {"model": "ward", "parameters": WARD_GRID},
        "noise": {"relative": 0.02},
    }


# -- the application on a loopback port ----------------------------------------------------


class _ThreadedServer(uvicorn.Server):
    def install_signal_handlers(self) -> None:  # a thread cannot install them
        pass


@pytest.fixture(scope="module")
def base_url(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """URL of the real application served by uvicorn on a free loopback port."""
    from service.app import create_app
    from service.settings import Settings

    data_dir: Path = tmp_path_factory.mktemp("client-data")
    app = create_app(Settings(data_dir=data_dir))
    # uvicorn serves on this already bound socket: no window in which another process
    # could take a port picked as free and closed again
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    server = _ThreadedServer(uvicorn.Config(app, log_level="warning", lifespan="on"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError("uvicorn did not start on loopback")
        time.sleep(0.02)
    yield f"http://127.0.0.1:{port}"
    server.should_exit = True
    thread.join(STARTUP_TIMEOUT_S)
    sock.close()


@pytest.fixture
def client(base_url: str) -> Iterator[BRDFClient]:
    with BRDFClient(base_url, retries=0) as brdf_client:
        yield brdf_client


@pytest.fixture(scope="module")
def trained(base_url: str) -> tuple[str, str]:
    """(rig id, estimator id) of the patent's rig and a Wiener estimator."""
    with BRDFClient(base_url) as brdf_client:
        rig = brdf_client.register_rig(rig_definition())
        estimator = brdf_client.train_estimator(rig.id, wiener_request())
    return rig.id, estimator.id


class TestHealth:
    def test_health_and_ready(self, client: BRDFClient) -> None:
        assert client.health() == {"status": "ok"}
        assert client.ready() == {"status": "ok"}


class TestRigs:
    def test_register_is_idempotent(self, client: BRDFClient) -> None:
        first = client.register_rig(rig_definition("first label"))
        again = client.register_rig(rig_definition("another label"))
        assert again.id == first.id
        assert again.created is False
        assert first.body["id"] == first.id

    def test_new_rig_is_created(self, client: BRDFClient) -> None:
        definition = rig_definition()
        definition["view_deg"] = 30.0
        stored = client.register_rig(definition)
        assert stored.created is True
        assert client.get_rig(stored.id)["id"] == stored.id
        client.delete_rig(stored.id)
        with pytest.raises(ClientError) as caught:
            client.get_rig(stored.id)
        assert caught.value.status == 404

    def test_list_contains_the_rig(self, client: BRDFClient, trained: tuple[str, str]) -> None:
        rig_id, _ = trained
        page = client.list_rigs(limit=100, offset=0)
        assert rig_id in {item["id"] for item in page["items"]}

    def test_system_matrix_over_npy(self, client: BRDFClient, trained: tuple[str, str]) -> None:
        rig_id, _ = trained
        H = client.system_matrix(rig_id)
        assert H.dtype == np.float64
        assert H.shape == (len(CENTRES_DEG), 45)
        assert np.all(H >= 0)
        # each row carries the rays of one illumination: never empty
        assert np.all(H.sum(axis=1) > 0)

    def test_unknown_rig_is_a_problem(self, client: BRDFClient) -> None:
        with pytest.raises(ClientError) as caught:
            client.get_rig("0" * 64)
        error = caught.value
        assert error.status == 404
        assert error.problem["status"] == 404
        assert error.title
        assert error.detail

    def test_ray_off_grid_is_422(self, client: BRDFClient) -> None:
        definition = rig_definition()
        definition["illuminations"].append({"source_array": {"centre_deg": -30.0}})
        with pytest.raises(ClientError) as caught:
            client.register_rig(definition)
        assert caught.value.status == 422
        assert caught.value.detail

    def test_rig_with_estimators_needs_cascade(self, client: BRDFClient) -> None:
        definition = rig_definition()
        definition["sensitivity"] = 2.0
        rig = client.register_rig(definition)
        estimator = client.train_estimator(rig.id, wiener_request())
        with pytest.raises(ClientError) as caught:
            client.delete_rig(rig.id)
        assert caught.value.status == 409
        client.delete_rig(rig.id, cascade=True)
        with pytest.raises(ClientError) as caught:
            client.get_estimator(estimator.id)
        assert caught.value.status == 404


class TestSimulate:
    def test_noise_free_brdfs_match_the_system_matrix(
        self, client: BRDFClient, trained: tuple[str, str]
    ) -> None:
        rig_id, _ = trained
        H = client.system_matrix(rig_id)
        # constant BRDFs are linear in the binned and the ray-exact model alike
        rho = np.array([[1.0] * 45, [0.25] * 45])
        pixels = client.simulate(rig_id, {"brdfs": rho.tolist()})
        assert pixels.shape == (2, len(CENTRES_DEG))
        assert_allclose(pixels, rho @ H.T, rtol=1e-9)

    def test_json_equals_npy(self, client: BRDFClient, trained: tuple[str, str]) -> None:
        rig_id, _ = trained
        request = {"model": "ward", "parameters": WARD_GRID, "noise": {"sigma": 0.01}, "seed": 2}
        body = client.simulate_json(rig_id, request)
        pixels = client.simulate(rig_id, request)
        assert pixels.dtype == np.float64
        assert pixels.shape == (4 * 3 * 3, len(CENTRES_DEG))
        # the same seed gives the same noise; JSON carries float64 exactly
        assert_array_equal(np.asarray(body["pixels"]), pixels)


class TestEstimators:
    def test_train_is_idempotent(self, client: BRDFClient, trained: tuple[str, str]) -> None:
        rig_id, estimator_id = trained
        again = client.train_estimator(rig_id, wiener_request())
        assert again.id == estimator_id
        assert again.created is False

    def test_read_and_list(self, client: BRDFClient, trained: tuple[str, str]) -> None:
        rig_id, estimator_id = trained
        body = client.get_estimator(estimator_id)
        assert body["id"] == estimator_id
        assert body["method"] == "wiener"
        page = client.list_estimators(rig_id)
        assert estimator_id in {item["id"] for item in page["items"]}

    def test_matrix_over_npy(self, client: BRDFClient, trained: tuple[str, str]) -> None:
        _, estimator_id = trained
        W = client.estimator_matrix(estimator_id)
        assert W.shape == (45, len(CENTRES_DEG))
        assert W.dtype == np.float64

    def test_unknown_method_is_422(self, client: BRDFClient, trained: tuple[str, str]) -> None:
        rig_id, _ = trained
        request = wiener_request() | {"method": "telepathy"}
        with pytest.raises(ClientError) as caught:
            client.train_estimator(rig_id, request)
        assert caught.value.status == 422

    def test_npy_samples_train_the_same_estimator_as_json(
        self, client: BRDFClient, trained: tuple[str, str]
    ) -> None:
        rig_id, _ = trained
        angles = np.asarray(client.get_rig(rig_id)["angles_deg"])
        # Lambert-plus-lobe shapes, one per row; a non-contiguous view goes as JSON too
        rng = np.random.default_rng(8)
        lobes = np.exp(-(((angles - 45.0) / rng.uniform(3.0, 15.0, (40, 1))) ** 2))
        brdfs = rng.uniform(0.05, 0.9, (40, 1)) + rng.uniform(0.0, 2.0, (40, 1)) * lobes
        noise = {"relative": 0.02}
        from_npy = client.train_estimator_from_brdfs(rig_id, brdfs, "wiener", noise)
        from_json = client.train_estimator(
            rig_id,
            {"method": "wiener", "samples": {"brdfs": brdfs.T.copy().T}, "noise": noise},
        )
        assert from_json.id == from_npy.id
        assert from_npy.body["summary"]["sample_count"] == 40
        assert_allclose(
            client.estimator_matrix(from_npy.id),
            client.estimator_matrix(from_json.id),
            rtol=GEMM_RTOL,
        )

    def test_npy_training_noise_forms(self, client: BRDFClient) -> None:
        with pytest.raises(ValueError, match="covariance"):
            client.train_estimator_from_brdfs("r", np.ones((2, 3)), noise={"covariance": [[1]]})

    def test_delete(self, client: BRDFClient, trained: tuple[str, str]) -> None:
        rig_id, _ = trained
        estimator = client.train_estimator(rig_id, wiener_request() | {"noise": {"sigma": 0.01}})
        client.delete_estimator(estimator.id)
        with pytest.raises(ClientError) as caught:
            client.delete_estimator(estimator.id)
        assert caught.value.status == 404


class TestEstimate:
    def test_npy_is_one_matrix_product(self, client: BRDFClient, trained: tuple[str, str]) -> None:
        _, estimator_id = trained
        W = client.estimator_matrix(estimator_id)
        v = np.random.default_rng(3).uniform(0.0, 0.05, size=(500, len(CENTRES_DEG)))
        rho_hat = client.estimate(estimator_id, v)
        assert rho_hat.shape == (500, 45)
        assert rho_hat.dtype == np.float64
        assert_allclose(rho_hat, v @ W.T, rtol=GEMM_RTOL, atol=1e-15)

    def test_float32_stays_float32(self, client: BRDFClient, trained: tuple[str, str]) -> None:
        _, estimator_id = trained
        v = np.random.default_rng(4).uniform(0.0, 0.05, size=(20, len(CENTRES_DEG)))
        rho32 = client.estimate(estimator_id, v.astype(np.float32))
        assert rho32.dtype == np.float32
        assert_allclose(rho32, client.estimate(estimator_id, v), rtol=FLOAT32_RTOL, atol=1e-6)

    def test_json_equals_npy(self, client: BRDFClient, trained: tuple[str, str]) -> None:
        _, estimator_id = trained
        v = np.random.default_rng(5).uniform(0.0, 0.05, size=(8, len(CENTRES_DEG)))
        body = client.estimate_json(estimator_id, v)
        assert body["estimator_id"] == estimator_id
        assert len(body["angles_deg"]) == 45
        assert_allclose(np.asarray(body["brdf"]), client.estimate(estimator_id, v), rtol=1e-12)

    def test_wrong_pixel_length_names_m(self, client: BRDFClient, trained: tuple[str, str]) -> None:
        _, estimator_id = trained
        with pytest.raises(ClientError) as caught:
            client.estimate(estimator_id, np.ones((3, len(CENTRES_DEG) + 1)))
        assert caught.value.status == 422
        assert str(len(CENTRES_DEG)) in caught.value.detail

    def test_nan_is_422(self, client: BRDFClient, trained: tuple[str, str]) -> None:
        _, estimator_id = trained
        v = np.ones((2, len(CENTRES_DEG)))
        v[1, 3] = np.nan
        with pytest.raises(ClientError) as caught:
            client.estimate(estimator_id, v)
        assert caught.value.status == 422

    def test_unknown_estimator_is_404(self, client: BRDFClient) -> None:
        with pytest.raises(ClientError) as caught:
            client.estimate("f" * 64, np.ones((1, len(CENTRES_DEG))))
        assert caught.value.status == 404
        assert caught.value.problem.get("type")


# -- transport: a scripted loopback server -------------------------------------------------


#: A scripted answer: (status, headers, body), or None to drop the connection.
Answer = tuple[int, dict[str, str], bytes] | None


class _Script:
    """Answers to give in order (the last one repeats) and the requests seen."""

    def __init__(self, answers: list[Answer]) -> None:
        self.answers = answers
        self.seen: list[dict[str, str]] = []
        self.bodies: list[bytes] = []
        self.lock = threading.Lock()

    def next(self, headers: dict[str, str], body: bytes) -> Answer:
        with self.lock:
            self.seen.append(headers)
            self.bodies.append(body)
            index = min(len(self.seen) - 1, len(self.answers) - 1)
            return self.answers[index]


@pytest.fixture
def scripted() -> Iterator[tuple[str, _Script]]:
    """A loopback HTTP server answering from `_Script`; None means: drop the connection."""
    script = _Script([])

    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"

        def _answer(self) -> None:
            body = self.rfile.read(int(self.headers.get("Content-Length", 0)))
            answer = script.next({key.lower(): value for key, value in self.headers.items()}, body)
            if answer is None:
                self.close_connection = True
                return
            status, headers, body = answer
            self.send_response(status)
            for key, value in headers.items():
                self.send_header(key, value)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        do_GET = do_POST = do_DELETE = _answer  # noqa: N815

        def log_message(self, format: str, *args: object) -> None:  # quiet
            pass

    server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=server.serve_forever, args=(0.01,), daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}", script
    server.shutdown()
    server.server_close()
    thread.join(STARTUP_TIMEOUT_S)


JSON_OK = (200, {"Content-Type": "application/json"}, b'{"status": "ok"}')
UNAVAILABLE = (
    503,
    {"Content-Type": "application/problem+json"},
    b'{"type": "about:blank", "title": "Service Unavailable", "status": 503, '
    b'"detail": "storage is not open yet"}',
)


class TestRetries:
    def test_503_is_retried_until_it_succeeds(self, scripted: tuple[str, _Script]) -> None:
        url, script = scripted
        script.answers = [UNAVAILABLE, UNAVAILABLE, UNAVAILABLE, JSON_OK]
        with BRDFClient(url, retries=3, backoff=0.001) as client:
            assert client.health() == {"status": "ok"}
        assert len(script.seen) == 4

    def test_retries_are_bounded(self, scripted: tuple[str, _Script]) -> None:
        url, script = scripted
        script.answers = [UNAVAILABLE]
        with BRDFClient(url, retries=2, backoff=0.001) as client, pytest.raises(ClientError) as c:
            client.ready()
        assert len(script.seen) == 3
        assert c.value.status == 503
        assert c.value.detail == "storage is not open yet"

    def test_no_retries_means_one_attempt(self, scripted: tuple[str, _Script]) -> None:
        url, script = scripted
        script.answers = [UNAVAILABLE, JSON_OK]
        with BRDFClient(url, retries=0) as client, pytest.raises(ClientError):
            client.health()
        assert len(script.seen) == 1

    def test_other_errors_are_not_retried(self, scripted: tuple[str, _Script]) -> None:
        url, script = scripted
        problem = (
            b'{"type": "https://brdf.example/problems/not-found", "title": "Rig not found", '
            b'"status": 404, "detail": "no rig abc", "rig_id": "abc"}'
        )
        script.answers = [(404, {"Content-Type": "application/problem+json"}, problem)]
        with BRDFClient(url, retries=3, backoff=0.001) as client, pytest.raises(ClientError) as c:
            client.get_rig("abc")
        assert len(script.seen) == 1
        error = c.value
        assert (error.status, error.title, error.detail) == (404, "Rig not found", "no rig abc")
        assert error.type == "https://brdf.example/problems/not-found"
        assert error.problem["rig_id"] == "abc"
        assert "404" in str(error)

    def test_dropped_connection_is_retried(self, scripted: tuple[str, _Script]) -> None:
        url, script = scripted
        script.answers = [None, JSON_OK]
        with BRDFClient(url, retries=1, backoff=0.001) as client:
            assert client.health() == {"status": "ok"}
        assert len(script.seen) == 2

    def test_dropped_delete_is_not_repeated(self, scripted: tuple[str, _Script]) -> None:
        # the dropped DELETE may have been applied: a repeat would answer 404 for a success
        url, script = scripted
        script.answers = [None, (204, {}, b"")]
        client = BRDFClient(url, retries=3, backoff=0.001)
        with client, pytest.raises(ServiceUnreachableError, match="may have been applied"):
            client.delete_rig("r1")
        assert len(script.seen) == 1

    def test_refused_delete_is_retried(self, scripted: tuple[str, _Script]) -> None:
        url, script = scripted
        script.answers = [UNAVAILABLE, (204, {}, b"")]
        with BRDFClient(url, retries=1, backoff=0.001) as client:
            client.delete_estimator("e1")
        assert len(script.seen) == 2

    def test_retried_upload_resends_the_whole_file(
        self, scripted: tuple[str, _Script], tmp_path: Path
    ) -> None:
        url, script = scripted
        stack = tmp_path / "stack.tif"
        content = bytes(range(256)) * 4096  # 1 MiB, bigger than httpx's 64 KiB chunks
        stack.write_bytes(content)
        npy = (200, {"Content-Type": NPY_MEDIA_TYPE}, encode_npy(np.zeros((2, 2, 3))))
        script.answers = [UNAVAILABLE, npy]
        with BRDFClient(url, retries=1, backoff=0.001) as client:
            result = client.estimate_images("e1", stack, dark=np.zeros((2, 2)))
        assert_array_equal(result.decode(), np.zeros((2, 2, 3)))
        # the same parts again (each request has its own multipart boundary)
        first, second = (
            body.replace(headers["content-type"].split("boundary=")[1].encode(), b"BOUNDARY")
            for body, headers in zip(script.bodies, script.seen, strict=True)
        )
        assert first == second
        assert content in first
        assert b'name="images"; filename="stack.tif"' in first
        assert b'name="dark"; filename="dark_01.npy"' in first
        assert b'name="format"' in first
        # streamed from disk with a known length (no chunked encoding)
        assert int(script.seen[0]["content-length"]) == len(script.bodies[0])

    def test_retry_after_is_honoured(self, scripted: tuple[str, _Script]) -> None:
        url, script = scripted
        status, headers, body = UNAVAILABLE
        script.answers = [(status, headers | {"Retry-After": "0.3"}, body), JSON_OK]
        with BRDFClient(url, retries=1, backoff=0.001) as client:
            started = time.monotonic()
            client.health()
            waited = time.monotonic() - started
        # Retry-After wins over the much shorter backoff (a lower bound, not a timing test)
        assert waited >= 0.3

    def test_unreachable_after_bounded_attempts(self) -> None:
        # bound but not listening: connections are refused, and the port stays ours
        with socket.socket() as sock:
            sock.bind(("127.0.0.1", 0))
            client = BRDFClient(f"http://127.0.0.1:{sock.getsockname()[1]}", retries=2, backoff=0)
            with client, pytest.raises(ServiceUnreachableError, match="after 3 attempts"):
                client.health()


class TestWire:
    def test_api_key_is_sent_as_bearer(self, scripted: tuple[str, _Script]) -> None:
        url, script = scripted
        script.answers = [JSON_OK]
        with BRDFClient(url, api_key="s3cret") as client:
            client.health()
        assert script.seen[0]["authorization"] == "Bearer s3cret"

    def test_no_key_no_header(self, scripted: tuple[str, _Script]) -> None:
        url, script = scripted
        script.answers = [JSON_OK]
        with BRDFClient(url) as client:
            client.health()
        assert "authorization" not in script.seen[0]

    def test_non_problem_error_body(self, scripted: tuple[str, _Script]) -> None:
        url, script = scripted
        script.answers = [(502, {"Content-Type": "text/plain"}, b"upstream exploded")]
        with BRDFClient(url, retries=0) as client, pytest.raises(ClientError) as caught:
            client.health()
        assert caught.value.status == 502
        assert caught.value.title == "Bad Gateway"
        assert caught.value.detail == "upstream exploded"
        assert caught.value.problem == {}

    def test_npy_request_headers(self, scripted: tuple[str, _Script]) -> None:
        url, script = scripted
        brdf = np.arange(6, dtype=np.float64).reshape(2, 3)
        script.answers = [(200, {"Content-Type": NPY_MEDIA_TYPE}, encode_npy(brdf))]
        with BRDFClient(url) as client:
            assert_array_equal(client.estimate("e1", np.ones((2, 7))), brdf)
        assert script.seen[0]["content-type"] == NPY_MEDIA_TYPE
        assert script.seen[0]["accept"] == NPY_MEDIA_TYPE

    def test_npy_expected_but_json_received(self, scripted: tuple[str, _Script]) -> None:
        url, script = scripted
        script.answers = [JSON_OK]
        with BRDFClient(url) as client, pytest.raises(ClientError, match="x-npy"):
            client.system_matrix("r1")

    def test_npy_round_trip_keeps_dtype_and_shape(self) -> None:
        for array in (np.arange(12.0).reshape(3, 4), np.ones((2, 1, 5), dtype=np.float32)):
            decoded = decode_npy(encode_npy(array))
            assert decoded.dtype == array.dtype
            assert_array_equal(decoded, array)

    def test_pickled_npy_is_refused(self) -> None:
        import io

        buffer = io.BytesIO()
        np.save(buffer, np.array([{"a": 1}], dtype=object), allow_pickle=True)
        with pytest.raises(ValueError):
            decode_npy(buffer.getvalue())

    def test_invalid_construction(self) -> None:
        with pytest.raises(ValueError, match="retries"):
            BRDFClient("http://127.0.0.1:1", retries=-1)
        with pytest.raises(ValueError, match="backoff"):
            BRDFClient("http://127.0.0.1:1", backoff=-0.5)
