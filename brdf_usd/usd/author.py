"""Reading and authoring fits, edits and published state on measured materials.

Everything this package authors goes to the stage's **edits layer**
(``<root stem>.edits.usda`` beside the root layer), a sublayer of the root layer that is created
and inserted (strongest) when missing, and written through an ``EditTarget``. The asset's own
layers are never written, except for that one ``subLayers`` entry in the root layer. Provenance
(source hash, tool version, time) goes to the prim's ``customData`` under ``usdbrdf``.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import os
import stat
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import StageError, UnknownModelError, choices
from . import schema as S
from .stage import attr_value

#: Parameter values of a model: floats and 3-tuples.
Params = dict


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def tool_version() -> str:
    from .. import __version__

    return f"brdf_usd {__version__}"


# -- layer metadata --------------------------------------------------------------------------


def stamp_layer(layer, stage=None) -> None:
    """Author the stage metadata usd-core's validators ask of every layer opened on its own:
    ``defaultPrim``, ``metersPerUnit`` and ``upAxis``.

    With ``stage``, the values are the composed stage's (its default prim, units and up axis),
    so a sublayer says what the stage it belongs to says; without one (a material library, no
    geometry), UsdGeom's fallbacks, which readers assume for the unauthored layer anyway. The
    default prim is the stage's (a sublayer opened alone composes what it sublayers, so the
    name holds even before the layer has prims of its own), else the layer's first root prim.
    Values already authored are kept.
    """
    from pxr import UsdGeom

    if stage is not None:
        meters, up = UsdGeom.GetStageMetersPerUnit(stage), UsdGeom.GetStageUpAxis(stage)
        default = stage.GetDefaultPrim()
        name = default.GetName() if default else ""
    else:
        meters, up, name = UsdGeom.LinearUnits.centimeters, UsdGeom.GetFallbackUpAxis(), ""
    if not layer.HasDefaultPrim():
        name = name or next((p.name for p in layer.rootPrims), "")
        if name:
            layer.defaultPrim = name
    info = layer.pseudoRoot
    if "metersPerUnit" not in info.ListInfoKeys():
        info.SetInfo("metersPerUnit", float(meters))
    if "upAxis" not in info.ListInfoKeys():
        info.SetInfo("upAxis", str(up))


# -- the edits layer -------------------------------------------------------------------------


def edits_layer_path(stage) -> Path:
    """Path of the edits layer of a stage: ``<root stem>.edits.usda`` beside the root layer."""
    root = stage.GetRootLayer()
    real = root.realPath
    if not real:
        raise StageError(f"{root.identifier}: the root layer is not a file; cannot add edits")
    p = Path(real)
    return p.with_name(f"{p.stem}.edits.usda")


def _sublayer_ref(root_dir: Path, layer_path: Path) -> str:
    rel = os.path.relpath(layer_path, root_dir)
    return "./" + Path(rel).as_posix()


def find_edits_layer(stage):
    """The edits layer of a stage if it exists and is sublayered, else None."""
    from pxr import Sdf, Tf

    path = edits_layer_path(stage)
    root = stage.GetRootLayer()
    ref = _sublayer_ref(path.parent, path)
    if ref not in list(root.subLayerPaths) and path.name not in list(root.subLayerPaths):
        return None
    try:
        return Sdf.Layer.FindOrOpen(str(path))
    except Tf.ErrorException:  # open_stage names a corrupt sublayer; this is the fallback
        raise StageError(f"{root.identifier}: the edits layer {path} cannot be read; repair "
                         "it or remove it") from None


def _writable(path: Path) -> bool:
    """True when ``path`` may be written: permitted, and (for root too) not marked read-only."""
    try:
        st = path.stat()
    except OSError:
        return False
    return os.access(path, os.W_OK) and bool(st.st_mode & stat.S_IWUSR)


def link_outside(path: Path, folder: Path) -> bool:
    """True when ``path`` is a symbolic link that resolves outside ``folder`` (resolved): the
    one link policy of everything a command writes (root layer, edits layer, ``published/``)."""
    return path.is_symlink() and not path.resolve().is_relative_to(folder.resolve())


def check_writable(stage) -> None:
    """Raise :class:`StageError` unless the edits layer can be written: a root or edits layer
    that is a link pointing outside the stage's folder, a read-only layer, or (when the layer
    must still be made) a read-only folder or root layer are refused before anything is
    computed or written."""
    path = edits_layer_path(stage)
    root = stage.GetRootLayer()
    folder = path.parent.resolve()
    for what, link in (("root layer", Path(root.realPath)), ("edits layer", path)):
        if link_outside(link, folder):
            raise StageError(f"{root.identifier}: the {what} {link} is a link to "
                             f"{link.resolve()}, outside the stage's folder {folder}; refusing "
                             "to write through it (see docs/security.md)")
    if path.exists():
        if not path.is_file():
            raise StageError(f"{root.identifier}: the edits layer {path} is not a file")
        if not _writable(path):
            raise StageError(f"{root.identifier}: the edits layer {path} is read-only")
    elif not os.access(path.parent, os.W_OK):
        raise StageError(f"{root.identifier}: cannot create the edits layer {path} (folder "
                         "not writable)")
    if find_edits_layer(stage) is None and not _writable(Path(root.realPath)):
        raise StageError(f"{root.identifier}: the root layer is read-only; cannot sublayer "
                         f"the edits layer {path}")


def edits_layer(stage):
    """The edits layer, created and sublayered (strongest) into the root layer when missing."""
    from pxr import Sdf

    check_writable(stage)
    layer = find_edits_layer(stage)
    if layer is not None:
        return layer
    path = edits_layer_path(stage)
    root = stage.GetRootLayer()
    if root.identifier.endswith(".usdz") or not os.access(path.parent, os.W_OK):
        raise StageError(f"{root.identifier}: cannot create the edits layer {path}")
    layer = Sdf.Layer.FindOrOpen(str(path)) if path.exists() else None
    if layer is None:
        layer = Sdf.Layer.CreateNew(str(path))
        if layer is None:
            raise StageError(f"{root.identifier}: cannot create the edits layer {path}")
        layer.documentation = (
            f"Edits of {Path(root.realPath).name} by brdf_usd (fits, edits as deltas, "
            "published state). Sublayered by the root layer."
        )
        stamp_layer(layer, stage)
        layer.Save()
    ref = _sublayer_ref(path.parent, path)
    if ref in root.subLayerPaths or path.name in root.subLayerPaths:
        stage.Reload()  # listed but missing (deleted): the stage composes the new layer
        return layer
    root.subLayerPaths.insert(0, ref)
    if not root.Save():
        raise StageError(f"{root.identifier}: cannot save the root layer to add the edits layer")
    return layer


@contextlib.contextmanager
def editing(stage) -> Iterator[object]:
    """Author into the edits layer; on success save it if anything changed."""
    from pxr import Usd

    layer = edits_layer(stage)
    with Usd.EditContext(stage, Usd.EditTarget(layer)):
        yield layer
    if layer.dirty:
        stamp_layer(layer, stage)
    if layer.dirty and not layer.Save():
        raise StageError(f"{layer.identifier}: cannot save the edits layer")


def anchored(layer, path: str | os.PathLike) -> str:
    """An asset path for ``path`` relative to ``layer``'s folder (``./...``)."""
    base = Path(layer.realPath).parent
    try:
        rel = os.path.relpath(Path(path).resolve(), base.resolve())
    except ValueError:  # another drive
        return Path(path).resolve().as_posix()
    return "./" + Path(rel).as_posix() if not rel.startswith("..") else Path(rel).as_posix()


