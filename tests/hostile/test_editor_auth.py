"""The editor against other local users and hostile pages: token, cookie, Origin, framing,
nested or oversized bodies and absurd colour offsets, over plain HTTP (a real server) and in a
real browser (headless Chromium through Selenium, skipped without them)."""

from __future__ import annotations

import http.client
import json
import socket
import time
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest

from tests.editor.conftest import (  # noqa: F401  (fixtures)
    GOLD,
    Client,
    editor_asset,
    exchange,
    stage_copy,
)

#: Every page and route, as (method, path).
ROUTES = [("GET", "/"), ("GET", "/index.html"), ("GET", "/editor.js"), ("GET", "/editor.css"),
          ("GET", "/api/materials"), ("GET", f"/api/material?prim={GOLD}"),
          ("POST", "/api/preview"), ("POST", "/api/check"), ("POST", "/api/save"),
          ("POST", "/api/publish"), ("POST", "/api/quit"), ("GET", "/nothing")]
ABSURD = [("hue", 1e308), ("hue", -1e6), ("saturation", 1e308), ("saturation", -1e6),
          ("lightness", 1e308), ("lightness", -1e6)]


@pytest.fixture(scope="module")
def server(editor_asset, tmp_path_factory):  # noqa: F811
    from brdf_usd.editor import EditorServer
    from tests.usd.assets import copy_asset

    stage = copy_asset(editor_asset, tmp_path_factory.mktemp("auth") / "asset")
    with EditorServer(str(stage), material=GOLD, size=32) as s:
        yield s


@pytest.fixture(scope="module")
def client(server) -> Client:
    return Client(server.url)


def _edits_layer(server) -> bytes | None:
    path = Path(server.session.stage_path).with_name("shot.edits.usda")
    return path.read_bytes() if path.exists() else None


def _published(server) -> bool:
    """Whether anything was published (the publish output folder beside the stage)."""
    return (Path(server.session.stage_path).parent / "published").exists()


def _frame_headers_ok(headers) -> bool:
    csp = headers.get("Content-Security-Policy") or ""
    return headers.get("X-Frame-Options") == "DENY" and "frame-ancestors 'none'" in csp


@pytest.mark.parametrize(("method", "path"), ROUTES)
def test_without_the_token_every_page_and_route_answers_401(server, method, path):
    before = _edits_layer(server)
    anon = Client(server.base_url, login=False)
    body = {"prim": GOLD, "hue": {"specular": 90}} if method == "POST" else None
    status, ctype, data = anon.call(path, body, headers={"Origin": anon.base})
    assert status == 401 and ctype == "application/json", (status, data[:200])
    assert "token" in json.loads(data)["error"]
    assert not server.quit_requested.is_set() and _edits_layer(server) == before
    assert not _published(server)


@pytest.mark.parametrize(("method", "path"), ROUTES)
def test_a_wrong_token_answers_403(server, client, method, path):
    wrong = Client(server.base_url, login=False)
    body = {"prim": GOLD, "hue": {"specular": 90}} if method == "POST" else None
    forged = f"{server.cookie_name}={server.token[:-1]}{'A' if server.token[-1] != 'A' else 'B'}"
    status, _, data = wrong.call(path, body, headers={"Cookie": forged, "Origin": wrong.base})
    assert status == 403 and "wrong editor token" in json.loads(data)["error"]
    # another editor's cookie (another port) is no token for this one
    other = f"usdbrdf-editor-{server.port + 1}={server.token}"
    status, _, _ = wrong.call(path, body, headers={"Cookie": other, "Origin": wrong.base})
    assert status == 401
    assert not server.quit_requested.is_set() and not _published(server)


def test_the_printed_url_carries_the_token_once_and_trades_it_for_a_strict_cookie(server):
    from urllib.parse import parse_qs

    query = parse_qs(urlsplit(server.url).query)
    assert query["token"] == [server.token] and query["prim"] == [GOLD]
    assert len(server.token) >= 40  # token_urlsafe(32): 256 random bits
    status, headers = exchange(server.url)
    assert status == 303
    assert headers["Location"] == f"/?prim={GOLD}"  # the clean URL, prim kept
    cookie = [p.strip() for p in headers["Set-Cookie"].split(";")]
    assert cookie[0] == f"{server.cookie_name}={server.token}"
    assert {"HttpOnly", "SameSite=Strict", "Path=/"} <= set(cookie[1:])
    assert _frame_headers_ok(headers)
    # a wrong token in the URL is refused, and sets no cookie
    status, headers = exchange(server.base_url + "?token=" + "x" * 43)
    assert status == 403 and "Set-Cookie" not in headers
    c = Client(server.url)
    assert c.get("/api/materials")[0] == 200
    status, ctype, _ = c.call("/")
    assert status == 200 and ctype.startswith("text/html")


