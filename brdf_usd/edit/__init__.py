"""The differential edit of a measured BRDF, the large-edit blend, and edit deltas for USD.

The edit
--------
With the fitted parameters ``p_fit``, the edited ones ``p_edit`` and a measured BRDF in its own
basis (coefficients ``c``, factors ``s``, sample directions, see
:mod:`brdf_usd.measured.base`), every *measured* coefficient becomes the residual transfer
(:mod:`brdf_usd.edit.transfer`) of ``c`` from ``f = s rho(p_fit)`` to ``e = s rho(p_edit)``::

    d = T(c, f, e)        # "auto" (default), "ratio" or "additive" (max(min(c, 0), c + e - f))

Unmeasured coefficients (``valid`` False) are never touched. The additive transfer of the
method clamps at ``min(0, c)`` rather than 0: an edit never creates a negative coefficient,
and coefficients that are already negative in the source (measurement noise, as in some RGL
files) keep their value unless the edit raises them. The ratio and auto transfers never make a
positive coefficient zero or negative. ``p_edit == p_fit`` (with no blend) returns a
bit-identical table under every transfer.

Large edits
-----------
Where the model changes a lot, the measured residual carries the edit less faithfully: the
additive transfer clamps it away, the ratio transfer rescales it by large factors, the auto
transfer rescales it too (and shrinks it where the colour changes a lot), then renormalises the
energy of a lobe edit (:mod:`brdf_usd.edit.energy`). The result can be blended toward the
parametric table ``s rho(p_edit)`` on the measured coefficients::

    result = (1 - b) * d + b * s * rho(p_edit)              # b = 0 differential, 1 parametric

``blend="auto"`` picks ``b = auto_blend(f)`` from the fraction ``f``
(:meth:`EditSession.clamped_fraction`) of the measurement's energy by which the transfer departs
from carrying the residual as it is, ``u = c + e - f``: for additive, the energy the clamp removes;
for ratio and auto, what they rescale or shrink. Both energies are measured with the
projected-solid-angle weight ``W_k = w_k cos_i cos_o`` (the measure of directional albedo) in
BRDF units, summed over the measured coefficients and channels::

    f = sum_k W_k |d_k - u_k| / s_k  /  sum_k W_k |c_k| / s_k
    b = clip((f - AUTO_BLEND_START) / (AUTO_BLEND_FULL - AUTO_BLEND_START), 0, 1)

so an edit that the transfer carries unchanged gives ``b = 0``, and ``b`` grows monotonically
with what the transfer changes. For scale, on MERL materials rebuilt from their neural fits,
with their GGX log fits, under the additive transfer: roughness x0.8 clamps f <= 0.02 (b = 0)
for gold-metallic-paint, blue-metallic-paint, alum-bronze and red-plastic; x0.5 clamps 0.12,
0.16, 0.14 and 0.003 (b = 0.42, 0.60, 0.54, 0).
``usdbrdf bench --area method`` measures what the blend does against real sibling materials.

Speed
-----
:class:`~brdf_usd.edit.session.EditSession` caches what does not change between edits (its
:class:`~brdf_usd.edit.arrays.EditArrays`, which both paths read): the coefficients in
channel-major layout, factors, the fitted table as the residual ``c - s
rho(p_fit)``, the projected weights, and the model's linear basis at the fitted nonlinear
parameters. An edit of the model's linear (colour) parameters only is ``c + s * sum_k basis_k
(x_edit - x_fit)_k``, without evaluating the model. Hot loops run in numba kernels
(:mod:`brdf_usd.edit._kernels`, loaded on first use): colour-only edits for every model
(:mod:`._linear_kernels`), full edits for GGX, Ashikhmin-Shirley and ABC (:mod:`._lobe_kernels`);
full edits of any other model use the same formulas in numpy (one model evaluation per edit, as
the fitted table is cached). float64 throughout: a float32 basis
saved under 7% of a colour edit (the passes are memory-bound), not worth its rounding.

Edit deltas (USD ``BrdfEditAPI``)
---------------------------------
:func:`edit_deltas` stores an edit against the fit it was made on, each parameter in its own
edit space: scalars in ``"linear"`` space as differences, in ``"log"`` space as ``ln(edited /
base)`` (roughness x0.5 stays x0.5 on a new fit); colours in ``"perceptual"`` space as
``(dhue_deg, dsaturation, dlightness)`` offsets (:func:`brdf_usd.colour.hsl_offsets`).
:func:`apply_deltas` applies them to a (possibly new) base and raises
:class:`~brdf_usd.errors.ParameterValueError` naming the parameter when the result leaves its
bounds (scalars are never clipped, so a validation step can report it). A colour offset is a
perceptual edit: its hue offset must stay within +-360 degrees and its chroma offset within
+-1 (:data:`MAX_HUE_OFFSET`, :data:`MAX_CHROMA_OFFSET`), its lightness within the greys inside
the bounds (else the same error), while chroma that a hue rotation or saturation offset pushes
out of gamut is reduced at constant hue and lightness, as :func:`brdf_usd.colour.adjust` does
(an in-gamut edited colour round-trips exactly, so
``apply_deltas(base, edit_deltas(base, edited)) == edited``).

Layout
------
:mod:`.session` (:class:`EditSession`, the numeric edit with its caches), :mod:`.arrays`
(:class:`EditArrays`, the channel-major arrays both its paths read), :mod:`.deltas` (edit
requests, deltas and the blend), :mod:`.transfer` (the residual transfers), :mod:`.apply` (an
edit on the table's own samples) and :mod:`.replace` (an RGL lobe edit on re-placed samples,
on the RGL writer); numba:
:mod:`._kernels` (the fast path), :mod:`._linear_kernels`, :mod:`._lobe_kernels` (on the
models' kernels, :mod:`brdf_usd.models._kernels`, and their shared settings,
:mod:`brdf_usd.models._numba`) and :mod:`._transfer_kernels`. This front holds
:func:`edit` and re-exports the public names, loading them on first use.

``brdf_usd.edit`` is the function :func:`edit`, whether or not this package was imported:
``import brdf_usd`` loads this (light) package and then binds ``brdf_usd.edit`` to the
function, and Python binds a submodule to its parent's attribute only on its first import.
This is what the README's ``brdf_usd.edit(m, f, {...})`` needs (the package and the function
cannot both be the attribute; the old callable-module hack made the module callable instead).
Reach the package and its modules with ``from brdf_usd.edit import ...`` (``from
brdf_usd.edit import transfer``) or ``importlib.import_module("brdf_usd.edit.transfer")``:
``import brdf_usd.edit as e`` gives the function, as the attribute does, and ``import
brdf_usd.edit.transfer as t`` fails (Python looks ``transfer`` up on the function).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from .._lazy import lazy_exports

if TYPE_CHECKING:
    from collections.abc import Mapping

    from ..measured.base import MeasuredBrdf
    from ..models.base import Value
    from .deltas import (
        AUTO_BLEND_FULL,
        AUTO_BLEND_START,
        MAX_CHROMA_OFFSET,
        MAX_HUE_OFFSET,
        apply_deltas,
        auto_blend,
        check_blend,
        edit_deltas,
        edit_request,
    )
    from .session import EditSession

class _Default:
    """The default of an argument whose value lives in a submodule not loaded yet."""

    def __init__(self, name: str):
        self.name = name

    def __repr__(self) -> str:
        return self.name


_EPS_REL = _Default("EPS_REL")  # brdf_usd.edit.transfer.EPS_REL, without loading numpy

#: Public name -> the submodule that defines it (loaded on first use: numpy stays unloaded
#: until an edit needs it).
_EXPORTS = {
    "AUTO_BLEND_FULL": "deltas",
    "AUTO_BLEND_START": "deltas",
    "MAX_CHROMA_OFFSET": "deltas",
    "MAX_HUE_OFFSET": "deltas",
    "apply_deltas": "deltas",
    "auto_blend": "deltas",
    "check_blend": "deltas",
    "edit_deltas": "deltas",
    "edit_request": "deltas",
    "EditSession": "session",
    "EditArrays": "arrays",
}


#: How :func:`edit` samples the edited table: re-placed for an edited RGL lobe, or kept.
PLACEMENTS = ("auto", "keep")


def edit(
    measured: MeasuredBrdf,
    fit: Any,
    params: Mapping[str, Value],
    blend: float | str = 0.0,
    transfer: str = "auto",
    eps: float = _EPS_REL,
    placement: str = "auto",
) -> MeasuredBrdf:
    """Edit a measured BRDF differentially against its fit (the package's ``brdf_usd.edit``).

    Parameters
    ----------
    measured : the measured BRDF.
    fit : a :class:`brdf_usd.fit.Fit` (any object with ``.model`` and ``.params``) or its
        ``to_dict()``.
    params : the edited parameters; those not given keep their fitted values.
    blend : in [0, 1] or ``"auto"``; see the module docstring.
    transfer : ``"auto"`` (default), ``"ratio"`` or ``"additive"`` (:mod:`brdf_usd.edit.transfer`).
    eps : the ratio's regulariser, relative to the fit's albedo (default
        :data:`~brdf_usd.edit.transfer.EPS_REL`).
    placement : ``"auto"`` (default): an RGL source whose edit changes the lobe (a non-colour
        parameter) gets its samples re-placed for the edited lobe, the measurement interpolated
        in its own parameterisation (:func:`brdf_usd.edit.replace.replace_edited`);
        colour-only edits, where the old grid is exact, and other formats keep their sampling.
        ``"keep"``: always the source's sampling.

    Returns
    -------
    A new measured BRDF of the same format; ``measured`` is not modified.
    """
    from ..errors import ParameterValueError
    from .apply import apply_kept, fit_parts
    from .deltas import check_blend
    from .transfer import EPS_REL

    fit_parts(fit)  # not a fit: one error naming it, before anything else
    check_blend(blend)
    if placement not in PLACEMENTS:
        raise ParameterValueError(f"placement {placement!r}: expected one of "
                                  f"{', '.join(map(repr, PLACEMENTS))}")
    eps = EPS_REL if eps is _EPS_REL else eps
    if placement == "auto" and getattr(measured, "format", None) == "rgl":
        from .replace import replace_edited

        return replace_edited(measured, fit, params, blend=blend, transfer=transfer, eps=eps)
    return apply_kept(measured, fit, params, blend, transfer, eps)


__getattr__, __dir__ = lazy_exports(__name__, globals(), _EXPORTS)


__all__ = [
    "AUTO_BLEND_FULL",
    "AUTO_BLEND_START",
    "MAX_CHROMA_OFFSET",
    "MAX_HUE_OFFSET",
    "EditSession",
    "apply_deltas",
    "auto_blend",
    "check_blend",
    "edit",
    "edit_deltas",
    "edit_request",
]
