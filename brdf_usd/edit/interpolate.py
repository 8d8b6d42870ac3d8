"""Interpolation of two measured materials through their fits (method 5): an edit of each
toward the interpolated parameters, and the blend of measured tables it and the library's large
edits share.

:func:`interpolate` edits both materials to ``p_I = p1 + t (p2 - p1)`` (:func:`brdf_usd.models.
space.lerp_params`) and averages the two results with weights ``w1 = d(p_I, p2) / (d(p_I, p1) +
d(p_I, p2))``, ``w2 = 1 - w1`` (``d``: :func:`brdf_usd.models.space.distance`), so ``t = 0``
returns material 1 and ``t = 1`` material 2 bit-exactly.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ..errors import FormatError, ParameterValueError
from ..measured.base import MeasuredBrdf
from ..models import resolve
from ..models.base import Model, Params, Value
from ..models.space import check_t, distance, lerp_params


def check_same_sampling(a: MeasuredBrdf, b: MeasuredBrdf, what: tuple[str, str]) -> None:
    """:class:`FormatError` naming both (``what``) unless ``a`` and ``b`` share format and
    sampling."""
    if a.format != b.format:
        raise FormatError(
            f"{what[0]} is {a.format!r} and {what[1]} is {b.format!r}: blending needs two "
            "measured files of the same format and sampling (e.g. MERL and MERL)"
        )
    same = a.coefficients.shape == b.coefficients.shape
    if same and a.format != "merl":  # every MERL table shares its sampling
        wa, oa = a.directions
        wb, ob = b.directions
        same = np.array_equal(wa, wb) and np.array_equal(oa, ob)
        same = same and np.array_equal(np.broadcast_to(a.factors, a.coefficients.shape),
                                       np.broadcast_to(b.factors, b.coefficients.shape))
    if not same:
        raise FormatError(
            f"{what[0]} and {what[1]} are both {a.format!r} but sampled differently "
            f"({a.coefficients.shape[0]} and {b.coefficients.shape[0]} coefficients); "
            "blending needs the same sampling"
        )


def same_sampling(a: MeasuredBrdf, b: MeasuredBrdf) -> bool:
    """True when ``a`` and ``b`` share format and sampling (:func:`check_same_sampling`)."""
    try:
        check_same_sampling(a, b, ("a", "b"))
    except FormatError:
        return False
    return True


def common_grid(a: MeasuredBrdf, b: MeasuredBrdf) -> tuple[MeasuredBrdf, MeasuredBrdf]:
    """``a`` and ``b`` as they are when they share format and sampling, else both resampled
    on the MERL grid (:func:`brdf_usd.measured.convert.to_merl`: RGL with MERL, or two RGL
    files sampled differently)."""
    if same_sampling(a, b):
        return a, b
    from ..measured.convert import to_merl

    return to_merl(a), to_merl(b)


def blend_tables(tables: list[MeasuredBrdf], weights: list[float]) -> MeasuredBrdf:
    """Weighted average of coefficients where all are measured; where only some are, their
    weighted average; where none, unmeasured (MERL: the union of the masks; other formats keep
    the first table's unmeasured coefficients). A weight of 1 returns that table itself."""
    for tab, w in zip(tables, weights, strict=True):
        if w == 1.0:
            return tab
    num = np.zeros(tables[0].coefficients.shape)
    den = np.zeros_like(num)
    for tab, w in zip(tables, weights, strict=True):
        ok = tab.valid
        num += np.where(ok, w * np.nan_to_num(tab.coefficients), 0.0)
        den += np.where(ok, w, 0.0)
    any_ok = den > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.where(any_ok, num / np.where(any_ok, den, 1.0), 0.0)
    first = tables[0]
    if first.format == "merl":
        from ..measured.merl import MerlBrdf

        factors = np.broadcast_to(first.factors, c.shape)
        return MerlBrdf.from_values(c / factors, any_ok)
    return first.replace(np.where(first.valid, c, first.coefficients))


def interpolation_weights(
    model: str | Model,
    p1: Mapping[str, Value],
    p2: Mapping[str, Value],
    t: float | Mapping[str, float],
) -> tuple[Params, float, float]:
    """``(p_I, w1, w2)`` of :func:`interpolate`: the interpolated parameters and the weights
    ``w1 = d(p_I, p2) / (d(p_I, p1) + d(p_I, p2))``, ``w2 = 1 - w1`` (``w1 = 1`` exactly when
    ``p_I == p1``, ``w2 = 1`` when ``p_I == p2``; equal fits weigh by the mean ``t``)."""
    m = resolve(model)
    p1, p2 = m.check(p1), m.check(p2)
    pi = lerp_params(m, p1, p2, t)
    if pi == p1 and pi != p2:
        return pi, 1.0, 0.0
    if pi == p2 and pi != p1:
        return pi, 0.0, 1.0
    d1, d2 = distance(m, pi, p1), distance(m, pi, p2)
    if d1 + d2 == 0.0:
        w2 = float(np.mean(list(check_t(m, t).values())))
    else:
        w2 = d1 / (d1 + d2)
    return pi, 1.0 - w2, w2


def interpolate(
    m1: MeasuredBrdf,
    f1: Any,
    m2: MeasuredBrdf,
    f2: Any,
    t: float | Mapping[str, float],
    blend: float | str = 0.0,
) -> MeasuredBrdf:
    """Interpolate two measured materials through their fits (the method's interpolation).

    Parameters
    ----------
    m1, m2 : the measured materials; of another format or sampling, both are resampled on
        the MERL grid first (:func:`common_grid`) and the result is a MERL table.
    f1, f2 : their fits, of the same model: a :class:`~brdf_usd.fit.Fit` or its ``to_dict()``,
        as :func:`brdf_usd.edit.edit` takes them.
    t : in [0, 1], a float or a dict by parameter name (``"*"`` for the rest).
    blend : large-edit blend of each edit (:func:`brdf_usd.edit.edit`).

    Returns
    -------
    ``w1 edit(m1, f1, p_I) + w2 edit(m2, f2, p_I)`` with ``p_I = p1 + t (p2 - p1)`` and
    ``w1 = d(p_I, p2) / (d(p_I, p1) + d(p_I, p2))``; ``t = 0`` gives ``m1``, ``t = 1`` ``m2``.
    """
    from . import edit
    from .apply import fit_parts

    (model1, params1, _), (model2, params2, _) = fit_parts(f1), fit_parts(f2)
    if model1 != model2:
        raise ParameterValueError(
            f"interpolation needs two fits of the same model, got {model1!r} and {model2!r}"
        )
    m1, m2 = common_grid(m1, m2)
    m = resolve(model1)
    p1, p2 = m.check(params1), m.check(params2)
    pi, w1, w2 = interpolation_weights(m, p1, p2, t)
    if w1 == 1.0:
        return edit(m1, f1, pi, blend) if pi != p1 else m1
    if w2 == 1.0:
        return edit(m2, f2, pi, blend) if pi != p2 else m2
    return blend_tables([edit(m1, f1, pi, blend), edit(m2, f2, pi, blend)], [w1, w2])

