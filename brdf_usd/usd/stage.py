"""Opening stages and finding their measured materials.

A measured material is a ``UsdShadeMaterial`` with ``MeasuredBrdfAPI`` applied, wherever its
opinions come from (the root layer, sublayers, references or payloads: stages are opened with
every payload loaded). ``brdf:measured:file`` is resolved through Ar relative to the layer that
authored it, so a material referenced from another folder finds its table beside its own layer.
"""

from __future__ import annotations

import math
import os
import stat
from dataclasses import dataclass
from pathlib import Path

from ..errors import AttributeTypeError, PrimNotFoundError, StageError, choices
from ..files import sha256_file
from . import schema as S

_SHA_CACHE: dict[tuple[str, int, int], str] = {}


#: Largest layer file opened (the layers of real assets are kilobytes; USD's parser needs
#: many times a layer's size in memory, see docs/security.md).
MAX_LAYER_BYTES = 64 << 20


def open_stage(path: str | os.PathLike):
    """Open a stage with every payload loaded; a missing or broken file names itself.

    Every layer of the stage (:func:`_open_layers`) is checked before USD opens any of it,
    so a FIFO, device, folder, oversized or unreadable layer is one :class:`StageError`
    naming it instead of a hang, a huge read or a layer USD skips with a warning.
    """
    from pxr import Tf, Usd

    S.register()  # a broken installation (no schema files) says so here, not by losing schemas
    path = Path(path)
    layers = _open_layers(path)
    try:
        stage = Usd.Stage.Open(str(path), Usd.Stage.LoadAll)
    except Tf.ErrorException as exc:
        raise StageError(f"{path}: cannot open stage ({_usd_reason(exc)})") from None
    finally:
        del layers
    if stage is None:
        raise StageError(f"{path}: cannot open stage")
    _check_sublayers(stage)
    # Layers still open elsewhere in this process are shared, not re-read: pick up changes
    # another process saved meanwhile (only layers whose file changed are reloaded).
    stage.Reload()
    return stage


def _check_sublayers(stage) -> None:
    """A sublayer of the stage's layer stack whose file exists but that USD skipped (empty,
    garbage: USD only warns) is a :class:`StageError` naming it."""
    from pxr import Sdf

    stack = stage.GetLayerStack(includeSessionLayers=False)
    loaded = {layer.identifier for layer in stack}
    for layer in stack:
        for sub in layer.subLayerPaths:
            ident = Sdf.ComputeAssetPathRelativeToLayer(layer, sub)
            if ident in loaded or not os.path.isfile(ident):
                continue  # loaded, or missing (USD warns; the edits layer is then made anew)
            raise StageError(f"{layer.identifier}: sublayer {sub!r} ({ident}) cannot be read "
                             "(USD skipped it); repair it or remove it and its subLayers entry")


def _usd_reason(exc: Exception) -> str:
    """The message of a ``Tf.ErrorException``'s last error, without USD's call-site prefix
    (``Error in 'f' at line N in file F : 'message'``), on one line: a parser's message may
    span lines (``...: Expected } at '...' in </m>`` then a newline)."""
    text = " ".join(str(exc).split())
    last = text.rsplit("Error in '", 1)[-1]
    reason = (last.split(" : ", 1)[-1] if " : " in last else last).strip(" '")
    return reason or "unknown error"


def check_layer_file(path: str | os.PathLike, what: str) -> None:
    """Raise :class:`StageError` unless ``path`` (``what`` says which layer of which stage)
    is a regular file of at most :data:`MAX_LAYER_BYTES`; links are followed."""
    from ..files import file_kind

    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise StageError(f"{what}: does not exist") from None
    except OSError as exc:
        raise StageError(f"{what}: cannot be read ({exc.strerror})") from None
    if not stat.S_ISREG(st.st_mode):
        raise StageError(f"{what}: is {file_kind(st.st_mode)}, not a regular file")
    if st.st_size > MAX_LAYER_BYTES:
        raise StageError(f"{what}: is {st.st_size} bytes, larger than a layer may be "
                         f"({MAX_LAYER_BYTES} bytes)")


def check_stage_file(path: str | os.PathLike) -> None:
    """Raise :class:`StageError` unless ``path`` is a stage's root layer that can be read (it
    exists, is a regular file, not too large) and USD is installed (else the import error
    that names the ``usd`` extra): what an operation checks before it takes the stage's lock,
    so that no lock file is made beside a stage that is not there or without USD, then
    opening the stage once under the lock."""
    from pxr import Usd  # noqa: F401 (no USD: the missing extra, before any lock file)

    if not os.path.exists(path):
        raise StageError(f"{path}: stage does not exist")
    check_layer_file(path, f"{path}: stage")


