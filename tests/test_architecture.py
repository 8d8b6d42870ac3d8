"""The package layout of docs/architecture.md, enforced: every import of every
module under brdf_usd/ (absolute ``brdf_usd.x`` and relative ``..x``, at module level or inside
functions, under ``TYPE_CHECKING`` too, ``importlib.import_module("brdf_usd.x")`` too) goes down
the layers, never up, and no two modules import each other, directly or through others (no
import circle, inside a package as between packages).

Layer rules are written against top-level package names (``brdf_usd.<name>``), so that modules
may move inside a package without touching this test; circles are found between modules.
"""

from __future__ import annotations

import ast
import itertools
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "brdf_usd"

#: Layer of each top-level package or module of brdf_usd; a package may import its own layer and
#: the layers below it (FORBIDDEN narrows that further).
LAYERS = {
    # base: helpers every layer uses; they import nothing above them.
    "errors": 0, "files": 0, "_parallel": 0, "_lazy": 0, "_progress": 0, "_extras": 0,
    "_imports": 0, "_kernel_cache": 0, "_array_cache": 0, "_blas_probe": 0, "_memory": 0,
    # core: the numerical method, no USD, no GL, no CLI.
    "measured": 1, "models": 1, "fit": 1, "edit": 1, "physics": 1, "colour": 1, "transfer": 1,
    # above the core: the USD layer, the GLSL previews and the material library.
    "usd": 2, "render": 2, "library": 2, "database": 2, "warm": 2,
    # on top: the user-facing fronts.
    "cli": 3, "editor": 3, "pipeline": 3, "benchmarks": 3,
}
#: The package's own ``__init__`` is the Python front (``brdf_usd.load``, ``.fit``, ``.edit``,
#: the USD schema registration): it may import the core and ``usd``.
ROOT_MAY_IMPORT = {"usd"}
#: Imports the layers alone would allow but the layout does not.
FORBIDDEN = {
    ("render", "usd"): "the renderer authors no USD (usd/ links previews)",
}
#: On top, only the CLI imports the other fronts (it launches the editor, runs the benchmarks).
TOP = 3


def _modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        is_package = parts[-1] == "__init__"
        if is_package:
            parts = parts[:-1]
        yield path, parts, parts if is_package else parts[:-1]


