"""Versioned, immutable publish products (``published/v001/``, ``v002/``, ...) and the one
sublayer of the edits layer that points the working stage at one of them.

A version is a folder holding everything one publish made (edited tables, MaterialX sidecars,
previews), its layer ``publish.usda`` (the published opinions) and ``manifest.json`` (the
sha256 of every other file of the version, and the inputs it was made from). It is built in a
hidden staging folder beside the versions and renamed into place only once complete, then made
read-only; a version is never written again. The working stage's edits layer sublayers exactly
one ``vNNN/publish.usda``: switching versions is rewriting that one entry (the layer is saved by
USD through a temporary file and a rename, so the switch is atomic).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import re
import shutil
import stat
from dataclasses import dataclass
from pathlib import Path

from ..errors import OutputError, StageError
from ..files import atomic_write, sha256_file

LAYER_NAME = "publish.usda"
MANIFEST_NAME = "manifest.json"
#: Bumped when the layout of a version (its files, its manifest) changes.
MANIFEST_FORMAT = 1
#: Previews rendered once per key, shared by every version (hard links into the versions).
CACHE_DIR = ".cache"

_VERSION = re.compile(r"^v(\d{3,})$")
_STAGING = re.compile(r"^\.v\d{3,}\.[0-9]+\.staging$")
#: A sublayer path that points at a version's layer.
_POINTER = re.compile(r"(^|/)v(\d{3,})/" + re.escape(LAYER_NAME) + r"$")


def version_name(number: int) -> str:
    """``v001`` for 1 (at least three digits)."""
    return f"v{number:03d}"


@dataclass(frozen=True)
class Version:
    """One finished version folder."""

    number: int
    folder: Path

    @property
    def name(self) -> str:
        return version_name(self.number)

    @property
    def layer(self) -> Path:
        return self.folder / LAYER_NAME

    @property
    def manifest_path(self) -> Path:
        return self.folder / MANIFEST_NAME


def list_versions(out: Path) -> list[Version]:
    """Finished versions in ``out``, oldest first."""
    found = []
    if out.is_dir():
        for p in out.iterdir():
            m = _VERSION.match(p.name)
            if m and p.is_dir() and not p.is_symlink():
                found.append(Version(int(m.group(1)), p))
    return sorted(found, key=lambda v: v.number)


def read_manifest(version: Version) -> dict:
    """The manifest of a version; :class:`OutputError` naming it when unreadable or malformed."""
    path = version.manifest_path
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise OutputError(f"{path}: manifest missing") from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise OutputError(f"{path}: manifest unreadable ({exc})") from None
    if (not isinstance(data, dict) or not isinstance(data.get("files"), dict)
            or not isinstance(data.get("materials"), list)
            or data.get("format") != MANIFEST_FORMAT):
        raise OutputError(f"{path}: not a usdbrdf manifest (format {MANIFEST_FORMAT})")
    return data


#: The content hashes verified in a folder of versions, by stat (:func:`check_files`).
VERIFIED_NAME = "verified.json"


def _stamp(st: os.stat_result) -> list[int]:
    """What changes whenever a file's content may have: ``ctime`` too, which no tool can set
    back (restoring the modification time after a write changes it), and the inode."""
    return [int(st.st_dev), int(st.st_ino), int(st.st_size), int(st.st_mtime_ns),
            int(st.st_ctime_ns)]


def load_verified(out: Path) -> dict:
    """``{"v001/name": [dev, ino, size, mtime_ns, ctime_ns, sha256]}``: the files of ``out``'s
    versions whose sha256 was verified (or written) while their stat was that."""
    try:
        data = json.loads((out / CACHE_DIR / VERIFIED_NAME).read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def save_verified(out: Path, verified: dict) -> None:
    """Keep what :func:`check_files` verified (best effort: a read-only folder keeps none)."""
    with contextlib.suppress(OSError, OutputError):
        (out / CACHE_DIR).mkdir(exist_ok=True)
        with atomic_write(out / CACHE_DIR / VERIFIED_NAME) as f:
            f.write(json.dumps(verified, sort_keys=True).encode())


def remember(verified: dict, version: Version, files: dict) -> None:
    """Record the files of a version just made (their hashes are the manifest's)."""
    for name, entry in files.items():
        with contextlib.suppress(OSError, KeyError, TypeError):
            st = (version.folder / name).stat()
            verified[f"{version.name}/{name}"] = [*_stamp(st), entry["sha256"]]


def check_files(version: Version, manifest: dict, *, hashes: bool = True,
                verified: dict | None = None) -> list[str]:
    """What is wrong with a version's files against its manifest: missing, changed (sha256;
    only size and modification time when ``hashes`` is False), or not listed. Empty when
    intact.

    ``verified`` (:func:`load_verified`) spares re-hashing a file whose stat, ``ctime`` and
    inode included, is the one it had when its hash was last verified; it gains the files
    verified here."""
    problems = []
    listed = manifest["files"]
    for name, entry in sorted(listed.items()):
        path = version.folder / name
        if not isinstance(entry, dict) or "/" in name:
            problems.append(f"{name}: not a manifest entry")
            continue
        try:
            st = path.stat()
        except OSError:
            problems.append(f"{name}: missing")
            continue
        if st.st_size != entry.get("size"):
            problems.append(f"{name}: size changed")
        elif not hashes and st.st_mtime_ns != entry.get("mtime_ns"):
            problems.append(f"{name}: modified")
        elif hashes:
            key = f"{version.name}/{name}"
            if verified is not None and verified.get(key) == [*_stamp(st), entry.get("sha256")]:
                continue
            if sha256_file(path) != entry.get("sha256"):
                problems.append(f"{name}: content changed")
            elif verified is not None:
                verified[key] = [*_stamp(st), entry.get("sha256")]
    for p in version.folder.iterdir():
        if p.name not in listed and p.name != MANIFEST_NAME:
            problems.append(f"{p.name}: not in the manifest")
    return problems


def file_entry(path: Path, sha256: str | None = None) -> dict:
    """A manifest entry (size, modification time, sha256) of one file; the hash is computed
    when not given. (Hard links and permission changes leave the modification time alone.)"""
    st = path.stat()
    return {"size": st.st_size, "mtime_ns": st.st_mtime_ns, "sha256": sha256 or sha256_file(path)}


# -- building a version --------------------------------------------------------------------


def staging_folder(out: Path, number: int) -> Path:
    """A new, empty hidden folder in ``out`` to build version ``number`` in."""
    out.mkdir(parents=True, exist_ok=True)
    folder = out / f".{version_name(number)}.{os.getpid()}.staging"
    if folder.exists():
        remove_tree(folder)
    folder.mkdir()
    return folder


def write_manifest(folder: Path, manifest: dict) -> Path:
    """Write ``manifest.json`` into a staging folder (atomically)."""
    path = folder / MANIFEST_NAME
    with atomic_write(path) as f:
        f.write(json.dumps(manifest, indent=1, sort_keys=True).encode())
    return path


def squatters(out: Path) -> list[str]:
    """Entries of ``out`` named like a version that are not one (a link, dangling or not, a
    file): a publish would have to write through or beside them, so it stops first."""
    found = []
    if out.is_dir():
        for p in sorted(out.iterdir()):
            if _VERSION.match(p.name) and (p.is_symlink() or not p.is_dir()):
                kind = "a link" if p.is_symlink() else "not a folder"
                found.append(f"{p}: is {kind}, not a version folder; remove it")
    return found


def finish(staging: Path, out: Path, number: int) -> Version:
    """Rename a complete staging folder into place as the next free version number from
    ``number`` on, and make it read-only; return it."""
    while True:
        target = out / version_name(number)
        if os.path.islink(target) or (target.exists() and not target.is_dir()):
            raise OutputError(f"{target}: is not a version folder; remove it and publish again")
        if not target.exists():
            try:
                os.rename(staging, target)  # fails when another publisher took that number
                break
            except OSError:
                if not target.exists():
                    raise
        number += 1
    make_read_only(target)
    return Version(number, target)


def make_read_only(folder: Path) -> None:
    """Files 0444 and the folder 0555 (the owner restores write access to prune)."""
    for p in folder.iterdir():
        if p.is_file() and not p.is_symlink():
            with contextlib.suppress(OSError):
                os.chmod(p, 0o444)
    os.chmod(folder, 0o555)


def remove_tree(folder: Path) -> None:
    """Remove a version or staging folder, read-only or not."""
    with contextlib.suppress(OSError):
        os.chmod(folder, stat.S_IRWXU)
    shutil.rmtree(folder, ignore_errors=True)


def discard_version(version: Version) -> None:
    """Remove a finished version: renamed to a staging name first, so that a removal cut
    short never leaves a partial folder under a version's name."""
    doomed = version.folder.with_name(f".{version.name}.{os.getpid()}.staging")
    with contextlib.suppress(OSError):
        os.chmod(version.folder, stat.S_IRWXU)  # a folder's write access is needed to rename it
    os.rename(version.folder, doomed)
    remove_tree(doomed)


def clean_staging(out: Path) -> list[Path]:
    """Remove staging folders of publishes that were killed mid-way (call under the lock)."""
    removed = []
    if out.is_dir():
        for p in out.iterdir():
            if _STAGING.match(p.name) and p.is_dir():
                remove_tree(p)
                removed.append(p)
    return removed


def link_or_copy(src: Path, dst: Path) -> None:
    """``dst`` as a hard link to ``src`` (same content, no copy), else a copy."""
    try:
        os.link(src, dst)
    except OSError:
        shutil.copyfile(src, dst)


def now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


# -- the pointer ---------------------------------------------------------------------------


def pointer_index(layer) -> int | None:
    """Index of the version pointer in a layer's ``subLayerPaths``, None when it has none."""
    for i, p in enumerate(layer.subLayerPaths):
        if _POINTER.search(p.replace("\\", "/")):
            return i
    return None


def pointed_version(layer, out: Path) -> int | None:
    """The number of the version of ``out`` the layer's pointer names, else None."""
    i = pointer_index(layer)
    if i is None:
        return None
    path = Path(layer.realPath).parent / layer.subLayerPaths[i]
    m = _VERSION.match(path.parent.name)
    try:
        same = path.parent.parent.resolve() == out.resolve()
    except OSError:
        same = False
    return int(m.group(1)) if m and same else None


def point_to(stage, version: Version) -> bool:
    """Make the stage's edits layer sublayer ``version``'s layer (replacing the pointer it has,
    if any; weakest of its sublayers otherwise), and save it. Returns whether it changed."""
    from . import author as A

    layer = A.edits_layer(stage)
    asset = A.anchored(layer, version.layer)
    i = pointer_index(layer)
    legacy = clear_legacy(layer)
    if i is not None and layer.subLayerPaths[i] == asset and not legacy:
        return False
    if i is None:
        layer.subLayerPaths.append(asset)
    elif layer.subLayerPaths[i] != asset:
        layer.subLayerPaths[i] = asset
    if not layer.Save():
        raise StageError(f"{layer.identifier}: cannot save the edits layer")
    return True


#: What publishes before versions authored on each material in the edits layer.
_LEGACY_ATTRS = ("brdf:published:file", "brdf:published:sha256", "brdf:published:mtlx",
                 "outputs:surface", "outputs:mtlx:surface", "outputs:usdbrdf:surface")
_LEGACY_CHILDREN = ("MeasuredBrdf", "UsdPreviewSurface", "OpenPBRSurface")


def clear_legacy(layer) -> bool:
    """Remove, from the edits layer, the published state earlier publishes authored there (it
    would hide the version's); only on prims that carry ``brdf:published:file`` in it.
    Returns whether anything was removed (the layer is not saved)."""
    from pxr import Sdf

    paths = []
    layer.Traverse(Sdf.Path.absoluteRootPath,
                   lambda p: paths.append(p) if p.IsPrimPath() else None)
    changed = False
    for path in paths:
        spec = layer.GetPrimAtPath(path)
        if spec is None or _LEGACY_ATTRS[0] not in spec.properties:
            continue
        changed = True
        for name in _LEGACY_ATTRS:
            prop = spec.properties.get(name)
            if prop is not None:
                spec.RemoveProperty(prop)
        for name in _LEGACY_CHILDREN:
            child = spec.nameChildren.get(name)
            if child is not None:
                del spec.nameChildren[name]
        custom = dict(spec.customData)
        ours = dict(custom.get("usdbrdf") or {})
        if ours.pop("published", None) is not None:
            if ours:
                custom["usdbrdf"] = ours
            else:
                custom.pop("usdbrdf")
            spec.ClearInfo("customData")
            for k, v in custom.items():
                spec.SetInfoDictionaryValue("customData", k, v)
        info = dict(spec.assetInfo)
        if info.pop("previews", None) is not None:
            spec.ClearInfo("assetInfo")
            for k, v in info.items():
                spec.SetInfoDictionaryValue("assetInfo", k, v)
        if spec.HasInfo("apiSchemas"):
            op = spec.GetInfo("apiSchemas")
            kept = [s for s in op.prependedItems if s != "AssetPreviewsAPI"]
            if len(kept) != len(op.prependedItems):
                op.prependedItems = kept
                spec.SetInfo("apiSchemas", op)
    return changed


def over_ancestors(layer) -> None:
    """Make every prim of a version's layer an ``over`` but the shaders it defines (defining a
    child defines its ancestors; the stage defines those)."""
    from pxr import Sdf

    def visit(path):
        if path.IsPrimPath():
            spec = layer.GetPrimAtPath(path)
            if spec.typeName != "Shader":
                spec.specifier = Sdf.SpecifierOver

    layer.Traverse(Sdf.Path.absoluteRootPath, visit)
