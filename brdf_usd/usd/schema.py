"""The ``usdBrdf`` codeless schemas: where their files live and their registration with USD.

USD builds its schema registry once, on first use (opening a stage, applying an API schema);
plugins registered afterwards are silently ignored by it. :func:`register` therefore runs when
``brdf_usd`` is imported, and only imports ``pxr.Plug`` (cheap) to do so.

The schema files are found with :mod:`importlib.resources` in an installed wheel
(``brdf_usd/_data/schemas``, force-included by pyproject.toml) and fall back to the checkout's
``schemas/`` folder for an editable install. DCCs that do not import ``brdf_usd`` pick the same
folder up through ``PXR_PLUGINPATH_NAME`` (see :func:`schema_dir`).

The measured shader (``info:id = "usdbrdf_measured"``) has an Sdr shader definition in
``schemas/shaders`` (a ``UsdShade`` shader definition in USD): :func:`register_shaders` adds it to
the Sdr registry (``SdrRegistry.AddDiscoveryResult`` of
``UsdShadeShaderDefUtils.GetDiscoveryResults``; pure Python, no Sdr plugin to compile), and,
where Sdr does not know it already (usd-core has no MaterialX), the interface of the MaterialX
``ND_open_pbr_surface_surfaceshader`` the OpenPBR fallback uses. It is not done on import, since
building the Sdr registry takes ~0.4 s; other processes find the definitions through
``PXR_SDR_FS_PLUGIN_SEARCH_PATHS`` (see :func:`shader_dirs`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

from ..errors import InstallError, StageError

#: Plugin name in plugInfo.json.
PLUGIN = "usdBrdf"
MEASURED_API = "MeasuredBrdfAPI"
FIT_API = "BrdfFitAPI"
EDIT_API = "BrdfEditAPI"

# Attribute names of the USD contract (the schemas in plugInfo.json and generatedSchema.usda).
MEASURED_FILE = "brdf:measured:file"
MEASURED_FORMAT = "brdf:measured:format"
MEASURED_SHA = "brdf:measured:sha256"
EDIT_MODEL = "brdf:edit:model"
EDIT_BLEND = "brdf:edit:blend"
EDIT_BLEND_MODE = "brdf:edit:blendMode"
EDIT_TRANSFER = "brdf:edit:transfer"
EDIT_BASE_METRIC = "brdf:edit:base:metric"
EDIT_BASE_SHA = "brdf:edit:base:sha256"
PUBLISHED_FILE = "brdf:published:file"
PUBLISHED_SHA = "brdf:published:sha256"
PUBLISHED_MTLX = "brdf:published:mtlx"
PUBLISHED_RGL = "brdf:published:rgl"
#: Render context of the measured shader (``outputs:usdbrdf:surface``).
RENDER_CONTEXT = "usdbrdf"

_registered: list[str] = []
_shaders_registered: list[str] = []


def fit_attr(model: str, name: str) -> str:
    """``brdf:fit:<model>:<name>`` (a fitted parameter, ``metric``, ``error`` or ``sha256``)."""
    return f"brdf:fit:{model}:{name}"


def edit_attr(name: str) -> str:
    """``brdf:edit:<param>``: the delta of one parameter."""
    return f"brdf:edit:{name}"


def _data_dir(name: str) -> Path:
    """A folder shipped in the wheel under ``brdf_usd/_data/<name>``, else the checkout's."""
    from importlib import resources  # here: it costs every process's start-up otherwise

    try:
        packaged = resources.files("brdf_usd") / "_data" / name
        if packaged.is_dir():
            return Path(str(packaged))
    except (ModuleNotFoundError, TypeError):  # pragma: no cover - namespace/zip imports
        pass
    return Path(__file__).resolve().parent.parent.parent / name


def schema_dir() -> Path:
    """Folder holding ``plugInfo.json`` and ``generatedSchema.usda``.

    Add it to ``PXR_PLUGINPATH_NAME`` for a DCC that does not import ``brdf_usd``::

        export PXR_PLUGINPATH_NAME=$(python -m brdf_usd.usd)
    """
    return _data_dir("schemas")


def pipeline_dir() -> Path:
    """Folder holding the Pyblish plugins (add it to ``PYBLISHPLUGINPATH``)."""
    return _data_dir("pipeline")


def register() -> list[str]:
    """Register the ``usdBrdf`` plugin with USD's plugin registry (idempotent).

    Returns the names of the plugins this call registered (empty when already registered).
    Raises :class:`~brdf_usd.errors.InstallError` when the schema files are missing (importing
    ``brdf_usd`` then goes on, so that ``usdbrdf env`` can say so; opening a stage asks again).
    """
    if _registered:
        return []
    folder = schema_dir()
    info = folder / "plugInfo.json"
    if not info.is_file():
        raise InstallError(f"usdBrdf schema: {info} is missing (broken installation; "
                           "reinstall brdf_usd)")
    from pxr import Plug

    plugins = Plug.Registry().RegisterPlugins(str(folder))
    if not plugins and Plug.Registry().GetPluginWithName(PLUGIN) is None:
        raise StageError(f"usdBrdf schema: USD did not register the plugin in {folder}")
    _registered.append(str(folder))
    return [p.name for p in plugins]