def _open_layers(path: Path) -> list:
    """Check and open, one by one, the root layer and every layer it brings in (sublayers,
    references and payloads, recursively) before the stage is composed; return the opened
    layers (held until the stage has them). A layer that does not exist is left to USD (it
    warns; a missing edits layer is made anew)."""
    from pxr import Sdf, Tf

    check_stage_file(path)
    held, seen = [], set()
    todo = [(str(path), None, "")]
    while todo:
        ident, parent, asset = todo.pop()
        real = os.path.realpath(ident)
        if real in seen:
            continue
        seen.add(real)
        what = (f"{path}: stage" if parent is None
                else f"{path}: layer {asset!r} ({ident}, used by {parent})")
        if parent is not None:
            if not os.path.lexists(ident):
                continue
            check_layer_file(ident, what)
        try:
            layer = Sdf.Layer.FindOrOpen(ident)
        except Tf.ErrorException as exc:
            fix = "repair it" + ("" if parent is None else
                                 " or remove it and the entry that uses it")
            raise StageError(f"{what}: cannot be read ({_usd_reason(exc)}); {fix}") from None
        if layer is None:
            raise StageError(f"{what}: cannot be read as a USD layer")
        held.append(layer)
        for dep in layer.GetCompositionAssetDependencies():
            if not dep:
                continue
            sub = Sdf.ComputeAssetPathRelativeToLayer(layer, dep)
            if sub and "[" not in sub:  # (a file inside a .usdz package is the package's)
                todo.append((sub, layer.identifier, dep))
    return held


def file_stat(path: str | os.PathLike) -> list[int]:
    """``[size, mtime_ns, ctime_ns, inode]``: what changes whenever a file's content may have.

    ``ctime`` cannot be set back by tools that preserve mtimes (``cp -p``, ``shutil.copy2``), and
    a replaced file has another inode, so an unchanged stat means unchanged content.
    """
    st = os.stat(path)
    return [int(st.st_size), int(st.st_mtime_ns), int(st.st_ctime_ns), int(st.st_ino)]


def measured_sha256(path: str | os.PathLike, known: tuple[list, str] | None = None) -> str:
    """SHA-256 of a measured file.

    Cached in-process by path and :func:`file_stat`; ``known = (stat, sha256)`` recorded
    earlier (on the stage) is trusted while the file's stat is still exactly that.
    """
    now = file_stat(path)
    if known is not None and known[1] and list(known[0]) == now:
        return known[1]
    key = (str(Path(path).resolve()), *now)
    sha = _SHA_CACHE.get(key)
    if sha is None:
        sha = _SHA_CACHE[key] = sha256_file(path)
    return sha


@dataclass
class MeasuredMaterial:
    """One measured material of a stage.

    Attributes
    ----------
    prim : the ``Usd.Prim`` of the Material.
    asset : ``brdf:measured:file`` as authored (``""`` when not set).
    file : the file it resolves to, or None when it does not resolve.
    layer : identifier of the layer whose opinion authored ``asset``.
    format : ``brdf:measured:format``.
    recorded_sha256 : ``brdf:measured:sha256`` (the content fits were made on; ``""`` if none).
    """

    prim: object
    asset: str
    file: Path | None
    layer: str
    format: str
    recorded_sha256: str

    @property
    def path(self) -> str:
        """The prim path as a string."""
        return str(self.prim.GetPath())

    @property
    def name(self) -> str:
        return self.prim.GetName()

    def require_file(self) -> Path:
        """The resolved measured file, or :class:`StageError` naming prim, asset and layer."""
        if not self.asset:
            raise StageError(f"{self.path}: {S.MEASURED_FILE} is not set")
        if self.file is not None and self.file.exists() and not self.file.is_file():
            from ..files import file_kind

            raise StageError(
                f"{self.path}: measured file {self.asset!r} (authored in {self.layer}) is "
                f"{file_kind(self.file.stat().st_mode)}, not a regular file")
        if self.file is None or not self.file.is_file():
            raise StageError(
                f"{self.path}: measured file {self.asset!r} (authored in {self.layer}) "
                "does not resolve to an existing file"
            )
        return self.file

    def sha256(self) -> str:
        """SHA-256 of the measured file's current content (the stat recorded with
        ``brdf:measured:sha256`` spares re-hashing a file that has not changed)."""
        known = None
        info = self.prim.GetCustomDataByKey("usdbrdf:measured")
        if (isinstance(info, dict) and self.recorded_sha256
                and info.get("sha256") == self.recorded_sha256):
            known = (list(info.get("stat") or []), self.recorded_sha256)
        return measured_sha256(self.require_file(), known)


