"""Perceptual colour edits of colour parameters: hue, saturation and lightness offsets.

Colour parameters are linear Rec.709/sRGB floats. Edits happen in **OkLCh** (Ottosson's Oklab in
polar form), the conversion colour-science defines: linear sRGB -> CIE XYZ (D65, the matrix
derived from the primaries, so the round trip is exact to ~1e-15) -> Oklab -> (L, C, h).
Rotating h keeps L exactly, which is what an artist expects of "change the hue of the specular
lobe". The conversion is three 3x3 matrices and a cube root, written here with colour-science's
constants (Ottosson's matrices, the sRGB primaries and D65) rather than imported from it:
importing colour-science costs 0.9 s of every process that edits a colour (a publish, an edit
on a stage); tests/test_colour.py checks this path against colour-science's to 1e-12.

Neutral axis. colour-science's sRGB white (D65 as xy 0.3127, 0.3290) lands at a tiny but non-zero
Oklab chroma (~1.2e-4), because Oklab's matrices were built from a slightly different D65. Greys
are ``Y**(1/3) * Lab(white)``, so their (a, b) is exactly linear in L: we subtract
``L * (a_w, b_w) / L_w`` (a shear that leaves L untouched), and every grey gets chroma 0 (to
rounding). Colours with chroma below :data:`GREY_CHROMA` have hue 0 by definition.

Offsets (what USD stores as ``brdf:edit:<colour>``, see :mod:`brdf_usd.edit`):

- ``hue``: degrees added to h (mod 360);
- ``saturation``: added to the OkLCh chroma C (0 to about 0.32 inside sRGB), the result being
  ``max(0, C + saturation)``, so a large negative offset gives the grey of the same lightness;
- ``lightness``: added to the Oklab lightness L (0 black to 1 white).

Additive offsets make :func:`hsl_offsets` an exact inverse of :func:`adjust`, from any colour
(grey included) to any in-gamut colour.

Out-of-gamut results (outside ``[low, high]`` per channel, the parameter's bounds) are handled
by ``gamut``:

- ``"map"`` (default): keep hue and lightness, reduce chroma (bisection, to ~1e-10) until the
  colour is inside; a lightness beyond the greys inside the bounds is first clipped to the
  darkest/brightest in-bounds grey. The result is finally clipped to the bounds (a change of at
  most ~1e-9 from the bisection's tolerance).
- ``"clip"``: clip each channel to the bounds (may change hue and lightness).
- ``"none"``: return the unclipped colour (callers that must *report* out-of-bounds values, such
  as :func:`brdf_usd.edit.apply_deltas`, use this).

All functions broadcast over leading dimensions ((..., 3) in, (..., 3) out); NaN propagates.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .errors import ParameterValueError, choices

#: Chroma under which a colour counts as grey (hue defined as 0).
GREY_CHROMA = 1e-12
#: How out-of-gamut results are handled; see the module docstring.
GAMUT_MODES = ("map", "clip", "none")
#: Bisection steps of the ``"map"`` gamut mode (chroma resolution 0.5 / 2**steps).
_MAP_STEPS = 34
_INSIDE_TOL = 1e-12


#: sRGB primaries and white (D65) as CIE xy (IEC 61966-2-1; colour-science's ``sRGB``).
SRGB_PRIMARIES = ((0.64, 0.33), (0.30, 0.60), (0.15, 0.06))
D65 = (0.3127, 0.3290)
#: Oklab (Ottosson 2020, as colour-science's ``colour.models.oklab`` holds them): CIE XYZ (D65)
#: -> LMS, and cube-rooted LMS -> Lab.
OKLAB_XYZ_TO_LMS = np.array([[0.8189330101, 0.3618667424, -0.1288597137],
                             [0.0329845436, 0.9293118715, 0.0361456387],
                             [0.0482003018, 0.2643662691, 0.6338517070]])
OKLAB_LMS_TO_LAB = np.array([[0.2104542553, 0.7936177850, -0.0040720468],
                             [1.9779984951, -2.4285922050, 0.4505937099],
                             [0.0259040371, 0.7827717662, -0.8086757660]])


def normalised_primary_matrix(primaries, white) -> np.ndarray:
    """RGB -> CIE XYZ (3, 3) of an RGB space from its primaries' and white's xy (SMPTE RP 177:
    the primaries' xyz scaled so that RGB (1, 1, 1) is the white with Y = 1)."""
    xyz = np.array([[x, y, 1.0 - x - y] for x, y in primaries]).T
    wx, wy = white
    w = np.array([wx / wy, 1.0, (1.0 - wx - wy) / wy])
    return xyz @ np.diag(np.linalg.inv(xyz) @ w)


@lru_cache(maxsize=1)
def _space():
    """(linear sRGB -> XYZ, XYZ -> linear sRGB, Oklab's two matrices and their inverses, the
    neutral shear (a_w, b_w) / L_w)."""
    to_xyz = normalised_primary_matrix(SRGB_PRIMARIES, D65)
    mats = (to_xyz, np.linalg.inv(to_xyz), OKLAB_XYZ_TO_LMS, np.linalg.inv(OKLAB_XYZ_TO_LMS),
            OKLAB_LMS_TO_LAB, np.linalg.inv(OKLAB_LMS_TO_LAB))
    white = _oklab(np.ones(3), mats)
    return (*mats, np.asarray(white[1:] / white[0], np.float64))


def _dot(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("...ij,...j->...i", m, v)


def _oklab(rgb: np.ndarray, mats) -> np.ndarray:
    to_xyz, _, to_lms, _, to_lab, _ = mats
    return _dot(to_lab, np.cbrt(_dot(to_lms, _dot(to_xyz, rgb))))


#: Luminance Y of linear Rec.709 RGB (ITU-R BT.709-6, item 3.2; colour-science's sRGB
#: RGB -> XYZ matrix derived from the primaries and D65 gives the same to 5e-5): the one set of
#: weights the previews, environment sampling, residual maps and lobe estimates use.
REC709_LUMINANCE = np.array([0.2126, 0.7152, 0.0722])


def luminance(rgb) -> np.ndarray:
    """Rec.709 luminance (...,) of linear RGB (..., >=3)."""
    return np.asarray(rgb)[..., :3] @ REC709_LUMINANCE


def rgb_to_lch(rgb) -> np.ndarray:
    """Linear sRGB (..., 3) -> neutral-aligned OkLCh (..., 3): L, C, h in degrees [0, 360)."""
    *mats, shear = _space()
    rgb = np.asarray(rgb, np.float64)
    lab = _oklab(rgb, mats)
    lab[..., 1:] -= lab[..., :1] * shear
    L, a, b = lab[..., 0], lab[..., 1], lab[..., 2]
    C = np.hypot(a, b)
    with np.errstate(invalid="ignore"):
        h = np.where(C < GREY_CHROMA, 0.0, np.mod(np.degrees(np.arctan2(b, a)), 360.0))
    return np.stack([L, C, h], axis=-1)


def lch_to_rgb(lch) -> np.ndarray:
    """Neutral-aligned OkLCh (..., 3) (h in degrees) -> linear sRGB (..., 3), unclipped."""
    _, from_xyz, _, from_lms, _, from_lab, shear = _space()
    lch = np.asarray(lch, np.float64)
    L, C, h = lch[..., 0], lch[..., 1], np.radians(lch[..., 2])
    lab = np.stack([L, C * np.cos(h), C * np.sin(h)], axis=-1)
    lab[..., 1:] += lab[..., :1] * shear
    lms = _dot(from_lab, lab) ** 3
    return _dot(from_xyz, _dot(from_lms, lms))


def _check_gamut(gamut: str, bounds) -> tuple[float, float]:
    if gamut not in GAMUT_MODES:
        raise ParameterValueError(f"gamut mode {gamut!r} is not one of {choices(GAMUT_MODES)}")
    lo, hi = (float(b) for b in bounds)
    if not (np.isfinite(lo) and np.isfinite(hi) and 0.0 <= lo < hi):
        raise ParameterValueError(f"colour bounds must satisfy 0 <= low < high, got {bounds!r}")
    return lo, hi


def _inside(rgb: np.ndarray, lo: float, hi: float) -> np.ndarray:
    return np.all((rgb >= lo - _INSIDE_TOL) & (rgb <= hi + _INSIDE_TOL), axis=-1)


def lightness_range(bounds: tuple[float, float] = (0.0, 1.0)) -> tuple[float, float]:
    """Oklab lightness of the darkest and brightest greys inside per-channel ``bounds``."""
    lo, hi = _check_gamut("map", bounds)
    greys = rgb_to_lch(np.array([[lo] * 3, [hi] * 3]))[:, 0]
    return float(greys[0]), float(greys[1])


def _map_into(lch: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Colours of ``lch`` brought inside [lo, hi]^3 at constant hue (and lightness if possible)."""
    greys = lightness_range((lo, hi))
    lch = lch.copy()
    lch[..., 0] = np.clip(lch[..., 0], greys[0], greys[1])
    rgb = lch_to_rgb(lch)
    out = ~_inside(rgb, lo, hi) & np.all(np.isfinite(lch), axis=-1)
    if np.any(out):
        sub = lch[out]
        c_in = np.zeros(sub.shape[0])  # chroma known to be inside (grey is, after the L clip)
        c_out = sub[:, 1].copy()  # chroma known to be outside
        for _ in range(_MAP_STEPS):
            sub[:, 1] = 0.5 * (c_in + c_out)
            ok = _inside(lch_to_rgb(sub), lo, hi)
            c_in = np.where(ok, sub[:, 1], c_in)
            c_out = np.where(ok, c_out, sub[:, 1])
        sub[:, 1] = c_in
        rgb[out] = lch_to_rgb(sub)
    return np.clip(rgb, lo, hi)


def adjust(
    rgb,
    hue=0.0,
    saturation=0.0,
    lightness=0.0,
    *,
    bounds: tuple[float, float] = (0.0, 1.0),
    gamut: str = "map",
) -> np.ndarray:
    """Offset the hue (degrees), chroma and lightness of linear sRGB colours in OkLCh.

    Parameters
    ----------
    rgb : (..., 3) linear Rec.709/sRGB.
    hue : degrees added to the OkLCh hue.
    saturation : added to the OkLCh chroma; the result is ``max(0, C + saturation)``.
    lightness : added to the Oklab lightness L (0 to 1).
    bounds : per-channel (low, high) the result must lie in (a colour parameter's bounds).
    gamut : ``"map"``, ``"clip"`` or ``"none"``: how results outside ``bounds`` are handled
        (module docstring).

    Returns
    -------
    (..., 3) linear sRGB.
    """
    lo, hi = _check_gamut(gamut, bounds)
    lch = rgb_to_lch(rgb)
    L = lch[..., 0] + np.asarray(lightness, np.float64)
    C = np.maximum(lch[..., 1] + np.asarray(saturation, np.float64), 0.0)
    h = np.mod(lch[..., 2] + np.asarray(hue, np.float64), 360.0)
    L, C, h = np.broadcast_arrays(L, C, h)
    new = np.stack([L, C, h], axis=-1)
    if gamut == "map":
        return _map_into(new, lo, hi)
    rgb_new = lch_to_rgb(new)
    return np.clip(rgb_new, lo, hi) if gamut == "clip" else rgb_new


def hue_rotate(
    rgb, degrees, *, bounds: tuple[float, float] = (0.0, 1.0), gamut: str = "map"
) -> np.ndarray:
    """Rotate the OkLCh hue of linear sRGB colours by ``degrees``, keeping lightness and chroma.

    Out-of-gamut results are handled as in :func:`adjust` (by default chroma is reduced, so the
    lightness is still kept).
    """
    return adjust(rgb, hue=degrees, bounds=bounds, gamut=gamut)


def hsl_offsets(rgb_from, rgb_to):
    """Offsets ``(dh, ds, dl)`` with ``adjust(rgb_from, dh, ds, dl) == rgb_to``.

    ``dh`` is in (-180, 180] degrees, ``ds`` a chroma offset, ``dl`` a lightness offset, all in
    neutral-aligned OkLCh. For single colours (shape (3,)) the offsets are floats, otherwise
    arrays of the leading shape. Exact (to ~1e-12) whenever ``rgb_to`` is inside the bounds
    used by :func:`adjust`.
    """
    a = rgb_to_lch(rgb_from)
    b = rgb_to_lch(rgb_to)
    a, b = np.broadcast_arrays(a, b)
    dh = np.mod(b[..., 2] - a[..., 2] + 180.0, 360.0) - 180.0
    dh = np.where(dh == -180.0, 180.0, dh)
    # A grey target: any hue gives it; keep the source hue so the offset is 0.
    dh = np.where(b[..., 1] < GREY_CHROMA, 0.0, dh)
    ds = b[..., 1] - a[..., 1]
    dl = b[..., 0] - a[..., 0]
    if dh.ndim == 0:
        return float(dh), float(ds), float(dl)
    return dh, ds, dl


__all__ = [
    "GAMUT_MODES",
    "GREY_CHROMA",
    "REC709_LUMINANCE",
    "adjust",
    "hsl_offsets",
    "hue_rotate",
    "lch_to_rgb",
    "lightness_range",
    "luminance",
    "rgb_to_lch",
]