def set_provenance(prim, key: str, data: Mapping) -> None:
    """``customData["usdbrdf"][key] = data`` plus tool and time."""
    prim.SetCustomDataByKey(f"usdbrdf:{key}", {**data, "tool": tool_version(), "time": _now()})


def provenance(prim, key: str) -> dict:
    """``customData["usdbrdf"][key]`` as a dict (``{}`` when absent or not a dictionary)."""
    value = prim.GetCustomDataByKey(f"usdbrdf:{key}")
    return dict(value) if isinstance(value, dict) else {}


# -- value conversion ------------------------------------------------------------------------


def _to_usd(kind: str, value):
    from pxr import Gf

    if kind == "colour":
        return Gf.Vec3f(*(float(v) for v in value))
    return float(value)


def _type(kind: str):
    from pxr import Sdf

    return Sdf.ValueTypeNames.Color3f if kind == "colour" else Sdf.ValueTypeNames.Float


def _from_usd(value):
    if value is None:
        return None
    try:
        return tuple(float(v) for v in value)
    except TypeError:
        return float(value)


def _kind(p) -> str:
    """The :func:`~.stage.attr_value` kind of a model parameter's value or delta."""
    return "colour" if p.kind == "colour" else "scalar"


# -- fits ------------------------------------------------------------------------------------