def _imported(tree, package: list[str]):
    """(line, dotted name) of every brdf_usd module ``tree`` imports, ``package`` being the
    parts of the package it is in (for relative imports)."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            for alias in node.names:  # from pkg import x: x may be a module of pkg
                yield node.lineno, f"{module}.{alias.name}"
        elif (isinstance(node, ast.Call) and node.args
              and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)
              and getattr(node.func, "attr", getattr(node.func, "id", None)) == "import_module"):
            yield node.lineno, node.args[0].value


def _top(dotted: str) -> str | None:
    """The top-level package of a brdf_usd module name; None for other modules and for names
    of the package itself (``brdf_usd``, ``brdf_usd.__version__``, ``brdf_usd.load``)."""
    parts = dotted.split(".")
    if parts[0] != "brdf_usd" or len(parts) < 2:
        return None
    name = parts[1]
    if (PACKAGE / name).is_dir() or (PACKAGE / f"{name}.py").is_file():
        return name
    return None


def _violation(src: str | None, dst: str) -> str | None:
    """Why ``src`` (None: the package's __init__) may not import ``dst``, or None."""
    if dst not in LAYERS:
        return f"brdf_usd.{dst} has no layer: add it to LAYERS and docs/architecture.md"
    if src is None:
        if LAYERS[dst] <= 1 or dst in ROOT_MAY_IMPORT:
            return None
        return f"the package front may import the core and {sorted(ROOT_MAY_IMPORT)} only"
    if src not in LAYERS:
        return f"brdf_usd.{src} has no layer: add it to LAYERS and docs/architecture.md"
    if LAYERS[dst] > LAYERS[src]:
        return f"layer {LAYERS[src]} ({src}) imports layer {LAYERS[dst]} ({dst})"
    if LAYERS[src] == LAYERS[dst] == TOP and src != "cli":
        return "on top, only cli imports the other fronts"
    return FORBIDDEN.get((src, dst))


def _scan():
    found = []  # (module, line, imported, why) of every import against the arrows
    for path, parts, package in _modules():
        src = parts[1] if len(parts) > 1 else None
        module = ".".join(parts)
        for line, dotted in _imported(ast.parse(path.read_text(), str(path)), package):
            dst = _top(dotted)
            if dst is None or dst == src:
                continue
            why = _violation(src, dst)
            if why:
                found.append((module, line, dotted, why))
    return found


def _module_files() -> dict[str, Path]:
    """Dotted name -> file of every module of brdf_usd (a package by its ``__init__``)."""
    return {".".join(parts): path for path, parts, _ in _modules()}


def _target(dotted: str, modules) -> str | None:
    """The brdf_usd module that importing ``dotted`` loads: its longest prefix that is a module
    (``brdf_usd.fit.Fit`` -> ``brdf_usd.fit``); None outside the package."""
    parts = dotted.split(".")
    while len(parts) > 1:
        name = ".".join(parts)
        if name in modules:
            return name
        parts.pop()
    return None


def _graph() -> dict[str, dict[str, int]]:
    """{module: {module it imports: line of the first such import}} of every brdf_usd module.

    Importing ``brdf_usd.edit.replace`` from outside ``brdf_usd.edit`` runs the package's front
    (``brdf_usd/edit/__init__.py``) first, so it imports the front too; a module's own
    packages' fronts do not count (they are running already: a front that imports its own
    modules is no circle), nor does the package root ``brdf_usd``.
    """
    modules = _module_files()
    graph: dict[str, dict[str, int]] = {m: {} for m in modules}
    for path, parts, package in _modules():
        src = ".".join(parts)
        for line, dotted in _imported(ast.parse(path.read_text(), str(path)), package):
            dst = _target(dotted, modules)
            if dst is None or dst == src:
                continue
            graph[src].setdefault(dst, line)
            names = dst.split(".")
            for k in range(2, len(names)):
                front = ".".join(names[:k])
                if front in modules and not (src + ".").startswith(front + "."):
                    graph[src].setdefault(front, line)
    return graph


def _reach(graph, start: str) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        for nxt in graph.get(todo.pop(), ()):
            if nxt not in seen:
                seen.add(nxt)
                todo.append(nxt)
    return seen


def _circles(graph) -> list[tuple[list[str], list[str]]]:
    """(one shortest circle ``[a, b, ..., a]`` from its first module, the group's modules) of
    each group of modules that import each other (a strongly connected component of more than
    one module)."""
    reach = {m: _reach(graph, m) for m in graph}
    done: set[str] = set()
    out = []
    for m in sorted(graph):
        if m in done or m not in reach[m]:
            continue
        group = {n for n in reach[m] if m in reach[n]}
        done |= group
        back = {m: None}  # breadth first from m, back to m, inside the group
        todo = [m]
        while todo:
            cur = todo.pop(0)
            if m in graph[cur]:
                path = [m]
                while cur is not None:
                    path.append(cur)
                    cur = back[cur]
                out.append((path[::-1], sorted(group)))
                break
            for nxt in sorted(graph[cur]):
                if nxt in group and nxt not in back:
                    back[nxt] = cur
                    todo.append(nxt)
    return out


def test_no_import_circles():
    graph = _graph()
    found = []
    for circle, group in _circles(graph):
        found.append(" -> ".join(f"{a} (line {graph[a][b]})" for a, b in itertools.pairwise(circle))
                     + f" -> {circle[-1]}")
        if len(group) > len(circle) - 1:
            found.append(f"  (one of the circles among {', '.join(group)})")
    assert not found, "import circles (move the shared piece down):\n" + "\n".join(found)


def test_no_import_circles_between_packages():
    # the top-level packages import each other one way too (the order of docs/architecture.md)
    packages: dict[str, dict[str, str]] = {}
    for src, targets in _graph().items():
        for dst, line in targets.items():
            a, b = _top(src), _top(dst)
            if a and b and a != b:
                packages.setdefault(a, {}).setdefault(b, f"{src}:{line} imports {dst}")
                packages.setdefault(b, {})
    found = [" -> ".join(circle) + ": " + "; ".join(packages[a][b] for a, b in
                                                   itertools.pairwise(circle))
             for circle, _ in _circles(packages)]
    assert not found, "packages that import each other:\n" + "\n".join(found)


#: Packages of one layer that docs/architecture.md says import neither way: the fit and the edit
#: are two uses of the models (an edit takes a fit as data, never the fitting code).
APART = [("fit", "edit")]


@pytest.mark.parametrize("a, b", APART)
def test_packages_kept_apart_import_neither_way(a, b):
    found = [f"{src}:{line} imports {dst}" for src, targets in _graph().items()
             for dst, line in targets.items() if {_top(src), _top(dst)} == {a, b}]
    assert not found, f"{a} and {b} import neither way:\n" + "\n".join(found)


def test_the_circle_finder_finds_circles_and_only_them():
    graph = {"a": {"b": 1}, "b": {"c": 2}, "c": {"a": 3, "d": 4}, "d": {}, "e": {"a": 5},
             "f": {"g": 6}, "g": {"f": 7}}
    assert _circles(graph) == [(["a", "b", "c", "a"], ["a", "b", "c"]),
                               (["f", "g", "f"], ["f", "g"])]
    assert _circles({"a": {"b": 1}, "b": {}}) == []


def test_the_graph_resolves_modules_and_package_fronts():
    graph = _graph()
    # a module of a package imported by name (from . import x) is that module
    assert "brdf_usd.fit.metrics" in graph["brdf_usd.fit.solver"]
    # an imported name defined in a module is that module
    assert "brdf_usd.edit.session" in graph["brdf_usd.edit.apply"]
    # importing a module from outside its package runs the package's front too
    assert "brdf_usd.models" in graph["brdf_usd.physics"]
    assert "brdf_usd.models._kernels" in graph["brdf_usd.physics"]
    # a module's own package front is not an import of it
    assert "brdf_usd.edit" not in graph["brdf_usd.edit.session"]


def test_no_module_imports_against_the_arrows():
    found = [f"{m}:{line} imports {d}: {why}" for m, line, d, why in _scan()]
    assert not found, "\n".join(found)


def test_every_top_level_package_has_a_layer():
    names = {p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    names |= {p.stem for p in PACKAGE.glob("*.py") if p.stem != "__init__"}
    missing = sorted(names - set(LAYERS))
    assert not missing, f"add these to LAYERS and docs/architecture.md: {missing}"


@pytest.mark.parametrize(
    ("source", "module", "want"),
    [
        ("import brdf_usd.cli.common", "brdf_usd.usd.ops", "cli"),
        ("from brdf_usd.render import previews", "brdf_usd.fit.solver", "render"),
        ("def f():\n    from ..cli.common import parse_value", "brdf_usd.usd.ops", "cli"),
        ("from .. import editor", "brdf_usd.usd.ops", "editor"),
        ("from ...usd import stage", "brdf_usd.measured.rgl.tensor", "usd"),
        ("import importlib\nimportlib.import_module('brdf_usd.cli')", "brdf_usd.models", "cli"),
    ],
)
def test_the_scanner_sees_every_form_of_import(source, module, want):
    parts = module.split(".")
    package = parts if module == "brdf_usd.models" else parts[:-1]
    tops = {_top(d) for _, d in _imported(ast.parse(source), package)}
    assert want in tops
    assert _violation(parts[1], want)


def test_allowed_imports_pass():
    assert _violation("cli", "usd") is None
    assert _violation("usd", "render") is None
    assert _violation("edit", "physics") is None
    assert _violation(None, "usd") is None
    assert _violation(None, "cli")
    assert _violation("cli", "editor") is None
    assert _violation("editor", "cli")
    assert _violation("pipeline", "editor")
    assert _violation("render", "usd")
