"""Converting a JSON material folder of an earlier usdbrdf (``usdbrdf db add DIR``) into the
library stage, once (``usdbrdf db convert DIR -o library.usda``).

Such a folder holds ``index.json``::

    {"version": 1, "materials": {NAME: {"file": "materials/NAME.binary", "sha256": ...,
                                        "format": "merl", "fits": {MODEL: Fit.to_dict()}}}}

Each material becomes a library Material referencing its file where it lies in the folder
(keep the folder's files; ``index.json`` is no longer read), with the fits the index stored
(none is made again). A name that is no USD prim name is made one (``gold-paint`` ->
``gold_paint``; the file's stem still finds it). Everything is checked before the library is
written: a file that is missing or no longer has the hash its fits were made on is one error,
and the library is left as it was; the folder is never modified.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from ..errors import DatabaseError, HashMismatchError
from ..usd.library import (
    JSON_INDEX,
    Library,
    Update,
    check_library_path,
    library_lock,
    unique_name,
    write_library,
)

#: Version of the ``index.json`` layout that is read.
JSON_VERSION = 1


def read_json_folder(folder: str | os.PathLike) -> dict:
    """The ``materials`` of a JSON material folder's index, checked to be one."""
    folder = Path(folder)
    index = folder / JSON_INDEX
    if not index.is_file():
        raise DatabaseError(f"{folder}: not a JSON material folder (no {JSON_INDEX})")
    try:
        data = json.loads(index.read_text())
        materials = data["materials"]
        if not isinstance(materials, dict) or data.get("version") != JSON_VERSION:
            raise ValueError("unexpected layout")
        for rec in materials.values():
            if not (isinstance(rec["file"], str) and isinstance(rec["sha256"], str)
                    and isinstance(rec["fits"], dict)):
                raise ValueError("unexpected record")
    except (ValueError, KeyError, TypeError, OSError) as exc:
        raise DatabaseError(f"{index}: not a material database index ({exc})") from None
    return materials


def _updates(folder: Path, materials: dict) -> list[tuple[str, Update]]:
    """``(old name, update)`` of every material, files and hashes checked (names not yet
    made)."""
    from ..files import sha256_file
    from ..fit import Fit

    out = []
    for name, rec in sorted(materials.items()):
        path = (folder / rec["file"]).resolve()
        if not path.is_file():
            raise DatabaseError(f"{folder}: material {name!r}: file {path} is missing; nothing "
                                "was converted")
        sha = sha256_file(path)
        if sha != rec["sha256"]:
            raise HashMismatchError(f"{path}: material {name!r} no longer matches the hash its "
                                    "fits were made on; nothing was converted (add the file "
                                    "with `usdbrdf db add` to refit it)")
        try:
            fits = [Fit.from_dict(d) for d in rec["fits"].values()]
        except (KeyError, TypeError, ValueError) as exc:
            raise DatabaseError(f"{folder}: material {name!r}: a stored fit is unreadable "
                                f"({exc}); nothing was converted") from None
        fits = [f for f in fits if f.measured_sha256 in (None, sha)]
        out.append((name, Update("", path, str(rec.get("format") or ""), sha, fits)))
    return out


def convert_json(folder: str | os.PathLike, library: str | os.PathLike) -> dict[str, str]:
    """Convert the JSON material folder ``folder`` into the library ``library`` (created, or
    added to; module docstring).

    Returns
    -------
    ``{old name: library material name}``. A file the library already has keeps its
    material's name and gets the folder's fits.
    """
    from ..measured import detect_format

    folder = Path(folder)
    library = check_library_path(library)
    pending = _updates(folder, read_json_folder(folder))
    for _, u in pending:
        u.format = u.format or detect_format(u.file).format
    names: dict[str, str] = {}
    with library_lock(library):
        now = Library.open(library) if library.exists() else Library(library, {})
        by_file = {e.file.resolve(): e.name for e in now.entries.values() if e.file is not None}
        taken = set(now.entries)
        for old, u in pending:
            u.name = by_file.get(u.file) or unique_name(old, taken)
            names[old] = u.name
        write_library(library, (), [u for _, u in pending])
    return names
