"""Shading fallbacks from an (edited) fit: UsdPreviewSurface, MaterialX OpenPBR, measured shader.

Renderers without measured-BRDF support see a close approximation:

- ``outputs:surface`` -> a ``UsdPreviewSurface``, in the workflow DCC importers read best
  (:func:`preview_inputs`): the metallic workflow for conductors (``diffuseColor`` = F0,
  ``metallic`` = 1) and for dielectrics with a colourless F0 (``diffuseColor`` = diffuse albedo,
  ``metallic`` = 0, ``ior`` from F0); the specular workflow (``diffuseColor`` = diffuse albedo,
  ``specularColor`` = F0) only where the metallic one would lose more than
  ``METALLIC_TOLERANCE`` of reflectance (a coloured F0 over a diffuse base). ``roughness`` = the
  GGX perceptual roughness in every case.
- ``outputs:mtlx:surface`` -> a MaterialX ``open_pbr_surface`` (MaterialX 1.39,
  ``ND_open_pbr_surface_surfaceshader``). Metals (no diffuse, bright F0) map to
  ``base_metalness = 1`` with ``base_color = F0``; dielectrics to ``base_color = diffuse``,
  ``specular_ior`` from the brightest F0 channel, ``(1 + sqrt F0) / (1 - sqrt F0)``, and
  ``specular_color = F0 / max F0``, so F0 is reproduced exactly at normal incidence.
- ``outputs:usdbrdf:surface`` -> the measured shader (``info:id = usdbrdf_measured``) whose
  ``inputs:file`` is the published (edited) table. A published version also names the shader's
  definition, shipped inside the version (``info:implementationSource = "sourceAsset"``,
  ``info:usdbrdf:sourceAsset``): any USD process, usd-core alone included, then finds its Sdr
  node, with source type ``usdbrdf``, without our plugins or environment.

Non-GGX fits map to GGX-like parameters: Ashikhmin-Shirley exponent n -> alpha =
sqrt(2 / (n + 2)) (the Blinn-Phong/Beckmann correspondence); others use the material's GGX fit
when it has one.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

MEASURED_SHADER_ID = "usdbrdf_measured"
#: Sdr source type of the measured shader's definition (``info:usdbrdf:sourceAsset``).
MEASURED_SOURCE_TYPE = "usdbrdf"
OPENPBR_ID = "ND_open_pbr_surface_surfaceshader"
PREVIEW_NAME = "UsdPreviewSurface"
OPENPBR_NAME = "OpenPBRSurface"
MEASURED_NAME = "MeasuredBrdf"


def _rgb(v) -> tuple[float, float, float]:
    a = np.broadcast_to(np.asarray(v, np.float64).ravel(), (3,))
    return tuple(float(x) for x in np.clip(a, 0.0, 1.0))


def ggx_like(model: str, params: Mapping, ggx_params: Mapping | None = None) -> dict:
    """``{"diffuse", "specular", "roughness"}`` of a GGX + Lambert approximation of a fit."""
    if model == "ggx":
        p = params
        rough = float(p["roughness"])
    elif model == "ashikhmin_shirley":
        p = params
        alpha = math.sqrt(2.0 / (float(p["exponent"]) + 2.0))
        rough = math.sqrt(alpha)
    elif ggx_params is not None:
        p = ggx_params
        rough = float(p["roughness"])
    else:
        p = {"diffuse": params.get("diffuse", (0.5, 0.5, 0.5)), "specular": (0.04,) * 3}
        rough = 0.5
    return {"diffuse": _rgb(p["diffuse"]), "specular": _rgb(p["specular"]),
            "roughness": float(min(max(rough, 0.0), 1.0))}


#: Reflectance (0-1, any channel) the metallic workflow may lose before the preview surface
#: falls back to the specular workflow: the diffuse albedo a conductor drops, or the colour of
#: F0 (its deviation from grey) a dielectric drops.
METALLIC_TOLERANCE = 0.02


def preview_inputs(fb: Mapping) -> dict:
    """``UsdPreviewSurface`` inputs (name -> float, int or 3-tuple) for GGX-like parameters.

    The metallic workflow represents either F0 as a colour with no diffuse (``metallic`` = 1,
    ``diffuseColor`` = F0) or a diffuse colour with a grey F0 set through ``ior``
    (``metallic`` = 0); whichever loses less of ``fb`` is used when the loss is at most
    ``METALLIC_TOLERANCE``, otherwise the specular workflow, which holds both exactly.

    >>> preview_inputs({"diffuse": (0, 0, 0), "specular": (0.9, 0.7, 0.3), "roughness": 0.2})
    {'useSpecularWorkflow': 0, 'metallic': 1.0, 'diffuseColor': (0.9, 0.7, 0.3), 'roughness': 0.2}
    """
    diffuse = np.asarray(_rgb(fb["diffuse"]))
    f0 = np.asarray(_rgb(fb["specular"]))
    grey = float(f0.mean())
    lost_metal = float(diffuse.max())  # the conductor's diffuse albedo
    lost_dielectric = float(np.abs(f0 - grey).max())  # the colour of the dielectric's F0
    rough = float(fb["roughness"])
    if min(lost_metal, lost_dielectric) > METALLIC_TOLERANCE:
        return {"useSpecularWorkflow": 1, "diffuseColor": _rgb(diffuse),
                "specularColor": _rgb(f0), "roughness": rough}
    if lost_metal <= lost_dielectric:
        return {"useSpecularWorkflow": 0, "metallic": 1.0, "diffuseColor": _rgb(f0),
                "roughness": rough}
    s = math.sqrt(min(max(grey, 1e-4), 0.95))
    return {"useSpecularWorkflow": 0, "metallic": 0.0, "diffuseColor": _rgb(diffuse),
            "ior": float((1 + s) / (1 - s)), "roughness": rough}


def openpbr_inputs(fb: Mapping) -> dict:
    """OpenPBR surface inputs (name -> float or 3-tuple) for GGX-like parameters ``fb``."""
    diffuse = np.asarray(fb["diffuse"], np.float64)
    f0 = np.asarray(fb["specular"], np.float64)
    fmax = float(f0.max())
    metal = fmax > 0.2 and float(diffuse.max()) < 0.1 * fmax
    out: dict = {"specular_roughness": float(fb["roughness"]), "base_weight": 1.0,
                 "specular_weight": 1.0}
    if metal:
        out.update(base_metalness=1.0, base_color=_rgb(f0), specular_color=(1.0, 1.0, 1.0),
                   specular_ior=1.5)
    else:
        f = min(max(fmax, 1e-4), 0.95)
        s = math.sqrt(f)
        out.update(base_metalness=0.0, base_color=_rgb(diffuse),
                   specular_color=_rgb(f0 / f), specular_ior=float((1 + s) / (1 - s)))
    return out


def mtlx_document(material: str, inputs: Mapping) -> str:
    """A MaterialX 1.39 document (XML) with an ``open_pbr_surface`` and a surface material."""
    import MaterialX as mx

    doc = mx.createDocument()
    shader = doc.addNode("open_pbr_surface", f"{material}_surface", "surfaceshader")
    for name, value in inputs.items():
        if isinstance(value, tuple):
            shader.setInputValue(name, mx.Color3(*value), "color3")
        else:
            shader.setInputValue(name, float(value), "float")
    mat = doc.addMaterialNode(material, shader)
    mat.setDocString(f"OpenPBR fallback of the measured material {material} (brdf_usd)")
    return mx.writeToXmlString(doc)


def validate_mtlx(text: str) -> tuple[bool, str]:
    """MaterialX's own validation of a document against the standard libraries."""
    import MaterialX as mx

    doc = mx.createDocument()
    mx.readFromXmlString(doc, text)
    lib = _stdlib()
    doc.setDataLibrary(lib)
    ok, message = doc.validate()
    return bool(ok), message