@dataclass
class StageFit:
    """A fit as stored on a Material (``BrdfFitAPI:<model>``)."""

    model: str
    metric: str
    params: Params
    error: float | None
    sha256: str
    errors: dict = field(default_factory=dict)
    samples: int = 0
    seconds: float = 0.0

    def to_fit(self):
        """The :class:`brdf_usd.fit.Fit` this stands for."""
        from ..fit import Fit

        return Fit(
            model=self.model, metric=self.metric, params=dict(self.params),
            errors=dict(self.errors) or ({self.metric: self.error} if self.error else {}),
            samples=self.samples, seconds=self.seconds, measured_sha256=self.sha256 or None,
        )

    def to_dict(self) -> dict:
        return {
            "model": self.model, "metric": self.metric, "params": self.params,
            "error": self.error, "errors": self.errors, "sha256": self.sha256,
        }


def fit_models(prim) -> list[str]:
    """Models with ``BrdfFitAPI:<model>`` applied, in order."""
    prefix = S.FIT_API + ":"
    return [s[len(prefix):] for s in prim.GetAppliedSchemas() if s.startswith(prefix)]


def read_fit(prim, model: str) -> StageFit | None:
    """The fit of ``model`` on a Material, or None when there is none."""
    if model not in fit_models(prim):
        return None
    from ..models import resolve  # deferred: numpy only when a model is needed
    m = resolve(model)
    params = {}
    for p in m.parameters:
        value = _from_usd(attr_value(prim, S.fit_attr(model, p.name), _kind(p)))
        if value is None:
            return None  # an incomplete fit is no fit
        params[p.name] = value
    metric = attr_value(prim, S.fit_attr(model, "metric"), "text", "")
    error = attr_value(prim, S.fit_attr(model, "error"), "scalar")
    sha = attr_value(prim, S.fit_attr(model, "sha256"), "text", "")
    info = provenance(prim, f"fit:{model}")
    try:  # provenance is advisory: a hand-edited value is ignored
        errors = {str(k): float(v) for k, v in dict(info.get("errors", {})).items()}
        samples, seconds = int(info.get("samples", 0)), float(info.get("seconds", 0.0))
    except (TypeError, ValueError):
        errors, samples, seconds = {}, 0, 0.0
    return StageFit(
        model=model, metric=str(metric), params=params,
        error=None if error is None else float(error), sha256=str(sha),
        errors=errors, samples=samples, seconds=seconds,
    )


def read_fits(prim) -> dict[str, StageFit]:
    """Every complete fit on a Material, by model."""
    out = {}
    for model in fit_models(prim):
        try:
            f = read_fit(prim, model)
        except UnknownModelError:
            continue
        if f is not None:
            out[model] = f
    return out


