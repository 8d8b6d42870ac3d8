"""The measured table as the GPU sees it: one texture adapter per format, chosen by
:attr:`MeasuredBrdf.format <brdf_usd.measured.base.MeasuredBrdf.format>` (:func:`adapter`).

MERL goes up as an RGBA32F 3D texture in its bin layout (:class:`MerlBins`, which also takes any
format without its own adapter, resampled once at the MERL bins); RGL as its own small tables,
the warp evaluated in GLSL (:class:`RglWarp`, rgl.glsl). Each adapter gives the renderer its
texture data, uniforms and defines, and the numpy lookup of the same values (the reference).
"""

from __future__ import annotations

import weakref
from typing import ClassVar

import numpy as np

_merl_cache: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_texel_cache: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_mask_cache: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()

#: Most theta_i slices an RGL file may have for the GLSL lookup (uniform array size).
RGL_MAX_THETA = 32


# -- MERL bins -----------------------------------------------------------------------------


def merl_table(measured):
    """``measured`` as a MERL table: itself for MERL, else resampled once at the MERL bins
    (:func:`brdf_usd.measured.convert.to_merl`)."""
    if measured.format == "merl":
        return measured
    table = _merl_cache.get(measured)
    if table is None:
        from ..measured.convert import to_merl

        table = _merl_cache[measured] = to_merl(measured)
    return table


def table_texels(measured) -> np.ndarray:
    """The 3D texture data (90 theta_h, 90 theta_d, 180 phi_d, 4) float32: (rho m, m).

    m = 1 where MERL's red channel is measured (the mask the numpy lookup uses), rho in 1/sr
    (0 in channels not measured). Cached per table.
    """
    from ..measured.merl import SCALE, SHAPE

    table = merl_table(measured)
    texels = _texel_cache.get(table)
    if texels is None:
        from ._texels import fill_texels

        raw = np.ascontiguousarray(table.raw, np.float64)
        texels = np.empty((raw.shape[1], 4), np.float32)
        fill_texels(raw, SCALE, texels)
        texels = texels.reshape(*SHAPE, 4)
        texels.flags.writeable = False
        _texel_cache[table] = texels
    return texels


def measured_mask(table):
    """A MERL table that evaluates to 1 where ``table``'s lookup finds a measured bin, else 0."""
    from ..measured.merl import SCALE, MerlBrdf

    mask = _mask_cache.get(table)
    if mask is None:
        m = table.raw[0] >= 0.0
        mask = MerlBrdf(np.where(m[None, :], 1.0 / SCALE[:, None], -1.0))
        _mask_cache[table] = mask
    return mask


class MerlBins:
    """MERL's bins in one 3D texture (``u_table``, merl.glsl); any format without an adapter
    of its own is resampled to them once."""

    format = "merl"
    #: The table is one 3D texture (the renderer's ``u_table``), not named 2D textures.
    texture3d = True
    defines: ClassVar[dict[str, object]] = {}

    def accepts(self, measured) -> bool:
        return True

    def table(self, measured):
        """The MERL table the texture holds (its identity decides a re-upload)."""
        return merl_table(measured)

    def texels(self, measured) -> np.ndarray:
        return table_texels(measured)

    def lookup(self, measured, wi, wo, interpolation: str):
        """(rho (..., 3), measured (...,) bool): the table's ``evaluate`` and whether any
        measured bin contributes."""
        table = merl_table(measured)
        m = table.evaluate(wi, wo, interpolation)
        return m, measured_mask(table).evaluate(wi, wo, interpolation)[..., 0] > 0.5


# -- the RGL warp --------------------------------------------------------------------------


class RglWarp:
    """An RGL tensor file's own tables as 2D textures (``u_rgl_<name>``), the warp in GLSL
    (rgl.glsl; layouts in its header); files with more than :data:`RGL_MAX_THETA` slices go
    to :class:`MerlBins`."""

    format = "rgl"
    texture3d = False
    defines: ClassVar[dict[str, object]] = {"FORMAT_RGL": None, "RGL_MAX_THETA": RGL_MAX_THETA}
    #: Uniform name of a texture: PREFIX + its name.
    prefix = "u_rgl_"

    def accepts(self, measured) -> bool:
        return len(measured.theta_i) <= RGL_MAX_THETA

    def textures(self, measured) -> dict[str, np.ndarray]:
        """The float32 textures of rgl.glsl, cached per file."""
        arrays = _texel_cache.get(measured)
        if arrays is None:
            v = measured.vndf
            s = v.data.shape[0]
            h, w = v.shape
            t, r, _ = measured.shape
            rgb = np.moveaxis(np.asarray(measured.rgb[0], np.float32), 1, -1)  # (T, R, R, 3)
            arrays = {
                "vndf": v.data.reshape(s * h, w).astype(np.float32),
                "cond": v.cond.reshape(s * h, w).astype(np.float32),
                "marg": v.marg.astype(np.float32),
                "rgb": np.ascontiguousarray(rgb.reshape(t * r, r, 3)),
                "mask": measured.mask.reshape(t * r, r).astype(np.float32),
                "ndf": np.asarray(measured.ndf, np.float32),
                "sigma": np.asarray(measured.sigma, np.float32),
            }
            _texel_cache[measured] = arrays
        return arrays

    def uniforms(self, measured) -> dict[str, object]:
        theta = np.zeros(RGL_MAX_THETA, np.float32)
        theta[: len(measured.theta_i)] = measured.theta_i
        return {"u_rgl_theta": theta, "u_rgl_nt": len(measured.theta_i),
                "u_rgl_jacobian": int(measured.jacobian)}

    def lookup(self, measured, wi, wo, interpolation: str):
        """``RglBrdf.evaluate_measured`` (the nearest sample's mask)."""
        return measured.evaluate_measured(wi, wo, interpolation)


#: Texture adapters by format name (:attr:`MeasuredBrdf.format`).
ADAPTERS: dict[str, MerlBins | RglWarp] = {"merl": MerlBins(), "rgl": RglWarp()}


def adapter(measured) -> MerlBins | RglWarp:
    """The texture adapter of ``measured``: its format's, where it takes it, else MERL bins."""
    a = ADAPTERS.get(measured.format)
    return a if a is not None and a.accepts(measured) else ADAPTERS["merl"]