def shader_dirs() -> tuple[Path, Path]:
    """(folder of the usdBrdf shader definitions, folder of the MaterialX interface fallback).

    For a process that does not import ``brdf_usd`` (Sdr's filesystem discovery; add the second
    folder only where USD has no MaterialX support)::

        export PXR_SDR_FS_PLUGIN_SEARCH_PATHS=<first>:<second> PXR_SDR_FS_PLUGIN_ALLOWED_EXTS=usda
    """
    shaders = schema_dir() / "shaders"
    return shaders, shaders / "materialx"


def measured_definition() -> Path:
    """The Sdr definition of the measured shader (``usdbrdf_measured.usda``), which each
    published version carries a copy of."""
    return shader_dirs()[0] / "usdbrdf_measured.usda"


def register_shaders() -> list[str]:
    """Add the usdBrdf shader definitions to the Sdr registry (idempotent); returns the
    identifiers this call added.

    ``usdbrdf_measured`` always; ``ND_open_pbr_surface_surfaceshader`` only when Sdr has no
    node of that identifier (a USD build without MaterialX). Raises
    :class:`~brdf_usd.errors.StageError` when a definition file is missing or not a shader.
    """
    if _shaders_registered:
        return []
    from pxr import Sdr, Usd, UsdShade

    from .fallbacks import MEASURED_SHADER_ID, OPENPBR_ID

    registry = Sdr.Registry()
    known = set(registry.GetShaderNodeIdentifiers())
    shaders, materialx = shader_dirs()
    added = []
    for folder, identifier in ((shaders, MEASURED_SHADER_ID), (materialx, OPENPBR_ID)):
        if identifier in known:
            continue
        path = folder / f"{identifier}.usda"
        stage = Usd.Stage.Open(str(path)) if path.is_file() else None
        prim = stage.GetPrimAtPath(f"/{identifier}") if stage else None
        if not prim or not prim.IsA(UsdShade.Shader):
            raise StageError(f"usdBrdf shader definition {path}: missing or not a Shader "
                             f"/{identifier} (broken installation)")
        for result in UsdShade.ShaderDefUtils.GetDiscoveryResults(
                UsdShade.Shader(prim), str(path)):
            registry.AddDiscoveryResult(result)
        added.append(identifier)
    _shaders_registered.append(str(shaders))
    return added


# -- the environment of processes that do not import brdf_usd ------------------------------

#: Variables :func:`environment` prepends our folders to (path lists).
PATH_VARIABLES = ("PXR_PLUGINPATH_NAME", "PXR_SDR_FS_PLUGIN_SEARCH_PATHS",
                  "PXR_MTLX_STDLIB_SEARCH_PATHS")


def _usd_has_materialx() -> bool:
    try:
        from pxr import UsdMtlx  # noqa: F401
    except ImportError:
        return False
    return True


def _materialx_libraries() -> Path | None:
    try:
        import MaterialX as mx
    except ImportError:
        return None
    found = [Path(p) for p in mx.getDefaultDataSearchPath().asString().split(os.pathsep) if p]
    return next((p / "libraries" for p in found if (p / "libraries" / "bxdf").is_dir()), None)


def environment_paths() -> dict[str, list[str]]:
    """Our folders for each variable a process that does not import ``brdf_usd`` needs: the
    schemas (``PXR_PLUGINPATH_NAME``), the measured shader's Sdr definition and, for a USD
    without MaterialX (usd-core), the OpenPBR node's interface (Sdr's filesystem discovery),
    and MaterialX's own libraries (``PXR_MTLX_STDLIB_SEARCH_PATHS``, read by USD builds with
    MaterialX). Raises :class:`~brdf_usd.errors.InstallError` naming every missing file."""
    shaders, interface = shader_dirs()
    needed = [schema_dir() / "plugInfo.json", schema_dir() / "generatedSchema.usda",
              measured_definition(), interface / "ND_open_pbr_surface_surfaceshader.usda"]
    missing = [str(p) for p in needed if not p.is_file()]
    if missing:
        raise InstallError(f"usdbrdf env: broken installation, missing {', '.join(missing)} "
                           "(reinstall brdf_usd)")
    sdr = [str(shaders)] + ([] if _usd_has_materialx() else [str(interface)])
    paths = {"PXR_PLUGINPATH_NAME": [str(schema_dir())], "PXR_SDR_FS_PLUGIN_SEARCH_PATHS": sdr}
    libraries = _materialx_libraries()
    if libraries is not None:
        paths["PXR_MTLX_STDLIB_SEARCH_PATHS"] = [str(libraries)]
    return paths


def environment(current: Mapping[str, str] | None = None) -> dict[str, str]:
    """The variables to set, as final values: :func:`environment_paths` prepended to what
    ``current`` (default ``os.environ``) holds, without duplicates; Sdr's discovery allowed to
    read ``.usda`` definitions; and Tf's banner for each changed setting turned off."""
    current = os.environ if current is None else current
    out = {}
    for name, ours in environment_paths().items():
        theirs = [p for p in current.get(name, "").split(os.pathsep) if p and p not in ours]
        out[name] = os.pathsep.join(ours + theirs)
    exts = [e for e in current.get("PXR_SDR_FS_PLUGIN_ALLOWED_EXTS", "").split(":") if e]
    out["PXR_SDR_FS_PLUGIN_ALLOWED_EXTS"] = ":".join(exts + ["usda"] * ("usda" not in exts))
    out["TF_ENV_SETTING_ALERTS_ENABLED"] = "0"
    return out
