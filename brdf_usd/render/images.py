"""Images through OpenImageIO: a linear EXR master with metadata, an sRGB PNG, labels.

The EXR holds the linear Rec.709 radiance as rendered (alpha = sphere coverage) and the
material, model and parameters as ``brdf_usd:*`` attributes. The PNG is the display image:
exposure (2^EV) then OpenImageIO's colour management (OCIO: ``lin_rec709`` ->
``srgb_rec709_scene``, OIIO's built-in config unless $OCIO names another that has both), 8 bits.
Writes are atomic: a temporary file beside the target, then a rename.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..errors import FormatError, OutputError, RenderError
from ..files import jsonable

LINEAR = "lin_rec709"
DISPLAY = "srgb_rec709_scene"
#: Prefix of the metadata attributes written to EXR and PNG files.
ATTR_PREFIX = "brdf_usd:"


def _oiio():
    import OpenImageIO as oiio

    return oiio


def _buf(image: np.ndarray):
    oiio = _oiio()
    return oiio.ImageBuf(np.ascontiguousarray(image))


def _write(buf, path: Path, dtype, metadata: Mapping | None) -> Path:
    oiio = _oiio()
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise OutputError(f"{path}: output folder {folder} does not exist")
    for key, value in (metadata or {}).items():
        name = key if ":" in key else ATTR_PREFIX + key
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if path.suffix.lower() == ".png":  # PNG keeps text chunks only
                buf.specmod().attribute(name, repr(float(value)))
            else:
                buf.specmod().attribute(name, float(value))
        elif isinstance(value, str):
            buf.specmod().attribute(name, value)
        else:
            buf.specmod().attribute(name, json.dumps(value, default=_jsonable))
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=folder)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write to {folder} ({exc.strerror})") from None
    os.close(fd)
    try:
        if not buf.write(tmp, dtype):
            raise OutputError(f"{path}: cannot write image ({buf.geterror() or oiio.geterror()})")
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write ({exc.strerror})") from None
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
    return path


def _jsonable(value):
    """Metadata values: plain JSON where possible, else their text."""
    try:
        return jsonable(value)
    except TypeError:
        return str(value)


def write_exr(path: str | os.PathLike, image: np.ndarray, metadata: Mapping | None = None) -> Path:
    """Write a linear float image (H, W, C) as a float EXR with ``metadata`` attributes.

    Strings are stored as they are, numbers as floats, anything else as JSON; names without a
    ``:`` get the ``brdf_usd:`` prefix. The colour space is recorded as ``lin_rec709``.
    """
    oiio = _oiio()
    buf = _buf(np.asarray(image, np.float32))
    buf.specmod().attribute("oiio:ColorSpace", LINEAR)
    buf.specmod().attribute("compression", "zip")
    return _write(buf, Path(path), oiio.FLOAT, metadata)


def _convert(rgb: np.ndarray, src: str, dst: str) -> np.ndarray:
    """Float RGB (..., 3) from colour space ``src`` to ``dst`` through OCIO (OIIO's built-in
    config when $OCIO names one without both spaces)."""
    oiio = _oiio()
    rgb = np.asarray(rgb, np.float32)
    flat = np.ascontiguousarray(rgb.reshape(1, -1, 3) if rgb.ndim != 3 else rgb)
    buf = _buf(np.nan_to_num(flat, nan=0.0, posinf=0.0, neginf=0.0))
    out = oiio.ImageBufAlgo.colorconvert(buf, src, dst)
    if out.has_error:  # $OCIO names a config without these spaces: OIIO's built-in one
        out.geterror()
        out = oiio.ImageBufAlgo.colorconvert(buf, src, dst, colorconfig="ocio://default")
    if out.has_error:
        raise RenderError(f"colour conversion {src} -> {dst} failed ({out.geterror()}); "
                          "check $OCIO")
    return np.asarray(out.get_pixels(oiio.FLOAT), np.float32).reshape(rgb.shape)


def to_display(image: np.ndarray, exposure: float = 0.0) -> np.ndarray:
    """Linear (H, W, >=3) to display sRGB uint8 (H, W, 3): 2^exposure, OCIO, clamp, round.
    The one display path: previews, contact sheets, the editor's frames and colour swatches."""
    rgb = np.asarray(image, np.float32)[..., :3] * np.float32(2.0**exposure)
    px = _convert(rgb, LINEAR, DISPLAY)
    return np.round(np.clip(px, 0.0, 1.0) * 255.0).astype(np.uint8)


