"""Contact sheets like the paper's Figure 1, and BRDF slice images.

One row per material, five columns: measured | analytic fit | edited measured | edited analytic
| |residual|, in false colour with its scale bar. The residual is, by default, the edit's own
as the paper's Figure 1 shows it, |rho(p_edit) - rho(p_fit)| (what the edit changes), or with
``residual="fit"`` |measured - analytic fit| (what the fit misses and the edit keeps). The
edited measured column is the table edit's own (:class:`~brdf_usd.edit.EditSession`: its transfer,
eps and tau). Slices show rho over theta_h
(x, 0 -> 90 degrees) and theta_d (y, 0 at the top -> 90 degrees) at phi_d = 90 degrees,
computed with the numpy BRDFs (no OpenGL needed).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from .._progress import progress
from ..colour import luminance
from ..edit.transfer import DEFAULT_TRANSFER
from ..errors import ParameterValueError, choices
from .images import draw_text, from_display, write_image_pair
from .previews import Renderer, Shading
from .scene import Scene

COLUMNS = ("measured", "analytic fit", "edited measured", "edited analytic", "|residual|")
#: What the residual column shows: the edit's residual or the fit's.
RESIDUALS = ("edit", "fit")

# Anchor colours (display sRGB, 0..255) of the false-colour map, dark -> bright (inferno-like).
_MAP = np.array([
    [0, 0, 4], [40, 11, 84], [101, 21, 110], [159, 42, 99], [212, 72, 66], [245, 125, 21],
    [250, 193, 39], [252, 255, 164],
], np.float64) / 255.0


@dataclass(frozen=True)
class SheetRow:
    """One material of a sheet: its measured BRDF, fit and edit (with the edit's transfer, and
    the fit's log-metric error that the auto transfer's trust depends on, if known)."""

    name: str
    measured: object
    model: str
    fit_params: Mapping
    edited_params: Mapping | None = None
    blend: float | str = 0.0
    transfer: str = DEFAULT_TRANSFER
    fit_error: float | None = None

    @cached_property
    def editor(self):
        """The :class:`~brdf_usd.edit.EditSession` of the row's edit."""
        from ..edit import EditSession

        return EditSession(self.measured, self.model, self.fit_params, prepare=False,
                           transfer=self.transfer, fit_error=self.fit_error)

    @property
    def blend_value(self) -> float:
        """The blend used: ``"auto"`` resolved from the editor's lost fraction."""
        if self.blend == "auto":
            from ..edit import auto_blend

            return auto_blend(self.editor.clamped_fraction(self.edited_params or {}))
        return float(self.blend)

    def shadings(self, interpolation: str = "linear") -> list[Shading]:
        """Measured, analytic fit, edited measured, edited analytic."""
        edited = self.editor.edited(self.edited_params or {})  # complete, over the fit
        return [
            Shading("measured", self.model, self.fit_params, None, 0.0, self.measured,
                    interpolation),
            Shading("analytic", self.model, self.fit_params),
            Shading.for_editor(self.editor, edited, self.blend_value, interpolation),
            Shading("analytic", self.model, edited),
        ]


def false_colour(values: np.ndarray, vmax: float) -> np.ndarray:
    """Values (...,) in [0, vmax] to linear RGB (..., 3) of the false-colour map."""
    t = np.clip(np.nan_to_num(np.asarray(values, np.float64) / max(vmax, 1e-30)), 0.0, 1.0)
    x = t * (len(_MAP) - 1)
    i = np.minimum(np.floor(x).astype(int), len(_MAP) - 2)
    f = (x - i)[..., None]
    return from_display(_MAP[i] * (1.0 - f) + _MAP[i + 1] * f)


def robust_max(arrays: Sequence[np.ndarray], q: float = 99.5) -> float:
    """The ``q``-th percentile of the non-zero values of ``arrays`` (a spike does not set the
    scale; larger values saturate at the top of the map)."""
    v = np.concatenate([np.asarray(a, np.float64).ravel() for a in arrays])
    v = v[np.isfinite(v) & (v > 0)]
    return float(np.percentile(v, q)) if v.size else 1e-6


def _fmt(v: float) -> str:
    return f"{v:.3g}"