def write_fit(prim, fit, sha256: str) -> None:
    """Author ``BrdfFitAPI:<model>`` from a :class:`~brdf_usd.fit.Fit` (in the edit target)."""
    from pxr import Sdf

    from ..models import resolve  # deferred: numpy only when a model is needed
    m = resolve(fit.model)
    if fit.model not in fit_models(prim):
        prim.ApplyAPI(S.FIT_API, fit.model)
    for p in m.parameters:
        attr = prim.CreateAttribute(S.fit_attr(fit.model, p.name), _type(p.kind))
        attr.Set(_to_usd(p.kind, fit.params[p.name]))
    prim.CreateAttribute(S.fit_attr(fit.model, "metric"), Sdf.ValueTypeNames.Token).Set(
        fit.metric)
    error = fit.errors.get(fit.metric)
    if error is not None:
        prim.CreateAttribute(S.fit_attr(fit.model, "error"), Sdf.ValueTypeNames.Float).Set(
            float(error))
    prim.CreateAttribute(S.fit_attr(fit.model, "sha256"), Sdf.ValueTypeNames.String).Set(sha256)
    set_provenance(prim, f"fit:{fit.model}", {
        "source_sha256": sha256, "errors": {k: float(v) for k, v in fit.errors.items()},
        "samples": int(fit.samples), "seconds": float(fit.seconds),
    })


def write_measured_sha(prim, sha256: str, stat: list[int] | None = None) -> None:
    """Record the hash of the measured content the fits are made on, and the file's stat
    (``customData["usdbrdf"]["measured"]``) so that an unchanged file is not re-hashed."""
    from pxr import Sdf, Vt

    attr = prim.GetAttribute(S.MEASURED_SHA)
    if not attr:
        attr = prim.CreateAttribute(S.MEASURED_SHA, Sdf.ValueTypeNames.String)
    if attr.Get() != sha256:
        attr.Set(sha256)
    if stat is not None:
        value = {"sha256": sha256, "stat": Vt.Int64Array([int(v) for v in stat])}
        old = prim.GetCustomDataByKey("usdbrdf:measured")
        if not old or old.get("sha256") != sha256 or list(old.get("stat", [])) != list(stat):
            prim.SetCustomDataByKey("usdbrdf:measured", value)


# -- edits -----------------------------------------------------------------------------------


@dataclass
class StageEdit:
    """An edit as stored on a Material (``BrdfEditAPI``): deltas against a base fit."""

    model: str
    deltas: dict
    blend: float = 0.0
    blend_mode: str = "fixed"
    base_metric: str = "log"
    base_sha256: str = ""
    transfer: str = "auto"

    @property
    def blend_value(self) -> float | str:
        """What :func:`brdf_usd.edit.edit` takes: a float or ``"auto"``."""
        return "auto" if self.blend_mode == "auto" else float(self.blend)

    def to_dict(self) -> dict:
        return {
            "model": self.model, "deltas": self.deltas, "blend": self.blend_value,
            "transfer": self.transfer,
            "base": {"model": self.model, "metric": self.base_metric, "sha256": self.base_sha256},
        }


def has_edit(prim) -> bool:
    return prim.HasAPI(S.EDIT_API) and bool(attr_value(prim, S.EDIT_MODEL, "text"))


def read_edit(prim) -> StageEdit | None:
    """The edit on a Material, or None when it has none."""
    if not has_edit(prim):
        return None
    model = str(attr_value(prim, S.EDIT_MODEL, "text"))
    check_models([model], f"{prim.GetPath()}: {S.EDIT_MODEL}")
    from ..models import resolve  # deferred: numpy only when a model is needed
    m = resolve(model)
    deltas = {}
    for p in m.parameters:
        attr = prim.GetAttribute(S.edit_attr(p.name))
        if attr and attr.HasAuthoredValue():
            deltas[p.name] = _from_usd(attr_value(prim, S.edit_attr(p.name), _kind(p)))
    return StageEdit(
        model=model, deltas=deltas,
        blend=float(attr_value(prim, S.EDIT_BLEND, "scalar", 0.0)),
        blend_mode=str(attr_value(prim, S.EDIT_BLEND_MODE, "text") or "fixed"),
        base_metric=str(attr_value(prim, S.EDIT_BASE_METRIC, "text") or "log"),
        base_sha256=str(attr_value(prim, S.EDIT_BASE_SHA, "text") or ""),
        transfer=str(attr_value(prim, S.EDIT_TRANSFER, "text") or "auto"),
    )


