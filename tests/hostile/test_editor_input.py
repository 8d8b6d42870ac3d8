"""The editor on numbers beyond float range and on requests its HTTP server answers itself:
a 400 naming the field, a status line and the security headers on every answer, and never a
traceback on the server's stderr."""

from __future__ import annotations

import json
import socket

import pytest

from tests.editor.conftest import (  # noqa: F401  (fixtures)
    GOLD,
    Client,
    editor_asset,
)

HUGE = "1" + "0" * 400  # a JSON integer: Python reads it, float() cannot


@pytest.fixture(scope="module")
def server(editor_asset, tmp_path_factory):  # noqa: F811
    from brdf_usd.editor import EditorServer
    from tests.usd.assets import copy_asset

    stage = copy_asset(editor_asset, tmp_path_factory.mktemp("input") / "asset")
    with EditorServer(str(stage), material=GOLD, size=32) as s:
        yield s


@pytest.fixture(scope="module")
def client(server) -> Client:
    return Client(server.url)


@pytest.mark.parametrize("route, body, field", [
    ("/api/preview", f'{{"prim": "{GOLD}", "set": {{"roughness": {HUGE}}}}}', "set.roughness"),
    ("/api/preview", f'{{"prim": "{GOLD}", "set": {{"specular": [{HUGE}, 0, 0]}}}}',
     "set.specular[0]"),
    ("/api/preview", f'{{"prim": "{GOLD}", "hue": {{"specular": -{HUGE}}}}}', "hue.specular"),
    ("/api/preview", f'{{"prim": "{GOLD}", "blend": {HUGE}}}', "blend"),
    ("/api/check", f'{{"prim": "{GOLD}", "theta_i": {HUGE}}}', "theta_i"),
])
def test_a_huge_integer_is_a_400_naming_the_field(client, capfd, route, body, field):
    status, data = client.post(route, raw=body.encode())
    assert status == 400, data
    assert field in data["error"] and "range" in data["error"]
    assert "Traceback" not in capfd.readouterr().err


def _raw(server, request: bytes) -> tuple[str, dict[str, str]]:
    """Send raw bytes; the status line and headers of the answer."""
    with socket.create_connection(("127.0.0.1", server.port), timeout=30) as s:
        s.sendall(request)
        data = b""
        while b"\r\n\r\n" not in data:
            chunk = s.recv(65536)
            if not chunk:
                break
            data += chunk
    head = data.split(b"\r\n\r\n", 1)[0].decode("latin-1").split("\r\n")
    headers = {}
    for line in head[1:]:
        k, _, v = line.partition(":")
        headers[k.strip().lower()] = v.strip()
    return head[0], headers


def _host(server) -> bytes:
    return f"Host: 127.0.0.1:{server.port}\r\n".encode()


@pytest.mark.parametrize("name, request_bytes", [
    ("OPTIONS", lambda h: b"OPTIONS / HTTP/1.1\r\n" + h + b"\r\n"),
    ("PUT", lambda h: b"PUT /api/save HTTP/1.1\r\n" + h + b"Content-Length: 0\r\n\r\n"),
    ("malformed", lambda h: b"GARBAGE\r\n\r\n"),
    ("bad version", lambda h: b"GET / HTTP/9.9\r\n" + h + b"\r\n"),
    ("431", lambda h: b"GET / HTTP/1.1\r\n" + h
     + b"".join(f"X-{i}: {i}\r\n".encode() for i in range(150)) + b"\r\n"),
    ("long line", lambda h: b"GET /" + b"a" * 70000 + b" HTTP/1.1\r\n" + h + b"\r\n"),
])
def test_answers_of_the_http_server_itself_carry_the_security_headers(server, capfd, name,
                                                                      request_bytes):
    status, headers = _raw(server, request_bytes(_host(server)))
    assert status.startswith("HTTP/1.") and status.split()[1][0] in "45", status
    assert headers.get("x-frame-options") == "DENY", (status, headers)
    assert "frame-ancestors 'none'" in headers.get("content-security-policy", "")
    assert headers.get("x-content-type-options") == "nosniff"
    assert headers.get("content-type") == "application/json"
    assert "Traceback" not in capfd.readouterr().err


def test_a_normal_error_still_answers_json(client):
    status, data = client.post("/api/preview", raw=json.dumps({"prim": 3}).encode())
    assert status == 400 and "error" in data