def _grid(tiles: list[list[np.ndarray]], names: Sequence[str], titles: Sequence[str],
          vmax: float, bar_label: str) -> np.ndarray:
    """Lay tiles out (rows x 5 linear RGB tiles) with titles, row names and the scale bar."""
    size = tiles[0][0].shape[0]
    font = max(10, size // 16)
    gap = max(2, size // 64)
    strip = font + 2 * gap
    bar_w = max(24, size // 3)
    cols = len(titles)
    width = cols * size + (cols + 1) * gap + bar_w
    height = strip + len(tiles) * (strip + size + gap) + gap
    sheet = np.full((height, width, 3), 0.02, np.float32)
    for c, title in enumerate(titles):
        sheet = draw_text(sheet, gap + c * (size + gap) + gap, gap, title, font)
    for r, (row, name) in enumerate(zip(tiles, names, strict=True)):
        y = strip + r * (strip + size + gap)
        sheet = draw_text(sheet, 2 * gap, y + gap, name, font, (0.9, 0.9, 0.6))
        for c, tile in enumerate(row):
            x = gap + c * (size + gap)
            sheet[y + strip : y + strip + size, x : x + size] = tile[..., :3]
    # The scale bar of the residual column: vmax at the top, 0 at the bottom.
    x = cols * (size + gap) + gap
    y0 = strip + strip
    bar_h = max(16, height - y0 - 2 * gap - font)
    ramp = false_colour(np.linspace(vmax, 0.0, bar_h), vmax)
    sheet[y0 : y0 + bar_h, x : x + bar_w // 3] = ramp[:, None, :]
    sheet = draw_text(sheet, x + bar_w // 3 + 2, y0, _fmt(vmax), max(8, font - 2))
    sheet = draw_text(sheet, x + bar_w // 3 + 2, y0 + bar_h - font, "0", max(8, font - 2))
    sheet = draw_text(sheet, x, height - font - gap, bar_label, max(8, font - 2))
    return sheet


def check_residual(residual: str) -> str:
    """``residual`` as one of :data:`RESIDUALS`; :class:`ParameterValueError` otherwise."""
    if residual not in RESIDUALS:
        raise ParameterValueError(
            f"residual {residual!r}: unknown; valid residuals: {choices(RESIDUALS)}")
    return residual


def _residual(tiles: Sequence[np.ndarray], residual: str) -> np.ndarray:
    """|luminance| of the edit's residual (edited analytic - fit) or the fit's (measured -
    fit) from a row's four tiles."""
    a, b = (tiles[3], tiles[1]) if residual == "edit" else (tiles[0], tiles[1])
    return np.abs(luminance(a) - luminance(b))


#: Path-traced reference columns a sheet can add (``reference=``).
REFERENCES = ("mitsuba",)


#: The most samples per pixel of a sheet's reference tile (adaptive below it: small tiles).
REFERENCE_MAX_SPP = 256


def reference_tiles(row: SheetRow, size: int, scene: Scene | None, spp: int | None = None
                    ) -> list[np.ndarray]:
    """Mitsuba 3's renders of a row's measured and edited tables under the sheet's lights
    (:func:`brdf_usd.render.mitsuba.render`: the tables as RGL files, the same sphere, camera
    and lights; adaptive up to :data:`REFERENCE_MAX_SPP` unless ``spp`` is given), linear RGB
    (size, size, 3) on the GLSL tiles' background (the scene's)."""
    from .mitsuba import render

    background = np.asarray((scene or Scene()).background, np.float32)[:3]
    edited = row.editor.apply(row.edited_params or row.fit_params, row.blend_value)
    tiles = []
    for what, m in (("measured", row.measured), ("edited", edited)):
        rgba = render(m, size, scene=scene, spp=spp, max_spp=REFERENCE_MAX_SPP, alpha=True,
                      desc=f"mitsuba {row.name} {what}")
        # Mitsuba's box filter averages coverage: the rgb is premultiplied by alpha
        tiles.append(rgba[..., :3] + (1.0 - rgba[..., 3:4]) * background)
    return tiles


def contact_sheet(rows: Sequence[SheetRow], size: int = 256, exposure: float = 0.0,
                  scene: Scene | None = None, interpolation: str = "linear",
                  renderer: Renderer | None = None, residual: str = "edit",
                  reference: str | None = None) -> tuple[np.ndarray, dict]:
    """The sheet as linear RGB (H, W, 3) and its metadata (scale of the residual map).

    ``residual``: ``"edit"`` (|rho(p_edit) - rho(p_fit)|, the paper's Figure 1) or ``"fit"``
    (|measured - fit|). The residual map's scale is the 99.5th percentile of the residuals
    (:func:`robust_max`). ``reference="mitsuba"`` adds two path-traced columns, the measured
    and the edited table in Mitsuba 3 (:func:`reference_tiles`), beside the GLSL ones.

    Renders are scaled by 2^exposure; labels and the false-colour map are made so that the
    sRGB PNG of the sheet (written with exposure 0) shows them as drawn.
    """
    check_residual(residual)
    if reference is not None and reference not in REFERENCES:
        raise ParameterValueError(f"reference {reference!r}: unknown; valid references: "
                                  f"{choices(REFERENCES)}")
    own = renderer is None
    renderer = renderer or Renderer(size, scene=scene)
    try:
        renders = [[renderer.render(s)[..., :3] for s in row.shadings(interpolation)]
                   for row in progress(rows, len(rows), "preview sheet")]
    finally:
        if own:
            renderer.release()
    residuals = [_residual(r, residual) for r in renders]
    vmax = robust_max(residuals)
    k = np.float32(2.0**exposure)
    tiles = [[t * k for t in r] + [false_colour(res, vmax)]
             for r, res in zip(renders, residuals, strict=True)]
    columns = (*COLUMNS[:-1], f"|{residual} residual|")
    if reference is not None:
        size_px = renders[0][0].shape[0]
        for tile_row, row in zip(tiles, rows, strict=True):
            tile_row += [t * k for t in reference_tiles(row, size_px, scene)]
        columns = (*columns, f"{reference}: measured", f"{reference}: edited")
    names = [f"{row.name} ({row.model}, {row.transfer})" for row in rows]
    sheet = _grid(tiles, names, columns, vmax, "radiance")
    return sheet, {"residual_max": vmax, "residual": residual, "exposure": float(exposure),
                   "materials": [row.name for row in rows], "columns": list(columns),
                   "transfers": [row.transfer for row in rows], "reference": reference}


def write_contact_sheet(out_path: str | os.PathLike, rows: Sequence[SheetRow], size: int = 256,
                        exposure: float = 0.0, scene: Scene | None = None,
                        residual: str = "edit") -> tuple[Path, Path]:
    """Render and write a contact sheet: the PNG at ``out_path`` and the EXR beside it."""
    sheet, meta = contact_sheet(rows, size, exposure, scene, residual=residual)
    return write_image_pair(out_path, sheet, 0.0, meta)


# -- BRDF slices ---------------------------------------------------------------------------


def slice_directions(size: int = 128) -> tuple[np.ndarray, np.ndarray]:
    """(wi, wo) (size, size, 3) of the slice: column = theta_h, row = theta_d, phi_d = 90 deg."""
    from ..measured.coordinates import directions_from_half_diff

    t = (np.arange(size) + 0.5) / size * (np.pi / 2)
    th, td = np.meshgrid(t, t, indexing="xy")
    return directions_from_half_diff(th, np.zeros_like(th), td, np.full_like(th, np.pi / 2))


def brdf_slice(shading: Shading, size: int = 128) -> np.ndarray:
    """rho (size, size, 3) in 1/sr on the slice (see :func:`slice_directions`)."""
    wi, wo = slice_directions(size)
    return shading.evaluate(wi, wo)


def slice_sheet(rows: Sequence[SheetRow], size: int = 128,
                interpolation: str = "linear", residual: str = "edit") -> tuple[np.ndarray, dict]:
    """Slices of each row's five columns, log-scaled: log10(1 + rho) / log10(1 + rho_max).

    rho_max is the 99th percentile of the measured and fitted slices of all rows; the residual
    column maps the luminance of the edit's or the fit's residual (as :func:`contact_sheet`)
    with the same log scale.
    """
    check_residual(residual)
    slices = [[brdf_slice(s, size) for s in row.shadings(interpolation)] for row in rows]
    rmax = robust_max([s[0] for s in slices] + [s[1] for s in slices], 99.0)
    scale = np.log10(1.0 + rmax)

    def tone(rho):
        return from_display(np.clip(np.log10(1.0 + np.maximum(rho, 0.0)) / scale, 0.0, 1.0))

    tiles = []
    for s in slices:
        res = _residual(s, residual)
        tiles.append([tone(t) for t in s] + [false_colour(np.log10(1.0 + res), scale)])
    names = [f"{row.name} ({row.model})   x: theta_h 0-90, y: theta_d 0-90, phi_d = 90"
             for row in rows]
    sheet = _grid(tiles, names, (*COLUMNS[:-1], f"|{residual} residual|"), rmax, "1/sr log")
    return sheet, {"rho_max": rmax, "materials": [row.name for row in rows]}


def write_slice_sheet(out_path: str | os.PathLike, rows: Sequence[SheetRow],
                      size: int = 128, residual: str = "edit") -> tuple[Path, Path]:
    """Write the slice sheet: the PNG at ``out_path`` and the EXR beside it."""
    sheet, meta = slice_sheet(rows, size, residual=residual)
    return write_image_pair(out_path, sheet, 0.0, meta)