def write_edit(prim, edit: StageEdit, base_params: Mapping | None = None) -> None:
    """Author ``BrdfEditAPI`` (deltas, blend, base fit identity) in the edit target."""
    from pxr import Sdf

    from ..models import resolve  # deferred: numpy only when a model is needed
    m = resolve(edit.model)
    if not prim.HasAPI(S.EDIT_API):
        prim.ApplyAPI(S.EDIT_API)
    prim.GetAttribute(S.EDIT_MODEL).Set(edit.model)
    prim.GetAttribute(S.EDIT_BLEND).Set(float(edit.blend))
    prim.GetAttribute(S.EDIT_BLEND_MODE).Set(edit.blend_mode)
    prim.GetAttribute(S.EDIT_TRANSFER).Set(edit.transfer)
    prim.GetAttribute(S.EDIT_BASE_METRIC).Set(edit.base_metric)
    prim.GetAttribute(S.EDIT_BASE_SHA).Set(edit.base_sha256)
    for p in m.parameters:
        name = S.edit_attr(p.name)
        if p.name in edit.deltas:
            value = edit.deltas[p.name]
            if isinstance(value, (tuple, list)):
                attr = prim.CreateAttribute(name, Sdf.ValueTypeNames.Double3)
                from pxr import Gf

                attr.Set(Gf.Vec3d(*(float(v) for v in value)))
            else:
                prim.CreateAttribute(name, Sdf.ValueTypeNames.Double).Set(float(value))
        else:
            attr = prim.GetAttribute(name)
            if attr and attr.HasAuthoredValue():
                attr.Clear()
    set_provenance(prim, "edit", {
        "source_sha256": edit.base_sha256,
        "base_params": {k: list(v) if isinstance(v, tuple) else v
                        for k, v in dict(base_params or {}).items()},
    })



def remove_edit(prim, layer) -> None:
    """Take ``prim``'s edit (its ``brdf:edit:*`` attributes, ``BrdfEditAPI`` and the edit's
    provenance) out of ``layer``, the edits layer and current edit target, leaving no
    ``delete`` entry behind."""
    for name in prim.GetAuthoredPropertyNames():
        if name.startswith("brdf:edit:"):
            prim.RemoveProperty(name)
    _drop_api(layer, prim, S.EDIT_API)
    prim.ClearCustomDataByKey("usdbrdf:edit")


def _drop_api(layer, prim, api: str) -> None:
    """Take ``api`` out of ``prim``'s apiSchemas in ``layer`` (the edits layer), leaving no
    ``delete`` entry behind; :meth:`RemoveAPI` only where a weaker layer applies it too."""
    spec = layer.GetPrimAtPath(prim.GetPath())
    if spec is not None and spec.HasInfo("apiSchemas"):
        op = spec.GetInfo("apiSchemas")
        fields = ("explicitItems",) if op.isExplicit else ("prependedItems", "appendedItems")
        for name in fields:
            items = list(getattr(op, name))
            if api in items:
                setattr(op, name, [i for i in items if i != api])
        spec.SetInfo("apiSchemas", op)
    if prim.HasAPI(api):
        prim.RemoveAPI(api)

def check_models(names, where: str) -> None:
    """Raise UnknownModelError for a name not in MODELS, listing the valid ones."""
    from ..models import MODELS

    for n in names:
        if n not in MODELS:
            raise UnknownModelError(f"{where}: unknown model {n!r}; valid models: "
                                    f"{choices(MODELS)}")
