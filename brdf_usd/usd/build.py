"""Authoring measured materials and small assets (verb-noun functions taking parent and name).

:func:`define_measured_material` makes a Material with ``MeasuredBrdfAPI``;
:func:`build_demo_asset` lays out the asset ``usdbrdf demo`` works on::

    DIR/asset/tables/<name>.binary     measured tables
    DIR/asset/looks.usda               /Looks/<name>: measured Materials (asset paths ./tables/...)
    DIR/asset/geo.usda                 /Geo: a ball (a sphere mesh) per material (a payload)
    DIR/shot.usda                      root: /World references looks.usda and payloads geo.usda

so discovery goes through a reference and a payload, and every table resolves relative to the
layer that authored it.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

from . import schema as S


def define_measured_material(parent, name: str, file: str, fmt: str = "merl"):
    """Define ``<parent>/<name>`` as a Material with ``MeasuredBrdfAPI`` and its file.

    ``parent`` is a ``Usd.Prim`` (or a ``Usd.Stage`` for the pseudo-root); ``file`` is the
    asset path as authored (relative paths are anchored to the current edit target's layer).
    """
    from pxr import Sdf, Usd, UsdShade

    stage = parent if isinstance(parent, Usd.Stage) else parent.GetStage()
    base = Sdf.Path.absoluteRootPath if isinstance(parent, Usd.Stage) else parent.GetPath()
    material = UsdShade.Material.Define(stage, base.AppendChild(name))
    prim = material.GetPrim()
    prim.ApplyAPI(S.MEASURED_API)
    prim.GetAttribute(S.MEASURED_FILE).Set(Sdf.AssetPath(file))
    prim.GetAttribute(S.MEASURED_FORMAT).Set(fmt)
    return material


def define_ball(stage, path: str, radius: float = 1.0, segments: int = 32):
    """A UV sphere as a ``Mesh`` (``segments`` around, half as many from pole to pole) with
    its normals and extent: DCC importers bind materials to meshes, not to implicit
    ``Sphere`` prims."""
    import numpy as np
    from pxr import Gf, UsdGeom, Vt

    rings = segments // 2
    theta = np.linspace(0.0, np.pi, rings + 1)[1:-1]
    phi = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    ring = np.stack([np.sin(t) * np.cos(p), np.cos(t), -np.sin(t) * np.sin(p)], -1)
    normals = np.concatenate([[[0.0, 1.0, 0.0]], ring.reshape(-1, 3), [[0.0, -1.0, 0.0]]])
    top, bottom = 0, len(normals) - 1
    idx = 1 + np.arange((rings - 1) * segments).reshape(rings - 1, segments)
    nxt = np.roll(idx, -1, axis=1)
    faces = [np.stack([np.full(segments, top), idx[0], nxt[0]], -1)]
    faces.append(np.stack([idx[:-1], idx[1:], nxt[1:], nxt[:-1]], -1).reshape(-1, 4))
    faces.append(np.stack([idx[-1], np.full(segments, bottom), nxt[-1]], -1))
    counts = [3] * segments + [4] * (segments * (rings - 2)) + [3] * segments
    indices = np.concatenate([f.ravel() for f in faces]).astype(int)
    mesh = UsdGeom.Mesh.Define(stage, path)
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy((radius * normals).astype(np.float32)))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray(counts))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(indices.astype(np.int32)))
    mesh.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(normals.astype(np.float32)))
    mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateExtentAttr([Gf.Vec3f(-radius), Gf.Vec3f(radius)])
    return mesh


def build_demo_asset(folder: str | os.PathLike, tables: Mapping[str, str | os.PathLike]) -> Path:
    """Write the demo asset in ``folder`` for measured files ``{name: path}``; return the stage.

    The files are copied (hard-linked when possible) into ``asset/tables/``.
    """
    import shutil

    from pxr import Gf, Usd, UsdGeom, UsdShade

    from ..measured import detect_format

    folder = Path(folder)
    tdir = folder / "asset" / "tables"
    tdir.mkdir(parents=True, exist_ok=True)
    formats = {}
    for name, src in tables.items():
        src = Path(src)
        dst = tdir / f"{name}{src.suffix}"
        if not dst.exists() or dst.stat().st_size != src.stat().st_size:
            try:
                os.link(src, dst) if not dst.exists() else shutil.copyfile(src, dst)
            except OSError:
                shutil.copyfile(src, dst)
        formats[name] = (dst.name, detect_format(dst).format)

    looks = Usd.Stage.CreateNew(str(folder / "asset" / "looks.usda"))
    _metadata(looks)
    root = UsdGeom.Scope.Define(looks, "/Looks").GetPrim()
    looks.SetDefaultPrim(root)
    for name, (file, fmt) in formats.items():
        define_measured_material(root, name, f"./tables/{file}", fmt)
    looks.GetRootLayer().Save()

    geo = Usd.Stage.CreateNew(str(folder / "asset" / "geo.usda"))
    _metadata(geo)
    g = UsdGeom.Xform.Define(geo, "/Geo")
    geo.SetDefaultPrim(g.GetPrim())
    for i, name in enumerate(formats):
        s = define_ball(geo, f"/Geo/{name}_ball")
        s.AddTranslateOp().Set(Gf.Vec3d(2.5 * i, 0, 0))
    geo.GetRootLayer().Save()

    shot = Usd.Stage.CreateNew(str(folder / "shot.usda"))
    _metadata(shot)
    world = UsdGeom.Xform.Define(shot, "/World").GetPrim()
    shot.SetDefaultPrim(world)
    lk = shot.DefinePrim("/World/Looks")
    lk.GetReferences().AddReference("./asset/looks.usda")
    gp = shot.DefinePrim("/World/Geo")
    gp.GetPayloads().AddPayload("./asset/geo.usda")
    shot.Load()
    for name in formats:
        ball = shot.GetPrimAtPath(f"/World/Geo/{name}_ball")
        UsdShade.MaterialBindingAPI.Apply(ball).Bind(
            UsdShade.Material(shot.GetPrimAtPath(f"/World/Looks/{name}")))
    shot.GetRootLayer().Save()
    return folder / "shot.usda"


def _metadata(stage) -> None:
    from pxr import UsdGeom

    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, UsdGeom.LinearUnits.meters)