_LIB = []


def _stdlib():
    import MaterialX as mx

    if not _LIB:
        lib = mx.createDocument()
        mx.loadLibraries(mx.getDefaultDataLibraryFolders(), mx.getDefaultDataSearchPath(), lib)
        _LIB.append(lib)
    return _LIB[0]


# -- USD authoring (in the current edit target) -------------------------------------------


def _shader(material_prim, name: str, shader_id: str):
    from pxr import UsdShade

    shader = UsdShade.Shader.Define(material_prim.GetStage(),
                                    material_prim.GetPath().AppendChild(name))
    if shader.GetIdAttr().Get() != shader_id:
        shader.CreateIdAttr(shader_id)
    return shader


def _set(shader, name: str, value) -> None:
    from pxr import Gf, Sdf

    if isinstance(value, tuple):
        inp = shader.CreateInput(name, Sdf.ValueTypeNames.Color3f)
        v = Gf.Vec3f(*value)
    elif isinstance(value, int) and not isinstance(value, bool):
        inp = shader.CreateInput(name, Sdf.ValueTypeNames.Int)
        v = value
    else:
        inp = shader.CreateInput(name, Sdf.ValueTypeNames.Float)
        v = float(value)
    if inp.Get() != v:
        inp.Set(v)


def _connect(output, shader, name: str) -> None:
    from pxr import UsdShade

    src = output.GetConnectedSource()
    if src and src[0].GetPath() == shader.GetPath() and src[1] == name:
        return
    output.ConnectToSource(UsdShade.ConnectableAPI(shader.GetPrim()), name)