def test_tokens_differ_per_server_and_are_compared_in_constant_time(stage_copy, monkeypatch):  # noqa: F811
    import hmac

    from brdf_usd.editor import EditorServer
    from brdf_usd.editor import http as mod

    calls = []

    class Recorder:
        @staticmethod
        def compare_digest(a, b):
            calls.append((a, b))
            return hmac.compare_digest(a, b)

    monkeypatch.setattr(mod, "hmac", Recorder)
    with EditorServer(str(stage_copy), size=32) as one, EditorServer(str(stage_copy),
                                                                     size=32) as two:
        assert one.token != two.token and one.cookie_name != two.cookie_name
        assert Client(one.url).get("/api/materials")[0] == 200
        assert calls and all(b == one.token.encode() for _, b in calls)
        assert Client(two.base_url, login=False).call(
            "/api/materials", headers={"Cookie": f"{two.cookie_name}={one.token}"})[0] == 403


@pytest.mark.parametrize("origin", [None, "null", "http://evil.example",
                                    "http://127.0.0.1:1", "https://127.0.0.1"])
def test_posts_need_the_editors_own_origin(server, client, origin):
    before = _edits_layer(server)
    for path, body in (("/api/save", {"prim": GOLD, "hue": {"specular": 90}}),
                       ("/api/publish", {}), ("/api/quit", {})):
        status, data = client.post(path, body, headers={"Origin": origin})
        assert status == 403 and "Origin" in data["error"], data
    assert not server.quit_requested.is_set() and _edits_layer(server) == before
    assert not _published(server)
    assert client.get("/api/materials")[0] == 200  # a GET needs no Origin


def test_a_publish_needs_a_json_post_from_the_page(server, client):
    # a form post (what another site can send without preflight) publishes nothing
    for ctype in ("text/plain", "application/x-www-form-urlencoded", "multipart/form-data"):
        status, _, data = client.call("/api/publish", raw=b"{}", headers={"Content-Type": ctype})
        assert status == 400 and "application/json" in json.loads(data)["error"], data
    status, _, _ = client.call("/api/publish", method="GET")
    assert status == 405
    assert not _published(server)


def test_every_response_forbids_framing(server, client):
    import urllib.error
    import urllib.request

    seen = set()
    cases = [(client.headers, "/"), (client.headers, "/api/materials"),
             (client.headers, "/nothing"), (client.headers, "/api/material?prim=/nope"),
             ({}, "/"), ({"Cookie": f"{server.cookie_name}=x"}, "/")]
    for headers, path in cases:
        req = urllib.request.Request(client.base + path, headers=headers)
        try:
            with urllib.request.urlopen(req, timeout=60) as r:
                status, got = r.status, r.headers
        except urllib.error.HTTPError as e:
            status, got = e.code, e.headers
        seen.add(status)
        assert _frame_headers_ok(got), (path, status, dict(got))
        assert got.get("Referrer-Policy") == "no-referrer"
    assert seen == {200, 400, 401, 403, 404}
    status, headers = exchange(server.url)
    assert status == 303 and _frame_headers_ok(headers)


@pytest.mark.parametrize("raw", [
    b"[" * 100_000,                                      # json's own recursion limit
    b'{"a":' * 5_000 + b"1" + b"}" * 5_000,
    json.dumps({"prim": GOLD, "set": {"roughness": [[[[[[[[[[[[[[[[1]]]]]]]]]]]]]]]]}}).encode(),
])
def test_deeply_nested_json_answers_400(client, raw):
    status, data = client.post("/api/preview", raw=raw)
    assert status == 400 and "nests deeper" in data["error"], data
    assert client.get("/api/materials")[0] == 200


def _raw_post(server, cookie: str, head: dict, body: bytes = b"") -> tuple[int, dict]:
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=60)
    try:
        conn.putrequest("POST", "/api/preview")
        for k, v in {"Cookie": cookie, "Origin": server.base_url.rstrip("/"),
                     "Content-Type": "application/json", **head}.items():
            conn.putheader(k, v)
        conn.endheaders()
        if body:
            conn.send(body)
        r = conn.getresponse()
        return r.status, json.loads(r.read())
    finally:
        conn.close()