def from_display(rgb: np.ndarray) -> np.ndarray:
    """Display sRGB floats in [0, 1] (..., 3) to linear Rec.709 (float64): the inverse of
    :func:`to_display`'s conversion, for colours chosen on a display (the false-colour map)."""
    return _convert(np.asarray(rgb, np.float64), DISPLAY, LINEAR).astype(np.float64)


def png_bytes(pixels: np.ndarray, level: int = 1) -> bytes:
    """Display-ready uint8 pixels (H, W, 3) as PNG bytes, through OpenImageIO (zlib ``level``,
    no row filter: ~1 ms for the editor's 192 px frames). OIIO writes files only, so the PNG
    goes through a temporary file in a memory-backed folder where there is one."""
    oiio = _oiio()
    px = np.ascontiguousarray(np.asarray(pixels, np.uint8)[..., :3])
    spec = oiio.ImageSpec(px.shape[1], px.shape[0], 3, "uint8")
    spec.attribute("oiio:ColorSpace", DISPLAY)
    spec.attribute("png:compressionLevel", int(level))
    spec.attribute("png:filter", 8)  # PNG_FILTER_NONE: what the fast level is worth with
    folder = "/dev/shm" if os.path.isdir("/dev/shm") else None
    fd, tmp = tempfile.mkstemp(prefix=".usdbrdf.", suffix=".png", dir=folder)
    os.close(fd)
    try:
        out = oiio.ImageOutput.create(tmp)
        if out is None or not out.open(tmp, spec) or not out.write_image(px) or not out.close():
            raise RenderError(f"cannot encode a PNG ({oiio.geterror()})")
        with open(tmp, "rb") as f:
            return f.read()
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)


def write_png(path: str | os.PathLike, image: np.ndarray, exposure: float = 0.0,
              metadata: Mapping | None = None) -> Path:
    """Write a linear image as an sRGB 8-bit PNG (see :func:`to_display`)."""
    oiio = _oiio()
    buf = _buf(to_display(image, exposure))
    buf.specmod().attribute("oiio:ColorSpace", DISPLAY)
    return _write(buf, Path(path), oiio.UINT8, metadata)


def write_display(path: str | os.PathLike, pixels: np.ndarray,
                  metadata: Mapping | None = None) -> Path:
    """Write display-ready uint8 pixels (H, W, 3) as they are (PNG)."""
    oiio = _oiio()
    buf = _buf(np.asarray(pixels, np.uint8))
    buf.specmod().attribute("oiio:ColorSpace", DISPLAY)
    return _write(buf, Path(path), oiio.UINT8, metadata)


def write_image_pair(out_path: str | os.PathLike, image: np.ndarray, exposure: float = 0.0,
                     metadata: Mapping | None = None,
                     exr: str | os.PathLike | None = None) -> tuple[Path, Path]:
    """The PNG at ``out_path`` (``.png`` added if it has another suffix) and the EXR master
    ``exr`` (default beside it, same stem, ``.exr``); returns (png, exr)."""
    out_path = Path(out_path)
    png = out_path if out_path.suffix.lower() == ".png" else out_path.with_suffix(".png")
    exr = png.with_suffix(".exr") if exr is None else Path(exr)
    meta = {**(metadata or {}), "exposure": float(exposure)}
    write_exr(exr, image, meta)
    write_png(png, image, exposure, meta)
    return png, exr


def read_image(path: str | os.PathLike) -> tuple[np.ndarray, dict]:
    """Pixels (H, W, C) float32 (8-bit files scaled to [0, 1]) and the attributes of a file."""
    oiio = _oiio()
    path = Path(path)
    if not path.is_file():
        raise FormatError(f"{path}: no such image")
    buf = oiio.ImageBuf(str(path))
    px = buf.get_pixels(oiio.FLOAT)
    if buf.has_error or px is None:
        raise FormatError(f"{path}: cannot read image ({buf.geterror()})")
    spec = buf.spec()
    attrs = {a.name: a.value for a in spec.extra_attribs}
    return np.asarray(px, np.float32), attrs