def author_preview_surface(material_prim, fb: Mapping):
    """``UsdPreviewSurface`` on the universal ``outputs:surface`` (:func:`preview_inputs`)."""
    from pxr import UsdShade

    mat = UsdShade.Material(material_prim)
    shader = _shader(material_prim, PREVIEW_NAME, "UsdPreviewSurface")
    inputs = preview_inputs(fb)
    for name in ("metallic", "specularColor", "ior"):  # of the other workflow, if any
        if name not in inputs and shader.GetInput(name):
            shader.GetPrim().RemoveProperty(f"inputs:{name}")
    for name, value in inputs.items():
        _set(shader, name, value)
    from pxr import Sdf

    shader.CreateOutput("surface", Sdf.ValueTypeNames.Token)
    _connect(mat.CreateSurfaceOutput(), shader, "surface")
    return shader


def author_openpbr(material_prim, inputs: Mapping):
    """MaterialX ``open_pbr_surface`` on ``outputs:mtlx:surface``."""
    from pxr import Sdf, UsdShade

    mat = UsdShade.Material(material_prim)
    shader = _shader(material_prim, OPENPBR_NAME, OPENPBR_ID)
    for name, value in inputs.items():
        _set(shader, name, value)
    shader.CreateOutput("out", Sdf.ValueTypeNames.Token)
    _connect(mat.CreateSurfaceOutput("mtlx"), shader, "out")
    return shader


def author_measured_shader(material_prim, asset: str, fmt: str, render_context: str,
                           definition: str | None = None):
    """The measured shader (``inputs:file``) on ``outputs:<render_context>:surface``.

    ``definition``: an asset path to the shader's definition (``usdbrdf_measured.usda``); the
    shader then names it as its implementation (source type ``usdbrdf``), so Sdr parses it
    where it has no node registered under ``info:id``.
    """
    from pxr import Sdf, UsdShade

    mat = UsdShade.Material(material_prim)
    out = mat.CreateSurfaceOutput(render_context)
    src = out.GetConnectedSource()
    if src and src[0].GetPrim().IsA(UsdShade.Shader):
        shader = UsdShade.Shader(src[0].GetPrim())
    else:
        shader = _shader(material_prim, MEASURED_NAME, MEASURED_SHADER_ID)
    file_in = shader.CreateInput("file", Sdf.ValueTypeNames.Asset)
    current = file_in.Get()
    if current is None or current.path != asset:
        file_in.Set(Sdf.AssetPath(asset))
    fmt_in = shader.CreateInput("format", Sdf.ValueTypeNames.Token)
    if fmt_in.Get() != fmt:
        fmt_in.Set(fmt)
    if definition is not None:
        shader.SetSourceAsset(Sdf.AssetPath(definition), MEASURED_SOURCE_TYPE)
        shader.SetSourceAssetSubIdentifier(MEASURED_SHADER_ID, MEASURED_SOURCE_TYPE)
    shader.CreateOutput("surface", Sdf.ValueTypeNames.Token)
    _connect(out, shader, "surface")
    return shader