def test_request_bodies_are_bounded(server, client):
    from brdf_usd.editor.http import MAX_BODY

    status, data = _raw_post(server, client.cookie, {"Content-Length": str(MAX_BODY + 1)})
    assert status == 413 and str(MAX_BODY) in data["error"]
    status, data = _raw_post(server, client.cookie, {"Content-Length": "-5"})
    assert status == 413
    status, data = _raw_post(server, client.cookie, {"Transfer-Encoding": "chunked"},
                             b"2\r\n{}\r\n0\r\n\r\n")
    assert status == 400 and "Content-Length" in data["error"]
    # the unread body is not taken for a next request: the connection is closed
    s = socket.create_connection(("127.0.0.1", server.port), timeout=30)
    try:
        s.sendall(f"POST /api/quit HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\n"
                  f"Cookie: {client.cookie}\r\nOrigin: {client.base}\r\n"
                  "Content-Type: application/json\r\nTransfer-Encoding: chunked\r\n\r\n"
                  f"GET /api/materials HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\n"
                  f"Cookie: {client.cookie}\r\n\r\n".encode())
        reply = b""
        while chunk := s.recv(65536):
            reply += chunk
    finally:
        s.close()
    assert reply.count(b"HTTP/1.1 ") == 1 and b" 400 " in reply.split(b"\r\n")[0]
    assert client.get("/api/materials")[0] == 200


def test_a_stalled_body_does_not_hold_the_server(server, client):
    # a client that announces a body and sends nothing: the others are still served
    s = socket.create_connection(("127.0.0.1", server.port), timeout=10)
    try:
        s.sendall(f"POST /api/preview HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\n"
                  f"Cookie: {client.cookie}\r\nOrigin: {client.base}\r\n"
                  "Content-Type: application/json\r\nContent-Length: 100\r\n\r\n{".encode())
        assert client.get("/api/materials")[0] == 200
    finally:
        s.close()


@pytest.mark.parametrize(("key", "value"), ABSURD)
def test_absurd_colour_offsets_are_refused_and_never_stored(server, client, key, value):
    before = _edits_layer(server)
    for path in ("/api/preview", "/api/save"):
        status, data = client.post(path, {"prim": GOLD, key: {"specular": value}})
        assert status == 400, data
        assert "specular" in data["error"] and "outside" in data["error"], data["error"]
    assert _edits_layer(server) == before
    # a sane offset of the same kind is still taken
    sane = {"hue": 30.0, "saturation": -0.01, "lightness": -0.01}[key]
    assert client.post("/api/preview", {"prim": GOLD, key: {"specular": sane}})[0] == 200