# -- labels --------------------------------------------------------------------------------

#: OpenImageIO's font for labels (the OIIO wheel ships it); the bitmap font is the fallback.
FONT = "DroidSans"

# A 3x5 bitmap font: per glyph five rows top to bottom, each an octal digit of three pixels.
_GLYPHS = {
    "A": "25755", "B": "65656", "C": "34443", "D": "65556", "E": "74647", "F": "74644",
    "G": "34553", "H": "55755", "I": "72227", "J": "11152", "K": "55655", "L": "44447",
    "M": "57755", "N": "65555", "O": "25552", "P": "65644", "Q": "25563", "R": "65655",
    "S": "34216", "T": "72222", "U": "55557", "V": "55552", "W": "55775", "X": "55255",
    "Y": "55222", "Z": "71247", "0": "75557", "1": "26227", "2": "61247", "3": "61216",
    "4": "55711", "5": "74616", "6": "34757", "7": "71222", "8": "75757", "9": "75716",
    " ": "00000", ".": "00002", ",": "00024", "-": "00700", "+": "02720", ":": "02020",
    "=": "07070", "|": "22222", "(": "12221", ")": "42224", "/": "11244", "%": "51245",
    "_": "00007", "?": "61202", "'": "22000", "^": "25000", "<": "12421", ">": "42124",
}


def bitmap_text(text: str, scale: int = 2) -> np.ndarray:
    """A (5 s, 4 s len - s) float mask of ``text`` in the built-in 3x5 font (unknown -> '?')."""
    s = max(1, int(scale))
    cols = []
    for ch in text.upper():
        code = _GLYPHS.get(ch, _GLYPHS["?"])
        rows = np.array([[(int(d) >> (2 - b)) & 1 for b in range(3)] for d in code], np.float32)
        cols.append(np.pad(rows, ((0, 0), (0, 1))))
    mask = np.concatenate(cols, axis=1)[:, :-1] if cols else np.zeros((5, 0), np.float32)
    return np.kron(mask, np.ones((s, s), np.float32))


def draw_text(image: np.ndarray, x: int, y: int, text: str, size: int = 12,
              colour=(1.0, 1.0, 1.0), bitmap: bool | None = None) -> np.ndarray:
    """Draw ``text`` with its top-left corner at (x, y) and glyphs ``size`` pixels high.

    OpenImageIO's ``render_text`` with :data:`FONT` where it works, else the built-in bitmap
    font (forced with ``bitmap=True`` or the environment variable ``BRDF_USD_BITMAP_FONT=1``).
    Returns a new float32 image.
    """
    oiio = _oiio()
    img = np.array(image, np.float32)  # a copy: the input stays as it was
    colour = [float(c) for c in colour][: img.shape[2]]
    if bitmap is None:
        bitmap = os.environ.get("BRDF_USD_BITMAP_FONT", "") == "1"
    if not bitmap:
        buf = oiio.ImageBuf(img)
        baseline = int(y + round(size * 0.85))
        if oiio.ImageBufAlgo.render_text(buf, int(x), baseline, text, int(size), FONT, colour):
            return np.asarray(buf.get_pixels(oiio.FLOAT), np.float32).reshape(img.shape)
    mask = bitmap_text(text, max(1, round(size / 6)))
    h, w = img.shape[:2]
    y0, x0 = max(int(y), 0), max(int(x), 0)
    y1, x1 = min(int(y) + mask.shape[0], h), min(int(x) + mask.shape[1], w)
    if y1 > y0 and x1 > x0:
        m = mask[y0 - int(y) : y1 - int(y), x0 - int(x) : x1 - int(x), None]
        img[y0:y1, x0:x1] = img[y0:y1, x0:x1] * (1.0 - m) + m * np.asarray(colour, np.float32)
    return img
