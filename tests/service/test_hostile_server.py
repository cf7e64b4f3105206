"""Hostile input against the real server process (issue 8), over loopback.

One server (``python -m service``, one worker, API keys for writes, short body timeouts)
takes the issue's hostile inputs one after another: a TIFF whose page chain loops, JSON
nested 1000 deep in a form field, a subnormal grid step, a simulation of 10^6 x 2000
values, partial bodies that stall, clients that drop mid-body, an unauthenticated write
announcing a large body. After each, the next ordinary request must be answered within a
second (the client's timeout), and at the end the server's resident memory must stay
under `RSS_BOUND_BYTES`. A second server with two workers checks that a delete answered
by one worker holds in the other (item 4).
"""

from __future__ import annotations

import io
import json
import socket
import struct
import time
from collections.abc import Iterator
from pathlib import Path
from typing import IO

import httpx
import numpy as np
import psutil
import pytest
import tifffile

from harness.process import ServerProcess
from tests.service.conftest import SMALL_RIG, WIENER_REQUEST

pytestmark = pytest.mark.slow

KEY = "hostile-server-test-key"
AUTH = {"Authorization": f"Bearer {KEY}"}
#: Idle pause after which a partial body is refused (BRDF_BODY_IDLE_TIMEOUT_S).
IDLE_TIMEOUT_S = 1.0
#: The next ordinary request after a hostile one must be answered within this.
NEXT_REQUEST_TIMEOUT_S = 1.0
#: Resident memory of the server process after every hostile input (it idles at ~150 MB).
RSS_BOUND_BYTES = 1 << 30
#: Clients that drop mid-body.
DROPS = 20


class Server:
    """A running server with its log, and helpers to poke it."""

    def __init__(self, process: ServerProcess, log: IO[bytes]) -> None:
        self.process = process
        self.log = log
        self.url = process.url
        self.http = httpx.Client(base_url=self.url, timeout=30.0)

    def ordinary(self) -> None:
        """An ordinary request, answered within `NEXT_REQUEST_TIMEOUT_S` (or it raises)."""
        with httpx.Client(base_url=self.url, timeout=NEXT_REQUEST_TIMEOUT_S) as fresh:
            assert fresh.get("/v1/health").status_code == 200

    def rss(self) -> int:
        process = psutil.Process(self.process.process.pid)
        return sum(p.memory_info().rss for p in [process, *process.children(recursive=True)])

    def raw(self, head: bytes, body: bytes = b"") -> socket.socket:
        sock = socket.create_connection((self.process.host, self.process.port), timeout=30)
        sock.sendall(head + body)
        return sock

    def log_text(self) -> str:
        self.log.flush()
        self.log.seek(0)
        return self.log.read().decode(errors="replace")


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    root = tmp_path_factory.mktemp("hostile")
    env = {
        "BRDF_API_KEYS": KEY,
        "BRDF_BODY_IDLE_TIMEOUT_S": str(IDLE_TIMEOUT_S),
        "BRDF_BODY_TIMEOUT_S": "20",
    }
    with (
        (root / "server.log").open("w+b") as log,
        # start-up imports SciPy and the app: ~6 s of CPU, over 30 s on a loaded machine
        ServerProcess(
            root / "data", env=env, log=log, log_level="warning", ready_timeout_s=120.0
        ) as process,
    ):
        yield Server(process, log)


@pytest.fixture(scope="module")
def estimator(server: Server) -> str:
    rig = server.http.post("/v1/rigs", json=SMALL_RIG, headers=AUTH).json()["id"]
    response = server.http.post(f"/v1/rigs/{rig}/estimators", json=WIENER_REQUEST, headers=AUTH)
    assert response.status_code == 201, response.text
    return response.json()["id"]


def _cyclic_tiff() -> bytes:
    """A 4 x 4 16-bit single-strip TIFF whose next-page link points back at its page."""
    buffer = io.BytesIO()
    tifffile.imwrite(buffer, np.zeros((4, 4), np.uint16), metadata=None)
    data = bytearray(buffer.getvalue())
    (first,) = struct.unpack_from("<I", data, 4)
    (entries,) = struct.unpack_from("<H", data, first)
    struct.pack_into("<I", data, first + 2 + 12 * entries, first)
    return bytes(data)