#: What each kind of attribute value must be, for :func:`attr_value` and its messages.
_KINDS = {"asset": "an asset path", "text": "a string or token", "scalar": "a finite number",
          "colour": "3 finite numbers (color3f, float3 or double3)"}


def _authoring_spec(attr):
    """The strongest property spec of ``attr`` holding a value (None if none)."""
    return next((s for s in attr.GetPropertyStack() if s.HasDefaultValue()), None)


def authoring_layer(attr) -> str:
    """Identifier of the layer whose opinion gives ``attr`` its value (``""`` if none)."""
    spec = _authoring_spec(attr)
    return spec.layer.identifier if spec is not None else ""


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _fits(kind: str, v) -> bool:
    if kind == "asset":
        from pxr import Sdf

        return isinstance(v, Sdf.AssetPath)
    if kind == "text":
        return isinstance(v, str)
    if kind == "scalar":
        return _is_number(v)
    try:
        return not isinstance(v, str) and len(v) == 3 and all(_is_number(float(x)) for x in v)
    except (TypeError, ValueError):
        return False


def attr_value(prim, name: str, kind: str, default=None):
    """The value of ``prim``'s attribute ``name``, checked to be of ``kind`` (``"asset"``,
    ``"text"``, ``"scalar"`` or ``"colour"``); ``default`` when it has no value.

    A value of another type (a ``string`` where an asset belongs, a ``double3`` delta of a
    scalar) raises :class:`AttributeTypeError` naming the prim, the attribute, its authored
    type and the layer that authored it, and what was expected.
    """
    attr = prim.GetAttribute(name)
    if not attr:
        return default
    try:
        value = attr.Get()
    except Exception as exc:  # USD raises Tf.ErrorException for values it cannot read
        value = exc
    if value is None:
        return default
    if not _fits(kind, value):
        spec = _authoring_spec(attr)
        type_name = spec.typeName if spec is not None else attr.GetTypeName()
        shown = repr(value)[:40] if isinstance(value, (str, int, float)) else ""
        raise AttributeTypeError(
            f"{prim.GetPath()}: {name} is {type_name} {shown}".rstrip()
            + f" (authored in {authoring_layer(attr) or 'no layer'}); expected {_KINDS[kind]}")
    return value


def _material(prim) -> MeasuredMaterial:
    value = attr_value(prim, S.MEASURED_FILE, "asset")
    attr = prim.GetAttribute(S.MEASURED_FILE)
    asset = value.path if value is not None else ""
    resolved = value.resolvedPath if value is not None else ""
    return MeasuredMaterial(
        prim=prim,
        asset=asset,
        file=Path(resolved) if resolved else None,
        layer=authoring_layer(attr) if attr else "",
        format=str(attr_value(prim, S.MEASURED_FORMAT, "text") or "merl"),
        recorded_sha256=str(attr_value(prim, S.MEASURED_SHA, "text") or ""),
    )


def find_materials(stage) -> list[MeasuredMaterial]:
    """Every Material with ``MeasuredBrdfAPI`` of a stage, in namespace order."""
    from pxr import Usd, UsdShade

    out = []
    for prim in Usd.PrimRange.Stage(stage):
        if prim.IsA(UsdShade.Material) and prim.HasAPI(S.MEASURED_API):
            out.append(_material(prim))
    return out


def get_material(stage, prim_path: str) -> MeasuredMaterial:
    """The measured material at ``prim_path``; the error lists the stage's measured materials."""
    materials = find_materials(stage)
    for m in materials:
        if m.path == prim_path:
            return m
    where = stage.GetRootLayer().identifier
    raise PrimNotFoundError(
        f"{where}: {prim_path!r} is not a measured material; measured materials: "
        f"{choices(m.path for m in materials)}"
    )


def select_materials(stage, prim_path: str | None) -> list[MeasuredMaterial]:
    """All measured materials, or the one at ``prim_path``; none at all is a StageError."""
    if prim_path:
        return [get_material(stage, prim_path)]
    materials = find_materials(stage)
    if not materials:
        raise StageError(
            f"{stage.GetRootLayer().identifier}: no Material with {S.MEASURED_API} "
            "(apply it and set brdf:measured:file)"
        )
    return materials
