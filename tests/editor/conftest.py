"""Fixtures of the editor tests: a real fitted asset on disk and editor servers over copies.

The asset is the demo layout of :func:`brdf_usd.usd.build.build_demo_asset` with three
synthetic measured tables: ``gold`` fitted by the real solver (``ops.fit_stage``, GGX) plus an
Ashikhmin-Shirley fit authored through ``author.write_fit``, ``red_plastic`` with a GGX fit
authored from its generator's parameters, and ``blue_satin`` whose only fit was made on other
content (stale). Built once per session; each test that writes gets its own copy.
"""

from __future__ import annotations

import json
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path

import pytest

from tests.usd.assets import copy_asset

GOLD = "/World/Looks/gold"
PLASTIC = "/World/Looks/red_plastic"
SATIN = "/World/Looks/blue_satin"


def _author_fit(stage, prim_path: str, model: str, params: dict, sha: str | None = None):
    from brdf_usd.fit import Fit
    from brdf_usd.usd import author as A
    from brdf_usd.usd.stage import file_stat, get_material

    m = get_material(stage, prim_path)
    real = m.sha256()
    fit = Fit(model=model, metric="log", params=params, errors={"log": 0.01}, samples=0,
              seconds=0.0, measured_sha256=sha or real)
    with A.editing(stage):
        A.write_measured_sha(m.prim, real, file_stat(m.require_file()))
        A.write_fit(m.prim, fit, sha or real)


@pytest.fixture(scope="session")
def editor_asset(tmp_path_factory) -> Path:
    """Folder of the fitted asset (``shot.usda`` in it)."""
    from brdf_usd.measured.synthetic import SYNTHETIC_MATERIALS, synthetic_merl
    from brdf_usd.usd import ops
    from brdf_usd.usd.build import build_demo_asset
    from brdf_usd.usd.stage import open_stage

    tables = tmp_path_factory.mktemp("editor_tables")
    paths = {}
    for seed, name in enumerate(("gold", "red_plastic", "blue_satin")):
        table, _ = synthetic_merl(seed=seed, preset=name)
        paths[name] = table.save(tables / f"{name}.binary")
    folder = tmp_path_factory.mktemp("editor_asset")
    stage_path = build_demo_asset(folder, paths)
    ops.fit_stage(stage_path, ["ggx"], "log", material=GOLD)
    stage = open_stage(stage_path)
    plastic = {k: SYNTHETIC_MATERIALS["red_plastic"][k] for k in ("diffuse", "specular",
                                                                   "roughness")}
    _author_fit(stage, PLASTIC, "ggx", plastic)
    _author_fit(stage, GOLD, "ashikhmin_shirley",
                {"diffuse": (0.0, 0.0, 0.0), "specular": (0.95, 0.64, 0.27), "exponent": 30.0})
    _author_fit(stage, SATIN, "ggx", {"diffuse": (0.05, 0.09, 0.35), "roughness": 0.55,
                                      "specular": (0.08, 0.09, 0.12)}, sha="0" * 64)
    return folder


@pytest.fixture
def stage_copy(editor_asset, tmp_path) -> Path:
    return copy_asset(editor_asset, tmp_path / "asset")


@pytest.fixture(scope="module")
def server(editor_asset, tmp_path_factory):
    """An editor server over a copy of the asset shared by a module's read-only tests."""
    from brdf_usd.editor import EditorServer

    stage = copy_asset(editor_asset, tmp_path_factory.mktemp("shared") / "asset")
    with EditorServer(str(stage), size=64) as s:
        yield s


class _NoRedirect(urllib.request.HTTPRedirectHandler):
    def redirect_request(self, *args, **kwargs):
        return None


#: urllib without following redirects (the token exchange answers 303).
OPENER = urllib.request.build_opener(_NoRedirect)


def exchange(url: str) -> tuple[int, dict]:
    """GET ``url`` without following redirects: the status and the reply's headers."""
    try:
        with OPENER.open(url, timeout=120) as r:
            return r.status, dict(r.headers)
    except urllib.error.HTTPError as e:
        return e.code, dict(e.headers)