@pytest.mark.parametrize(("key", "value"), ABSURD)
def test_the_stage_path_refuses_the_same_offsets(stage_copy, capsys, key, value):  # noqa: F811
    from brdf_usd.cli import main

    edits = stage_copy.with_name("shot.edits.usda")
    before = edits.read_bytes() if edits.exists() else None
    assert main(["edit", str(stage_copy), "--material", GOLD,
                 f"--{key}", f"specular={value!r}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("usdbrdf: error:") and "outside" in err[0]
    assert (edits.read_bytes() if edits.exists() else None) == before


# -- in a real browser ---------------------------------------------------------------------


@pytest.fixture
def browser():
    import shutil

    from tests.editor.test_browser import _browser

    driver, profile = _browser()
    try:
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


def _navigation_status(browser) -> int:
    return int(browser.execute_script(
        "return performance.getEntriesByType('navigation')[0].responseStatus"))


def test_browser_the_printed_url_opens_the_page_and_its_previews(browser, server):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    browser.get(server.url)
    body = lambda: browser.find_element(By.TAG_NAME, "body")  # noqa: E731
    WebDriverWait(browser, 60).until(
        lambda _: body().get_attribute("data-preview") == "fresh")
    assert browser.find_element(By.ID, "img-edited").get_attribute("src").startswith(
        "data:image/png;base64,")
    assert browser.find_element(By.ID, "material-title").text == GOLD
    assert not browser.find_element(By.ID, "error").is_displayed()
    # the token left the address bar, and the page's scripts cannot read the cookie
    assert "token" not in browser.current_url and browser.current_url.endswith(f"?prim={GOLD}")
    assert server.token not in browser.execute_script("return document.cookie")
    assert _navigation_status(browser) == 200


def test_browser_a_page_without_the_token_gets_401(browser, server):
    from selenium.webdriver.common.by import By

    browser.get(server.base_url)
    assert _navigation_status(browser) == 401
    assert "token" in browser.find_element(By.TAG_NAME, "body").text
    assert not browser.find_elements(By.ID, "img-edited")  # the editor's page never loaded
    browser.get(server.base_url + "?token=wrong")
    assert _navigation_status(browser) == 403


def test_browser_a_page_of_another_local_origin_cannot_drive_the_editor(browser, server,
                                                                       tmp_path):
    import functools
    import threading
    from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer

    # another local user's page on another port: the same site, so the browser sends the
    # SameSite cookie; the Origin check refuses it
    (tmp_path / "index.html").write_text("<title>elsewhere</title>")
    handler = functools.partial(SimpleHTTPRequestHandler, directory=str(tmp_path))
    other = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=other.serve_forever, daemon=True).start()
    try:
        browser.get(server.url)
        assert _navigation_status(browser) == 200
        browser.get(f"http://127.0.0.1:{other.server_address[1]}/index.html")
        before = _edits_layer(server)
        result = browser.execute_async_script(
            "const done = arguments[arguments.length - 1];"
            "const post = (p, b) => fetch(arguments[0] + p, {method: 'POST', mode: 'no-cors', "
            "credentials: 'include', headers: {'Content-Type': 'text/plain'}, body: b});"
            "post('api/save', arguments[1]).then(() => post('api/quit', '{}'))"
            ".then(() => done('sent'), e => done(String(e)));",
            server.base_url, json.dumps({"prim": GOLD, "hue": {"specular": 90}}))
        assert result == "sent"
        assert not server.quit_requested.wait(1.0) and _edits_layer(server) == before
    finally:
        other.shutdown()
        other.server_close()


def test_opened_from_another_site_the_exchange_page_moves_on_by_itself(server):
    import urllib.request

    req = urllib.request.Request(server.url, headers={"Sec-Fetch-Site": "cross-site"})
    with urllib.request.urlopen(req, timeout=60) as r:
        assert r.status == 200 and r.headers["Content-Type"].startswith("text/html")
        assert r.headers["Set-Cookie"].startswith(f"{server.cookie_name}={server.token};")
        assert _frame_headers_ok(r.headers)
        page = r.read().decode()
    assert f'content="0;url=/?prim={GOLD}"' in page and server.token not in page


def test_run_editor_opens_the_browser_through_a_private_page(stage_copy, tmp_path,  # noqa: F811
                                                             monkeypatch):
    import re
    import stat
    import threading
    import webbrowser
    from html import unescape

    from brdf_usd.editor import run_editor

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    opened = []
    monkeypatch.setattr(webbrowser, "open", lambda url, *a, **k: opened.append(url) or True)
    codes = []
    t = threading.Thread(target=lambda: codes.append(
        run_editor(str(stage_copy), material=GOLD, open_browser=True)), daemon=True)
    t.start()
    deadline = time.monotonic() + 120
    while not opened:
        assert t.is_alive() and time.monotonic() < deadline
        time.sleep(0.05)
    uri = opened[0]
    assert uri.startswith("file://") and "token" not in uri  # the token is not in argv
    page = Path(unquote(urlsplit(uri).path))
    assert page.is_relative_to(tmp_path / "cache")
    assert stat.S_IMODE(page.stat().st_mode) == 0o600
    assert stat.S_IMODE(page.parent.stat().st_mode) == 0o700
    url = unescape(re.search(r'url=([^"]+)"', page.read_text()).group(1))
    assert "token=" in url
    assert Client(url).post("/api/quit") == (200, {"quitting": True})
    t.join(30)
    assert codes == [0] and not page.parent.exists()  # removed once the editor stops


def test_browser_the_private_page_run_editor_opens_lands_on_the_editor(browser, server,
                                                                       tmp_path, monkeypatch):
    import shutil
    import webbrowser

    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    from brdf_usd.editor.server import open_in_browser

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    opened = []
    monkeypatch.setattr(webbrowser, "open", lambda url, *a, **k: opened.append(url) or True)
    folder = open_in_browser(server.url)
    try:
        browser.get(opened[0])  # file:// -> token URL -> the clean page, cookie set
        WebDriverWait(browser, 60).until(lambda _: browser.find_element(
            By.TAG_NAME, "body").get_attribute("data-preview") == "fresh")
        assert browser.current_url == server.base_url + f"?prim={GOLD}"
        assert _navigation_status(browser) == 200
    finally:
        shutil.rmtree(folder, ignore_errors=True)