def _status_line(sock: socket.socket) -> bytes:
    data = b""
    while b"\r\n" not in data:
        chunk = sock.recv(4096)
        if not chunk:
            break
        data += chunk
    return data.split(b"\r\n")[0]


class TestHostileInputs:
    @pytest.mark.parametrize("path", ["estimate/images", "relight"])
    def test_cyclic_tiff(self, server: Server, estimator: str, path: str) -> None:
        data = {"targets": '[{"distant": {"theta_deg": 20}}]'} if path == "relight" else {}
        response = server.http.post(
            f"/v1/estimators/{estimator}/{path}",
            files={"images": ("loop.tif", _cyclic_tiff(), "image/tiff")},
            data=data,
            timeout=10.0,
        )
        assert response.status_code == 400, response.text
        assert "loops" in response.json()["detail"]
        server.ordinary()

    def test_deeply_nested_form_field(self, server: Server, estimator: str) -> None:
        response = server.http.post(
            f"/v1/estimators/{estimator}/relight",
            files={"images": ("s.npy", b"\x93NUMPY")},
            data={"targets": "[" * 1000 + "]" * 1000},
        )
        assert response.status_code == 422, response.text
        server.ordinary()

    def test_subnormal_grid_step(self, server: Server) -> None:
        body = {
            "view_deg": 45,
            "angles_deg": {"start": 0, "stop": 2, "step": 1e-308},
            "illuminations": [{"distant": {"theta_deg": 10}}],
        }
        response = server.http.post("/v1/rigs", json=body, headers=AUTH)
        assert response.status_code == 413, response.text
        server.ordinary()

    def test_simulation_too_large(self, server: Server) -> None:
        rig = {**SMALL_RIG, "angles_deg": {"start": -89, "stop": 89, "step": 0.1}}
        rig_id = server.http.post("/v1/rigs", json=rig, headers=AUTH).json()["id"]
        values = [0.001 * i for i in range(100)]
        body = {"model": "ward", "parameters": {"rho_d": values, "rho_s": values, "alpha": values}}
        response = server.http.post(f"/v1/rigs/{rig_id}/simulate", json=body)
        assert response.status_code == 413, response.text
        server.ordinary()

    def test_stalled_bodies_are_cut_off(self, server: Server, estimator: str) -> None:
        head = (
            f"POST /v1/estimators/{estimator}/estimate HTTP/1.1\r\nHost: t\r\n"
            "Content-Type: application/json\r\nContent-Length: 100000\r\n\r\n"
        ).encode()
        sockets = [server.raw(head, b'{"pixels": [[1') for _ in range(50)]
        server.ordinary()  # while 50 bodies stall
        try:
            for sock in sockets:
                assert b" 408 " in _status_line(sock) + b" "
        finally:
            for sock in sockets:
                sock.close()
        server.ordinary()

    def test_unauthenticated_write_is_refused_before_its_body(self, server: Server) -> None:
        head = (
            b"POST /v1/rigs HTTP/1.1\r\nHost: t\r\nContent-Type: application/json\r\n"
            b"Content-Length: 50000000\r\n\r\n"
        )
        with server.raw(head) as sock:  # not one byte of the 50 MB body is sent
            assert b" 401 " in _status_line(sock) + b" "
        server.ordinary()

    def test_dropped_clients_are_499_not_500(self, server: Server, estimator: str) -> None:
        head = (
            f"POST /v1/estimators/{estimator}/estimate HTTP/1.1\r\nHost: t\r\n"
            "Content-Type: application/json\r\nContent-Length: 1000\r\n\r\n"
        ).encode()
        before = _metric(server, "499")
        for _ in range(DROPS):
            server.raw(head, b'{"pixels": [[1.0, ').close()
        deadline = time.monotonic() + 10
        while _metric(server, "499") < before + DROPS and time.monotonic() < deadline:
            time.sleep(0.1)
        assert _metric(server, "499") == before + DROPS
        assert _metric(server, "500") == 0
        log = server.log_text()
        assert "Traceback" not in log
        entries = [json.loads(line) for line in log.splitlines() if line.startswith("{")]
        dropped = [entry for entry in entries if entry.get("status") == 499]
        assert len(dropped) >= DROPS and all(entry["disconnected"] for entry in dropped)
        server.ordinary()

    def test_memory_stays_bounded(self, server: Server) -> None:
        # runs last in this class: every hostile input above has been through the server
        assert server.rss() < RSS_BOUND_BYTES
        server.ordinary()