class Client:
    """urllib against an editor server: ``(status, decoded JSON)`` of each call.

    Given the printed URL (``?token=...``) it exchanges the token for the cookie as a browser
    does, and sends that cookie and the editor's own Origin with every call; given a URL
    without a token (or ``login=False``) it sends neither.
    """

    def __init__(self, url: str, login: bool = True):
        parts = urllib.parse.urlsplit(url)
        self.base = f"{parts.scheme}://{parts.netloc}"
        self.headers: dict[str, str] = {}
        if login and "token=" in parts.query:
            status, headers = exchange(url)
            assert status == 303, (status, headers)
            self.cookie = headers["Set-Cookie"].split(";")[0]
            self.headers = {"Cookie": self.cookie, "Origin": self.base}

    def call(self, path: str, body=None, *, raw: bytes | None = None,
             headers: dict | None = None, method: str | None = None):
        data = raw if raw is not None else (None if body is None else json.dumps(body).encode())
        hdrs = dict(self.headers)
        if data is not None:
            hdrs["Content-Type"] = "application/json"
        hdrs.update(headers or {})
        hdrs = {k: v for k, v in hdrs.items() if v is not None}
        req = urllib.request.Request(self.base + path, data=data, headers=hdrs, method=method)
        try:
            with urllib.request.urlopen(req, timeout=120) as r:
                return r.status, r.headers.get("Content-Type"), r.read()
        except urllib.error.HTTPError as e:
            return e.code, e.headers.get("Content-Type"), e.read()

    def json(self, path: str, body=None, **kw):
        status, ctype, data = self.call(path, body, **kw)
        assert ctype == "application/json", (path, ctype, data[:200])
        return status, json.loads(data)

    def get(self, path: str):
        return self.json(path)

    def post(self, path: str, body=None, **kw):
        return self.json(path, body if body is not None or "raw" in kw else {}, **kw)


@pytest.fixture(scope="module")
def client(server) -> Client:
    return Client(server.url)


@pytest.fixture(scope="session")
def gold_asset(tmp_path_factory) -> Path:
    """Folder of a one-material asset (``shot.usda``): the synthetic gold with a GGX fit
    authored from its generator's parameters (publishable as it is)."""
    from brdf_usd.measured.synthetic import SYNTHETIC_MATERIALS, synthetic_merl
    from brdf_usd.usd.build import build_demo_asset
    from brdf_usd.usd.stage import open_stage

    table, _ = synthetic_merl(seed=0, preset="gold")
    path = table.save(tmp_path_factory.mktemp("gold_table") / "gold.binary")
    folder = tmp_path_factory.mktemp("gold_asset")
    stage_path = build_demo_asset(folder, {"gold": path})
    truth = SYNTHETIC_MATERIALS["gold"]
    _author_fit(open_stage(stage_path), GOLD, "ggx",
                {k: truth[k] for k in ("diffuse", "specular", "roughness")})
    return folder


@pytest.fixture
def gold_copy(gold_asset, tmp_path) -> Path:
    """The stage of a fresh copy of :func:`gold_asset`."""
    return copy_asset(gold_asset, tmp_path / "gold")


LIB_SATIN = "/World/Looks/satin"
LIB_GLOSSY = "/World/Looks/glossy"
LIB_MIX = "/World/Looks/mix"
#: The per-parameter t the interpolated ``mix`` (satin = A, glossy = B) is made with.
MIX_T = {"diffuse": 0.5, "specular": 0.7, "roughness": 0.25}


@pytest.fixture(scope="session")
def library_asset(tmp_path_factory) -> tuple[Path, Path]:
    """(folder of ``shot.usda``, ``library.usda``): the library tests' three synthetic
    materials (glossy, satin, matte) built into a library (the real ``build_library``), a
    stage of satin and glossy fitted by the real solver, and ``mix``, their interpolation at
    :data:`MIX_T` (``interpolate_stage``)."""
    from brdf_usd.library.build import build_library
    from brdf_usd.usd.build import build_demo_asset
    from brdf_usd.usd.interpolate import interpolate_stage
    from brdf_usd.usd.ops import fit_stage
    from tests.library.conftest import MATERIALS, write_material

    tables = tmp_path_factory.mktemp("library_tables")
    for i, (name, r, s) in enumerate(MATERIALS):
        write_material(tables / f"{name}.binary", i, r, s)
    library = tables.parent / f"{tables.name}_library.usda"
    build_library([tables], library, workers=1, bar=False)
    folder = tmp_path_factory.mktemp("library_asset")
    stage = build_demo_asset(folder, {n: tables / f"{n}.binary" for n in ("satin", "glossy")})
    fit_stage(stage)
    interpolate_stage(stage, LIB_SATIN, LIB_GLOSSY, MIX_T, "mix")
    return folder, library


@pytest.fixture
def library_copy(library_asset, tmp_path) -> tuple[Path, Path]:
    """(stage of a fresh copy of :func:`library_asset`, the library)."""
    folder, library = library_asset
    return copy_asset(folder, tmp_path / "lib_asset"), library