def _metric(server: Server, status: str) -> float:
    text = server.http.get("/metrics").text
    total = 0.0
    for line in text.splitlines():
        if line.startswith("brdf_http_requests_total{") and f'status="{status}"' in line:
            total += float(line.rsplit(" ", 1)[1])
    return total


def _answer(sock: socket.socket) -> tuple[bytes, dict[str, str], bytes]:
    """(status line, headers, body) of an answer that closes its connection."""
    data = b""
    while chunk := sock.recv(65536):
        data += chunk
    head, _, body = data.partition(b"\r\n\r\n")
    status, *lines = head.decode("latin-1").split("\r\n")
    headers = {name.lower(): value.strip() for name, _, value in (x.partition(":") for x in lines)}
    return status.encode(), headers, body


class TestRequestsTheParserRefuses:
    """Over-long URLs and headers, and malformed requests: problems, never text/plain."""

    @pytest.mark.parametrize(
        ("head", "status", "slug"),
        [
            (
                b"GET /v1/health?q=" + b"a" * 100_000 + b" HTTP/1.1\r\nHost: x\r\n\r\n",
                414,
                "uri-too-long",
            ),
            (b"GET /v1/rigs/" + b"b" * 9000 + b" HTTP/1.1\r\nHost: x\r\n\r\n", 414, "uri-too-long"),
            (
                b"GET /v1/health HTTP/1.1\r\nHost: x\r\nX-Big: " + b"c" * 100_000 + b"\r\n\r\n",
                431,
                "request-header-fields-too-large",
            ),
            (
                b"GET /v1/health HTTP/1.1\r\nHost: x\r\n"
                + b"".join(b"X-%d: %s\r\n" % (i, b"d" * 100) for i in range(200))
                + b"\r\n",
                431,
                "request-header-fields-too-large",
            ),
            (b"GET /v1/health HTTP/1.1\r\nHost x\r\n\r\n", 400, "malformed-request"),
        ],
        ids=["url-100k", "path-9k", "header-100k", "headers-20k", "malformed"],
    )
    def test_answered_as_problem(self, server: Server, head: bytes, status: int, slug: str) -> None:
        status_line, headers, body = _answer(server.raw(head))
        assert status_line.split()[1] == str(status).encode(), status_line
        assert headers["content-type"] == "application/problem+json"
        problem = json.loads(body)
        assert problem["status"] == status
        assert problem["type"].endswith("/" + slug)
        assert problem["detail"]
        server.ordinary()

    def test_a_long_but_allowed_url_is_served(self, server: Server) -> None:
        response = server.http.get("/v1/health", params={"q": "a" * 7000})
        assert response.status_code == 200


class TestDeleteAcrossWorkers:
    """Item 4: after a 204, no worker may serve the deleted estimator from its cache."""

    CALLS = 40

    def test_every_worker_forgets(self, tmp_path: Path) -> None:
        with ServerProcess(tmp_path / "data", workers=2) as process:
            url = process.url
            rig = httpx.post(f"{url}/v1/rigs", json=SMALL_RIG).json()["id"]
            est = httpx.post(f"{url}/v1/rigs/{rig}/estimators", json=WIENER_REQUEST).json()["id"]
            body = {"pixels": [[1.0] * 5]}
            # a new connection per call: the kernel spreads them over both workers
            for _ in range(self.CALLS):
                answer = httpx.post(f"{url}/v1/estimators/{est}/estimate", json=body)
                assert answer.status_code == 200
            assert httpx.delete(f"{url}/v1/estimators/{est}").status_code == 204
            estimates = [
                httpx.post(f"{url}/v1/estimators/{est}/estimate", json=body).status_code
                for _ in range(self.CALLS)
            ]
            matrices = [
                httpx.get(f"{url}/v1/estimators/{est}/matrix").status_code
                for _ in range(self.CALLS)
            ]
        assert estimates == [404] * self.CALLS
        assert matrices == [404] * self.CALLS
